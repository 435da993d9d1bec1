"""The import graph is one-way and shows the base layer (issue 14; docs/design.md, "Packages").

Every module's imports are read with :mod:`ast` (all of them: top level, inside functions, under
``TYPE_CHECKING``), so a lazy import that reaches upwards counts as much as a top-level one:

* ``mfbase`` imports none of ``onboard``, ``sim``, ``repertoires``, ``gcs``;
* ``onboard`` only ``mfbase``; ``sim`` only ``onboard`` and ``mfbase``;
* ``repertoires`` only ``sim``, ``onboard`` and ``mfbase``;
* ``gcs`` only ``onboard``, ``mfbase``, ``repertoires`` and, of ``sim``, the descriptor and
  flight-log definitions (``sim.descriptors``, ``sim.flightlog``): never a simulator
  (``sim.kernel``, ``sim.mavsim``, ``sim.evaluate``) nor the ``sim`` package's own names.

``mfswarm_cli.py`` (the dispatcher over all of them), ``tests/`` and ``bench/`` sit above the
graph and are not checked.
"""

from __future__ import annotations

import ast
from pathlib import Path

from support import ROOT  # tests/ on sys.path

PACKAGES = ("mfbase", "onboard", "sim", "repertoires", "gcs")
#: package -> the other mfswarm packages it may import (whole packages).
MAY_IMPORT = {
    "mfbase": set(),
    "onboard": {"mfbase"},
    "sim": {"onboard", "mfbase"},
    "repertoires": {"sim", "onboard", "mfbase"},
    "gcs": {"onboard", "mfbase", "repertoires"},
}
#: package -> modules of an otherwise forbidden package it may import (and their submodules).
MAY_IMPORT_MODULES = {"gcs": ("sim.descriptors", "sim.flightlog")}


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imported(tree: ast.AST, module: str, is_package: bool, root: Path) -> list[tuple[int, str]]:
    """(line, dotted name) of every mfswarm module an AST imports. ``from X import y`` gives
    ``X.y`` when ``y`` is a submodule of ``X`` (a file or folder under ``root``), else ``X``;
    relative imports are resolved against ``module``."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = module.split(".") if is_package else module.split(".")[:-1]
                anchor = here[:len(here) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                sub_path = root.joinpath(*sub.split("."))
                is_module = sub_path.with_suffix(".py").is_file() or sub_path.is_dir()
                out.append((node.lineno, sub if is_module else base))
    return [(line, name) for line, name in out if name.split(".")[0] in PACKAGES]


def violations(root: Path) -> list[str]:
    """Every import in ``root``'s packages that breaks the one-way graph, as
    ``file:line: a imports b`` lines (empty when the graph holds)."""
    bad: list[str] = []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            module = _module_name(path, root)
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for line, name in _imported(tree, module, path.name == "__init__.py", root):
                top = name.split(".")[0]
                if top == pkg or top in MAY_IMPORT[pkg]:
                    continue
                allowed = MAY_IMPORT_MODULES.get(pkg, ())
                if any(name == m or name.startswith(m + ".") for m in allowed):
                    continue
                bad.append(f"{path.relative_to(root)}:{line}: {module} imports {name}")
    return bad


def test_the_import_graph_is_one_way() -> None:
    bad = violations(ROOT)
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def _exists(name: str, root: Path) -> bool:
    path = root.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def test_every_import_names_an_existing_module() -> None:
    """A module that moved leaves no import of its old name behind (relative ones included)."""
    missing = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            module = _module_name(path, ROOT)
            for line, name in _imported(tree, module, path.name == "__init__.py", ROOT):
                if not _exists(name, ROOT):
                    missing.append(f"{path.relative_to(ROOT)}:{line}: {name}")
    assert not missing, "imports of modules that do not exist:\n" + "\n".join(missing)


def test_every_package_is_seen() -> None:
    """The check reads real trees: each package has modules and the known edges are found (a
    walker that saw nothing would pass the test above vacuously)."""
    seen: dict[str, set[str]] = {}
    for pkg in PACKAGES:
        paths = list((ROOT / pkg).rglob("*.py"))
        assert len(paths) >= 2, pkg
        names: set[str] = set()
        for path in paths:
            tree = ast.parse(path.read_text(encoding="utf-8"))
            names |= {n for _, n in _imported(tree, _module_name(path, ROOT),
                                               path.name == "__init__.py", ROOT)}
        seen[pkg] = {n.split(".")[0] for n in names} - {pkg}
    assert seen["mfbase"] == set()
    assert seen["onboard"] == {"mfbase"}
    assert seen["sim"] == {"onboard", "mfbase"}
    assert seen["repertoires"] == {"sim", "onboard", "mfbase"}
    assert seen["gcs"] == {"onboard", "mfbase", "repertoires", "sim"}


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").write_text("")
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


def test_planted_bad_imports_are_found(tmp_path: Path) -> None:
    root = _tree(tmp_path, {
        "sim/kernel.py": "", "sim/flightlog.py": "", "sim/mavsim/__init__.py": "",
        "gcs/ok.py": "from sim.flightlog import x\nfrom sim import flightlog\nimport mfbase\n",
        "mfbase/lazy.py": "def f():\n    from onboard.controller import g\n",
        "onboard/up.py": "import sim.kernel\n",
        "sim/up.py": "from repertoires import Repertoire\n",
        "repertoires/up.py": "from gcs.app import App\n",
        "gcs/sim1.py": "from sim import kernel\n",
        "gcs/sim2.py": "from sim.mavsim.world import World\n",
        "gcs/sim3.py": "from sim import Scenario\n",
    })
    bad = violations(root)
    found = {line.split(":")[0] for line in bad}
    assert found == {"mfbase/lazy.py", "onboard/up.py", "sim/up.py", "repertoires/up.py",
                     "gcs/sim1.py", "gcs/sim2.py", "gcs/sim3.py"}, bad
    assert "mfbase/lazy.py:2: mfbase.lazy imports onboard.controller" in bad
