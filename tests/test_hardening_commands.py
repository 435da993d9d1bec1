"""Issue 16 items 12 and 16: command-line mistakes get one line naming the flag the user typed,
exit code 2, and nothing starts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mfbase.cliutil import standalone
from sim.flighttest import free_port


def one_line(capsys: pytest.CaptureFixture[str], *words: str, absent: tuple[str, ...] = ()
             ) -> None:
    cap = capsys.readouterr()
    err = cap.err
    assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err, err
    assert "\x1b[" not in cap.out + cap.err  # no terminal escape codes around it
    for w in words:
        assert w in err, (w, err)
    for w in absent:
        assert w not in err, (w, err)


@pytest.mark.parametrize("sysid", ["999", "-1", "0", "251"])
def test_onboard_sysid_outside_the_mavlink_range(sysid: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from onboard.cli import register

    assert standalone(register, ["onboard", "--sysid", sysid, "--autopilot",
                                 "udpout:127.0.0.1:14601", "--swarm",
                                 "udpout:127.0.0.1:14600"]) == 2
    one_line(capsys, "--sysid must be in 1..250", sysid)


def test_demo_and_gcs_errors_name_the_flag_given(capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli import register

    assert standalone(register, ["demo", "--headless", "--gcs", "udp:nohost"]) == 2
    one_line(capsys, "--gcs 'udp:nohost'", "missing HOST:PORT", absent=("--connect",))
    assert standalone(register, ["gcs", "--swarm", "udp:nohost"]) == 2
    one_line(capsys, "--swarm 'udp:nohost'", absent=("--connect",))
    port = free_port()  # a free --gcs, so that the check reached is --also-gcs's
    for bad in ("udpout:127.0.0.1:14551", f"udp:127.0.0.1:{port}", "udp:nohost"):
        assert standalone(register, ["demo", "--headless", "--gcs", f"udp:127.0.0.1:{port}",
                                     "--also-gcs", bad]) == 2
        one_line(capsys, f"--also-gcs {bad!r}", absent=("--connect",))


@pytest.mark.parametrize("argv,words", [
    (["--connect", "udpin:10.99.99.99:14550"], ("--connect", "cannot listen on 10.99.99.99")),
    (["--swarm", "udpout:no.such.host.invalid:14600"], ("--swarm", "cannot resolve host")),
    (["--connect", "serial:/dev/ttyNO_SUCH_RADIO:57600"], ("--connect", "no such device")),
])
def test_gcs_link_errors_come_before_the_terminal_ui(argv: list[str], words: tuple[str, ...],
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """The links are tried before the UI takes the terminal: a plain line, no escape codes."""
    from gcs.cli import register

    assert standalone(register, ["gcs", *argv]) == 2
    one_line(capsys, *words)


def test_fault_on_a_vehicle_that_does_not_exist(capsys: pytest.CaptureFixture[str]) -> None:
    from sim.cli_mavsim import register

    assert standalone(register, ["sim", "--vehicles", "2", "--gcs", "none", "--fault",
                                 "kill:7"]) == 2
    one_line(capsys, "--fault 'kill:7': vehicle 7 does not exist", "vehicles 1..2",
             absent=("KIND one of",))
    assert standalone(register, ["sim", "--vehicles", "2", "--gcs", "none", "--fault",
                                 "30@kill:1-1000000000"]) == 2
    one_line(capsys, "vehicle 3 does not exist")
    assert standalone(register, ["sim", "--vehicles", "2", "--gcs", "none", "--fault",
                                 "explode:1"]) == 2
    one_line(capsys, "KIND one of")


def test_files_holding_python_objects_are_called_that(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """numpy's "allow_pickle=False" is an option the user cannot and must not change."""
    from repertoires import cli_repertoire, cli_simulate
    from repertoires.published import SHIPPED_NPZ

    obj = tmp_path / "g.npy"
    np.save(obj, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(obj)]) == 2
    one_line(capsys, "holds Python objects", absent=("allow_pickle",))
    with np.load(SHIPPED_NPZ) as z:
        members = {k: z[k] for k in z.files}
    members["genome"] = np.array([{"x": 1}], dtype=object)
    rep = tmp_path / "r.npz"
    np.savez(rep, **members)
    assert standalone(cli_repertoire.register, ["repertoire", "info", str(rep)]) == 2
    one_line(capsys, "holds Python objects", absent=("allow_pickle",))
    from onboard.cli import register as onboard_register

    assert standalone(onboard_register, ["onboard", "--sim", "1", "--repertoire", str(rep)]) == 2
    one_line(capsys, "holds Python objects", absent=("allow_pickle",))
    np.savez(tmp_path / "a.npz", a=np.arange(3))
    assert standalone(cli_simulate.register, ["simulate", "--genome",
                                              str(tmp_path / "a.npz")]) == 2
    one_line(capsys, "an .npz archive, not a genome", "--repertoire FILE")


def test_onboard_refuses_genomes_outside_its_scenario_bounds(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--scenario`` with the paper text's k in [-2, 2] and a repertoire evolved with k in
    [-5, 5]: the node names the first elite it must not fly, the gene and the bound, and no
    link opens. The repertoire's own scenario is accepted."""
    import yaml

    from mfbase.scenario import Scenario, preset_path
    from onboard.cli import build_nodes, register
    from onboard.repfile import read_flight_repertoire

    rep_path = Path(__file__).resolve().parents[1] / "repertoires" / "default.npz"
    rep = read_flight_repertoire(rep_path)
    data = yaml.safe_load(preset_path("default").read_text())
    data["name"] = "paper-k"
    data["genome"] = {"bounds": "paper_text"}
    narrow = tmp_path / "paper-k.yaml"
    narrow.write_text(yaml.safe_dump(data))
    lo, hi = Scenario.load(str(narrow)).bounds_arrays()
    rows = np.flatnonzero(~((rep.genome >= lo) & (rep.genome <= hi)).all(axis=1))
    assert len(rows), "the test needs an elite outside k in [-2, 2]"
    r = int(rows[0])
    gene = int(np.flatnonzero(~((rep.genome[r] >= lo) & (rep.genome[r] <= hi)))[0])

    assert standalone(register, ["onboard", "--sim", "2", "--port-base", "47000",
                                 "--duration", "1",  # were it to start, it stops by itself
                                 "--repertoire", str(rep_path), "--scenario", str(narrow)]) == 2
    one_line(capsys, f"repertoire file {rep_path}: elite {rep.elite_name(r)}",
             f"gene k{gene + 1} = {float(rep.genome[r, gene])!r}", "'paper-k' bounds [-2, 2]",
             "evolved under scenario 'default'")
    # its own scenario (no --scenario) and the same bounds written out are fine
    import argparse

    ns = argparse.Namespace(repertoire=rep_path, scenario=None, primitive=None, speed=1.0,
                            lockstep=False, sysid=None, setpoint_hz=10.0, altitude=20.0,
                            hold_on_gcs_loss=False, fence_margin=20.0, seed=0, engage=False,
                            sim=1, autopilot=None, swarm=None, port_base=47100,
                            host="127.0.0.1")
    assert len(build_nodes(ns)) == 1


def test_version_flag_prints_the_installed_version(capsys: pytest.CaptureFixture[str]) -> None:
    """``mfswarm --version``: the version pip installed (what a bug report and the ground
    station's audit log name), exit 0."""
    from importlib.metadata import version

    import mfswarm_cli

    with pytest.raises(SystemExit) as exc:
        mfswarm_cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"mfswarm {version('mfswarm')}"
