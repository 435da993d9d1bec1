"""``mfswarm repertoire``: inspect, export, import and label repertoire files.

``register(sub)`` adds the command to the ``mfswarm`` dispatcher's subparsers; each subcommand's
``func`` takes the parsed namespace and returns an exit code. Bad input raises
:class:`RepertoireError` (printed as one line, exit code 2, by the dispatcher and by :func:`main`).

Run standalone as ``python -m repertoires.cli_repertoire SUBCOMMAND ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from repertoires.repertoire import DESCRIPTOR_NAMES, Repertoire, RepertoireError


def _load(path: str) -> Repertoire:
    return Repertoire.load(path)


def format_info(rep: Repertoire, path: str | None = None) -> str:
    """The ``info`` summary as text (one item per line)."""
    e = rep.elites
    p = rep.provenance
    lines = []
    if path:
        lines.append(f"file:         {path}")
    lines += [
        f"id:           0x{rep.repertoire_id:06x} ({rep.repertoire_id})",
        f"scenario:     {rep.scenario.name}",
        f"grid:         {' x '.join(str(d) for d in rep.dims)} (exploration, network, "
        f"localization) = {rep.n_cells} cells",
        f"elites:       {len(rep)}",
        f"coverage:     {100 * rep.coverage:.2f} %",
        f"QD-score:     {rep.qd_score:.4f} (sum of fitness, offset 0)",
    ]
    if len(rep):
        lines.append(f"fitness:      {float(np.min(e.fitness)):.4f} .. "
                     f"{float(np.max(e.fitness)):.4f} (median "
                     f"{float(np.median(e.fitness)):.4f})")
        nev = np.unique(e.n_evals)
        lines.append("evaluations:  " + (f"{int(nev[0])} per elite" if nev.size == 1 else
                                         f"{int(nev.min())} .. {int(nev.max())} per elite"))
        for j, name in enumerate(DESCRIPTOR_NAMES):
            col, cells = e.descriptor[:, j], e.cells[:, j]
            lines.append(f"{name + ':':<14}{float(col.min()):.5g} .. {float(col.max()):.5g} "
                         f"(bins {int(cells.min())}..{int(cells.max())} of {rep.dims[j]}; "
                         f"range {rep.ranges[j][0]:g}..{rep.ranges[j][1]:g})")
    lines.append(f"budget:       {json.dumps(dict(p.budget), sort_keys=True) or '{}'}")
    lines.append(f"seed:         {p.seed if p.seed is not None else 'unknown'}")
    lines.append(f"software:     {p.software_version}")
    lines.append(f"date:         {p.date}")
    if p.source:
        lines.append(f"source:       {p.source}")
    labels = rep.labels
    if labels:
        lines.append(f"labels ({len(labels)}):")
        for name, cell in labels.items():
            el = rep.cell(cell)
            d = ", ".join(f"{x:.3f}" for x in el.descriptor)
            lines.append(f"  {name:<8} cell {cell[0]},{cell[1]},{cell[2]}  flat {el.index:<6} "
                         f"descriptors {d}  fitness {el.fitness:.4f}")
    else:
        lines.append("labels:       none")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int:
    rep = _load(args.file)
    print(format_info(rep, args.file))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    rep = _load(args.file)
    rep.to_csv(args.csv)
    print(f"wrote {args.csv}: {len(rep)} elites (id 0x{rep.repertoire_id:06x})")
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    src = Path(args.csv)
    try:
        with src.open(encoding="utf-8") as f:
            first = f.readline()
    except OSError as exc:
        raise RepertoireError(f"CSV file {src}: cannot read it ({exc.strerror})") from None
    if first.startswith("i_expl,i_loc,i_net"):
        # the published FFI 2020 CSV: convert with its provenance and check every cell
        from repertoires.published import load_published

        if args.scenario not in (None, "frontiers2020"):
            raise RepertoireError(f"CSV file {src} is the published FFI 2020 repertoire, "
                                  "evaluated under frontiers2020; drop --scenario")
        rep = load_published(src, labels=not args.no_auto_labels)
    else:
        rep = Repertoire.from_csv(src, scenario=args.scenario)
        if args.auto_labels:
            from repertoires.labels import apply_auto_labels

            rep = apply_auto_labels(rep)
    rep.save(args.out)
    print(f"wrote {args.out}: {rep!r}")
    return 0


def _parse_assignment(text: str) -> tuple[str, tuple[int, int, int] | None]:
    name, sep, where = text.partition("=")
    if not sep or not name:
        raise RepertoireError(f"label {text!r}: expected NAME=I_E,I_N,I_L (e.g. HM7=6,60,6) or "
                              "NAME= to remove it")
    if where == "":
        return name, None
    try:
        cell = tuple(int(x) for x in where.split(","))
    except ValueError:
        raise RepertoireError(f"label {text!r}: the cell must be three integers "
                              "I_E,I_N,I_L") from None
    if len(cell) != 3:
        raise RepertoireError(f"label {text!r}: the cell must be three integers I_E,I_N,I_L "
                              "(exploration, network, localization bins)")
    return name, cell  # type: ignore[return-value]


def cmd_label(args: argparse.Namespace) -> int:
    rep = _load(args.file)
    digits: tuple[int, ...] = ()
    if args.digits:
        try:
            digits = tuple(int(x) for x in args.digits.split(","))
        except ValueError:
            raise RepertoireError(f"--digits {args.digits!r}: expected digits like 4,7") from None
    manual = dict(_parse_assignment(a) for a in args.assignments)
    if args.clear:
        rep = rep.with_labels({}, replace_all=True)
    if manual:
        try:
            rep = rep.with_labels(manual)
        except RepertoireError as exc:
            raise RepertoireError(f"{args.file}: {exc}") from None
    if args.auto or digits:
        from repertoires.labels import apply_auto_labels

        rep = apply_auto_labels(rep, digits)
    if not (manual or args.auto or digits or args.clear):
        raise RepertoireError("nothing to do: give NAME=I_E,I_N,I_L assignments, --auto or "
                              "--clear")
    rep.save(args.out or args.file)
    labels = rep.labels
    print(f"wrote {args.out or args.file}: {len(labels)} labels: "
          + (", ".join(f"{k}={','.join(map(str, c))}" for k, c in labels.items()) or "none"))
    return 0


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``repertoire`` with subcommands ``info``, ``export``, ``import``, ``label``."""
    p = sub.add_parser(
        "repertoire", help="inspect, export, import and label repertoire files",
        description="Inspect, export, import and label mfswarm repertoire files (.npz). Cells are "
        "(i_e, i_n, i_l): exploration, network, localization bin, in the scenario's grid.")
    rsub = p.add_subparsers(dest="repertoire_command", metavar="SUBCOMMAND", required=True)

    q = rsub.add_parser("info", help="summary: id, scenario, budget, elites, coverage, QD-score",
                        description="Print a repertoire's id (hex and decimal; the value the "
                        "ground station sends as param2), scenario, grid, elites, coverage, "
                        "QD-score, fitness and descriptor ranges, provenance and labels.")
    q.add_argument("file", metavar="FILE", help="repertoire file (.npz)")
    q.set_defaults(func=cmd_info)

    q = rsub.add_parser("export", help="write the elites as CSV",
                        description="Write one CSV row per elite (floats exact via repr), with "
                        "the scenario and provenance on leading '#' lines. Read it with "
                        "pandas.read_csv(path, comment='#').")
    q.add_argument("file", metavar="FILE", help="repertoire file (.npz)")
    q.add_argument("--csv", required=True, metavar="OUT", help="CSV file to write")
    q.set_defaults(func=cmd_export)

    q = rsub.add_parser("import", help="build a repertoire file from a CSV",
                        description="Build a repertoire file from a CSV written by 'export' (or "
                        "any CSV with columns exploration, network, localization, fitness, "
                        "k1..k8, t1..t8, c1..c8, s1..s8), or from the published FFI 2020 CSV "
                        "(recognised by its i_expl,i_loc,i_net header and converted under "
                        "frontiers2020 with its provenance and automatic labels).")
    q.add_argument("csv", metavar="CSV", help="CSV file to read")
    q.add_argument("--out", required=True, metavar="FILE", help="repertoire file to write (.npz)")
    q.add_argument("--scenario", default=None, metavar="NAME",
                   help="scenario (preset name or YAML path) the elites were evaluated under; "
                   "required if the CSV has no '# scenario_yaml:' line, overrides it otherwise")
    q.add_argument("--auto-labels", action="store_true",
                   help="add the automatic L/M/H boundary labels (kept labels win)")
    q.add_argument("--no-auto-labels", action="store_true",
                   help="published CSV only: do not add the automatic labels")
    q.set_defaults(func=cmd_import)

    q = rsub.add_parser(
        "label", help="name primitives (manual NAME=I_E,I_N,I_L or automatic --auto)",
        description="Set labels and write the file again atomically. A label moves if it "
        "already exists; an elite has at most one label. Manual labels win over automatic ones. "
        "Labels are not part of the repertoire id.",
        epilog="Options go before FILE or after the assignments. Example: mfswarm repertoire "
        "label --clear rep.npz HM7=6,60,6 LL4=0,20,3")
    q.add_argument("file", metavar="FILE", help="repertoire file (.npz), rewritten in place "
                   "unless --out is given")
    q.add_argument("assignments", nargs="*", metavar="NAME=I_E,I_N,I_L",
                   help="label the elite in cell (i_e, i_n, i_l) (exploration, network, "
                   "localization bins); 'NAME=' removes the label; an empty cell is an error")
    q.add_argument("--auto", action="store_true",
                   help="add the automatic L/M/H boundary labels (repertoires.labels) where they "
                   "do not clash with existing labels")
    q.add_argument("--digits", default="", metavar="D,D",
                   help="also label localization digits, e.g. 4,7 for [0.3, 0.4) and "
                   "[0.6, 0.7) (implies --auto)")
    q.add_argument("--clear", action="store_true", help="remove all labels first")
    q.add_argument("--out", default=None, metavar="FILE",
                   help="write to this file instead of rewriting FILE")
    q.set_defaults(func=cmd_label)
    return p


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point: ``python -m repertoires.cli_repertoire SUBCOMMAND ...``."""
    from onboard.cliutil import standalone

    return standalone(register, argv, "repertoire")

if __name__ == "__main__":
    sys.exit(main())
