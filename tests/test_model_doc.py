"""Every "MODEL x.y" citation in the repository names a section of docs/model.md."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "model.md"
#: A citation: "MODEL" then section numbers joined by ",", "/" or "-" (a range of whole
#: sections), optionally "item(s) N[-M]" of a section's numbered list.
CITATION = re.compile(r"\bMODEL(?:\.md)?\s+(?P<secs>\d+(?:\.\d+)?(?:\s*[,/-]\s*\d+(?:\.\d+)?)*)"
                      r"(?:'s)?(?:\s+items?\s+(?P<items>\d+(?:\s*-\s*\d+)?))?")


def doc_sections(text: str) -> tuple[set[str], dict[str, set[int]]]:
    """Section numbers of the page's headings ("## 6." -> "6", "### 6.3" -> "6.3") and the
    numbered list items under each section heading."""
    sections: set[str] = set()
    items: dict[str, set[int]] = {}
    current = None
    for line in text.splitlines():
        m = re.match(r"#{2,3} (\d+(?:\.\d+)?)\.?\s", line)
        if m:
            current = m.group(1)
            sections.add(current)
            items.setdefault(current, set())
            continue
        m = re.match(r"(\d+)\. ", line)
        if m and current is not None:
            items[current].add(int(m.group(1)))
    return sections, items


def expand(secs: str) -> list[str]:
    """'1-6, 10' -> ['1', ..., '6', '10']; '5.1/5.3' -> ['5.1', '5.3']."""
    out: list[str] = []
    for part in re.split(r"\s*[,/]\s*", secs):
        if "-" in part:
            a, b = (int(x) for x in part.split("-"))
            out += [str(i) for i in range(a, b + 1)]
        else:
            out.append(part)
    return out


def cited_files() -> list[Path]:
    """The tracked (and untracked, not ignored) source and prose files of the repository."""
    res = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                         cwd=ROOT, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        pytest.skip("not a git checkout")
    return [ROOT / p for p in res.stdout.splitlines()
            if p.endswith((".py", ".md", ".yaml", ".tcss")) and (ROOT / p).is_file()
            and ROOT / p != Path(__file__).resolve()]


def test_expand_and_sections_parse():
    assert expand("1-6, 10") == ["1", "2", "3", "4", "5", "6", "10"]
    assert expand("5.1/5.3") == ["5.1", "5.3"]
    secs, items = doc_sections("## 11. Quirks\n\n1. a\n2. b\n### 6.3 Network\n")
    assert secs == {"11", "6.3"} and items["11"] == {1, 2}
    m = CITATION.search("labels (MODEL 11 items 14-15): x")
    assert m and m["secs"] == "11" and m["items"] == "14-15"


def test_every_model_citation_resolves():
    sections, items = doc_sections(DOC.read_text(encoding="utf-8"))
    assert {"0", "1.4", "4.3", "5.3", "6.3", "11", "12"} <= sections
    bad = []
    n = 0
    for path in cited_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for lineno, line in enumerate(text.splitlines(), 1):
            if "MODEL" not in line:
                continue
            for m in CITATION.finditer(line):
                n += 1
                where = f"{path.relative_to(ROOT)}:{lineno}: {m.group(0)!r}"
                secs = expand(m["secs"])
                missing = [s for s in secs if s not in sections]
                if missing:
                    bad.append(f"{where}: no section {', '.join(missing)}")
                elif m["items"]:
                    lo, _, hi = m["items"].partition("-")
                    wanted = range(int(lo), int(hi or lo) + 1)
                    if not set(wanted) <= items.get(secs[-1], set()):
                        bad.append(f"{where}: no such item in section {secs[-1]}")
            if re.search(r"MODEL\.md|docs/MODEL\b", line):  # any path to an outside MODEL doc
                bad.append(f"{path.relative_to(ROOT)}:{lineno}: cites a MODEL.md outside the "
                           "repository; cite 'MODEL x.y' (docs/model.md)")
    assert n > 50, f"only {n} citations found: is the pattern right?"
    assert not bad, "\n".join(bad)
