"""The README's key tour, walked as a new user would: ``mfswarm demo`` in tmux, each key the
README names pressed in the README's order, and what the README says it does read off the
screen. The keys are parsed from the README, so a README that names a key this test does not
check fails here until the test checks it too.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import (  # tests/ on sys.path
    ROOT,
    children_alive,
    demo_in_tmux,
    end_demo_session,
    rows,
    tmux,
    wait_children_gone,
    wait_screen,
)

from gcs.app import GcsApp

pytestmark = [pytest.mark.timeout(180),
              pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux")]

#: The keys of the README's "Try:" sentence, in order, and their tmux names.
TOUR = ("T", "g", "Enter", "E", "1", "2", "3", "?", "Ctrl+q")
TMUX = {"Enter": "Enter", "Ctrl+q": "C-q", "?": "?"}


def braille(text: str) -> int:
    """Characters of the map (unicode braille) on the screen."""
    return sum(0x2800 <= ord(c) <= 0x28FF for c in text)


def readme_tour() -> list[tuple[str, str]]:
    """(key, what the README says it does) of the ``Try:`` sentence."""
    text = (ROOT / "README.md").read_text()
    m = re.search(r"Try: (.*?)\. `make demo-trace`", text, re.S)
    assert m, "the README's 'Try:' sentence is gone"
    sentence = " ".join(m.group(1).split())
    return re.findall(r"`([^`]+)` \(([^()]*)\)", sentence)


def test_readme_names_exactly_the_keys_this_test_walks() -> None:
    keys = [k for k, _ in readme_tour()]
    assert tuple(keys) == TOUR, keys
    label = re.search(r"type (\w{3})", dict(readme_tour())["g"])
    assert label and label.group(1) == "HHH"


def test_every_tour_key_is_in_the_help() -> None:
    app = GcsApp(live_timers=False)
    keys = {k for _t, rows_ in app.help_sections() for k, _d in rows_}
    names = {k2 for k in keys for k2 in k.split("/")}
    for key in TOUR:
        if key == "Enter":
            assert "Enter" in names or "enter" in names
        else:
            assert key.lower() in {n.lower() for n in names}, key


def test_the_tour_in_the_demo(tmp_path: Path) -> None:
    """The README's tour, keys and all, in ``mfswarm demo --speed 4``. This is the one flight
    test kept free-running (simulator and nodes on their own clocks, not lockstep), as the
    README's demo runs by default; every other flight test runs in lockstep."""
    n = 4
    session, base = demo_in_tmux("gcs-tour", tmp_path, "--vehicles", str(n), "--speed", "4",
                                 size=(80, 24))

    def key(k: str, literal: bool = False) -> None:
        if literal:
            tmux("send-keys", "-t", session, "-l", k)
        else:
            tmux("send-keys", "-t", session, TMUX.get(k, k))

    try:
        wait_screen(session, lambda t: len(rows(t)) == n and "OK 4" in t, 60, "4 vehicles")
        # T: arm and take off all
        key("T")
        wait_screen(session, lambda t: sum("TKO ok" in r for r in rows(t)) == n, 30,
                    "every vehicle acknowledges the take-off")
        wait_screen(session, lambda t: sum(re.search(r" HOLD .* (9\.\d|10\.\d) ", r) is not None
                                           for r in rows(t)) == n, 30,
                    "every vehicle holding at 10 m")
        # g: jump to a label; type HHH, then Enter
        key("g")
        wait_screen(session, lambda t: "Jump to label" in t, 10, "the label list")
        key("HHH", literal=True)
        wait_screen(session, lambda t: "match 'HHH'" in t, 10, "the list filtered to HHH")
        key("Enter")
        text = wait_screen(session, lambda t: "label HHH" in t, 10, "the cursor on HHH")
        # Enter: fly it, every node acknowledges
        key("Enter")
        key("1")
        wait_screen(session, lambda t: sum("SEL ok" in r for r in rows(t)) == n, 30,
                    "every node acknowledges the primitive")
        wait_screen(session, lambda t: sum(" HHH " in r for r in rows(t)) == n, 15,
                    "every node flies HHH (its heartbeat)")
        # E: engage, the swarm flies it
        key("E")
        wait_screen(session, lambda t: sum("ENG ok" in r for r in rows(t)) == n, 30,
                    "every node acknowledges the engage")
        wait_screen(session, lambda t: sum(" OFFBRD " in r for r in rows(t)) == n, 20,
                    "every vehicle flying OFFBOARD")
        # 1: the fleet: table, live descriptors, the map beside the table at 80 columns
        text = wait_screen(session, lambda t: "4 flying, live vs" in t, 15,
                           "the live descriptors against the prediction of HHH")
        # live value | the single-flight band and mean, or the filed mean without predictions
        assert "HHH #" in text and (" | filed " in text or " mean " in text), text
        assert braille(text) > 50, "the map beside the table at 80 x 24:\n" + text
        # 2: the map
        key("2")
        text = wait_screen(session, lambda t: braille(t) > 100 and not rows(t), 10, "the map")
        assert sum(ch in "1234" for line in text.splitlines()[2:-3] for ch in line) >= 1, text
        # 3: the repertoire
        key("3")
        wait_screen(session, lambda t: "loc ->" in t and "label HHH" in t, 10,
                    "the repertoire browser")
        # ?: every key, type to filter
        key("?")
        wait_screen(session, lambda t: "Everywhere" in t, 10, "the help")
        key("land", literal=True)
        text = wait_screen(session, lambda t: "land the selection" in t, 10, "filtered help")
        assert "take off" not in text
        key("Escape")
        wait_screen(session, lambda t: "Everywhere" not in t, 10, "help closed")
        # Ctrl+q: asks while vehicles are armed; y confirms; every process stops
        assert children_alive(base)
        key("Ctrl+q")
        wait_screen(session, lambda t: "ARMED: quit" in t, 10, "the quit question")
        key("y")
        text = wait_screen(session, lambda t: "DEMO-EXITED" in t, 20, "demo exit")
        assert "DEMO-EXITED 0" in text, text
        assert not wait_children_gone(base), children_alive(base)
        # after the flight: the report of the demo's own tlog (and its audit log beside it)
        (tlog,) = tmp_path.glob("demo-*.tlog")
        r = subprocess.run([sys.executable, "-m", "mfswarm_cli", "report", str(tlog), "--out",
                            str(tmp_path / "report")], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert f"{n} vehicles" in r.stdout and "1 primitive segment(s)" in r.stdout, r.stdout
        html = (tmp_path / "report" / "report.html").read_text()
        assert "primitive HHH #" in html and "SELECT_PRIMITIVE" in html
        assert f"{n}/{n}</span>" in html  # every node acknowledged the primitive
    finally:
        end_demo_session(session, base)
