"""``mfswarm repertoire``: inspect, export, import, label and predict repertoire files.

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

from repertoires.repertoire import (
    DESCRIPTOR_NAMES,
    WIDE_BAND_FRACTION,
    Elite,
    Repertoire,
    RepertoireError,
)


def _load(path: str) -> Repertoire:
    return Repertoire.load(path)


def band_text(el: Elite, digits: int = 2) -> str:
    """``E 0.36 [0.25-0.47]  N ...  L ...`` for an elite with a prediction (mean and q10-q90
    per descriptor; ``!`` after a band wider than a third of its axis), else its stored means."""
    p = el.prediction
    if p is None:
        return "  ".join(f"{n[0].upper()} {x:.{digits}f}" for n, x in zip(DESCRIPTOR_NAMES,
                                                                          el.descriptor,
                                                                          strict=True))
    return "  ".join(f"{n[0].upper()} {m:.{digits}f} [{lo:.{digits}f}-{hi:.{digits}f}]"
                     + ("!" if w else " ")
                     for n, m, lo, hi, w in zip(DESCRIPTOR_NAMES, p.mean, p.q10, p.q90, p.wide,
                                                strict=True))


def prediction_lines(rep: Repertoire) -> list[str]:
    """The ``predictions:`` and ``wide bands:`` lines of ``info``."""
    p = rep.predictions
    if p is None:
        return ["predictions:  none: the descriptors shown are the evolution means, not what "
                "one flight does; add them with 'mfswarm repertoire predict FILE'"]
    nev = np.unique(p.evals)
    sims = ("no elites" if nev.size == 0
            else f"{int(nev[0])} simulations per elite" if nev.size == 1
            else f"{int(nev.min())} .. {int(nev.max())} simulations per elite")
    made = dict(rep.provenance.extra.get("predictions") or {})
    when = f", {made['date']}" if made.get("date") else ""
    lines = [f"predictions:  {sims}, seed {p.seed} (simulation seed 2**63 + {p.seed}){when}; "
             "bands are q10-q90 of one flight"]
    wide = rep.wide_bands
    if wide is not None and len(rep):
        per_axis = ", ".join(f"{n} {int(wide[:, j].sum())}" for j, n in enumerate(
            DESCRIPTOR_NAMES))
        any_wide = int(wide.any(axis=1).sum())
        lines.append(f"wide bands:   {any_wide} elites ({100 * any_wide / len(rep):.1f} %) have "
                     f"a band wider than {WIDE_BAND_FRACTION:.2g} of an axis ({per_axis})")
        shift = np.abs(p.mean - rep.elites.descriptor).mean(axis=0)
        lines.append("mean |filed - predicted|: " + ", ".join(
            f"{n} {x:.3f}" for n, x in zip(DESCRIPTOR_NAMES, shift, strict=True)))
    return lines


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
    lines += prediction_lines(rep)
    labels = rep.labels
    if labels:
        what = ("predicted mean [q10-q90] of one flight, ! = band wider than "
                f"{WIDE_BAND_FRACTION:.2g} of the axis" if rep.predictions is not None
                else "stored descriptor means")
        lines.append(f"labels ({len(labels)}; {what}):")
        for name, cell in labels.items():
            el = rep.cell(cell)
            lines.append(f"  {name:<8} cell {_cell(cell):<9} flat {el.index:<6} "
                         f"{band_text(el)}  fitness {el.fitness:.4f}")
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


def cmd_predict(args: argparse.Namespace) -> int:
    """``mfswarm repertoire predict``."""
    import time

    from repertoires.labels import refresh_auto_labels
    from repertoires.predictions import add_predictions, checkpoint_path

    rep = _load(args.file)
    out = Path(args.out or args.file)
    digits = _digits(args.digits) if args.digits else None
    old = rep.predictions
    if (old is not None and not args.force and old.seed == args.seed
            and bool(np.all(old.evals == args.evals))):
        print(f"{args.file} already has predictions from {args.evals} simulations per elite "
              f"with seed {args.seed}; nothing to do (--force recomputes them)")
        if args.out and out != Path(args.file):
            rep.save(out)
            print(f"wrote {out}")
        return 0
    if args.evals < 100 and not args.quiet:
        print(f"note: --evals {args.evals}: quantiles from fewer than 100 simulations are rough; "
              "100 or more for predictions an operator goes by", file=sys.stderr)
    ckpt = checkpoint_path(out)

    def resumed(n: int) -> None:
        if n and not args.quiet:
            print(f"resuming from {ckpt}: {n} of {len(rep)} elites already simulated",
                  file=sys.stderr)

    t0 = time.perf_counter()
    try:
        new = add_predictions(rep, evals=args.evals, seed=args.seed, dask=args.dask,
                              workers=args.workers,
                              progress=not args.quiet and sys.stderr.isatty(), checkpoint=ckpt,
                              on_resume=resumed)
    except KeyboardInterrupt:
        if ckpt.exists():
            print(f"interrupted; the simulations so far are kept in {ckpt}: run the same "
                  "command again to continue", file=sys.stderr)
        raise
    seconds = time.perf_counter() - t0
    relabelled, moves = refresh_auto_labels(new, digits)
    if args.relabel:
        new = relabelled
    new.save(out)
    if args.quiet:
        return 0
    sims = len(rep) * args.evals
    print(f"wrote {out}: predictions for {len(rep)} elites x {args.evals} simulations (seed "
          f"{args.seed}) in {seconds:.0f} s ({sims / max(seconds, 1e-9):.0f} sims/s); id "
          f"0x{new.repertoire_id:06x} unchanged")
    for line in prediction_lines(new)[1:]:
        print(line)
    if moves:
        verb = "moved" if args.relabel else "would move"
        print(f"automatic labels by the prediction means: {len(moves)} {verb}: " + ", ".join(
            f"{k} {_cell(a)}->{_cell(b)}" for k, (a, b) in moves.items()))
        if not args.relabel:
            print("  (labels kept as they were; --relabel applies it)")
    return 0


def _cell(c: tuple[int, int, int] | None) -> str:
    return "-" if c is None else ",".join(map(str, c))


def _digits(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise RepertoireError(f"--digits {text!r}: expected digits like 4,7") from None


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
    digits: tuple[int, ...] = _digits(args.digits) if args.digits else ()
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
    """Add ``repertoire`` with subcommands ``info``, ``export``, ``import``, ``label``,
    ``predict``."""
    p = sub.add_parser(
        "repertoire", help="inspect, export, import, label and predict repertoire files",
        description="Inspect, export, import, label and predict mfswarm repertoire files (.npz). "
        "Cells are (i_e, i_n, i_l): exploration, network, localization bin, in the scenario's "
        "grid.")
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

    from repertoires.cli_evolve import _SCALE_HELP, _add_backend_args, _nonneg, _positive

    q = rsub.add_parser(
        "predict", formatter_class=argparse.RawDescriptionHelpFormatter,
        help="add single-flight predictions (mean and q10-q90 of one flight) to a file",
        description="Simulate every elite --evals more times with random streams no evolution "
        "uses (seed 2**63 + --seed) and store, per elite and descriptor, the mean and the 10 % "
        "and 90 % quantiles of ONE simulation: what one flight of that primitive does. The "
        "ground station, 'info', automatic labels and queries then go by them. The id does not "
        "change (the drones' copy stays valid). Works on any repertoire file, the published "
        "one too. Costs elites x --evals simulations; interrupted (Ctrl-C, kill) it continues "
        "where it stopped when the same command is run again.",
        epilog=_SCALE_HELP)
    q.add_argument("file", metavar="FILE", help="repertoire file (.npz), rewritten in place "
                   "unless --out is given")
    q.add_argument("--evals", type=_positive, default=100, metavar="N",
                   help="simulations per elite (default 100; the quantiles need >= 100)")
    q.add_argument("--seed", type=_nonneg, default=0, metavar="S",
                   help="prediction seed, 0 <= S < 2**63 (default 0)")
    q.add_argument("--out", default=None, metavar="FILE2",
                   help="write to this file instead of rewriting FILE")
    q.add_argument("--relabel", action="store_true",
                   help="recompute the automatic labels (LLL, HM7 ...; other labels are kept) "
                   "from the prediction means; without it the labels stay and the ones that "
                   "would move are listed")
    q.add_argument("--digits", default="", metavar="D,D",
                   help="with --relabel: localization digits to label (default: the digits the "
                   "file's automatic labels use, e.g. 4,7 for the published file)")
    q.add_argument("--force", action="store_true",
                   help="recompute even if FILE has predictions with these --evals and --seed")
    _add_backend_args(q)
    q.set_defaults(func=cmd_predict)
    return p


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point: ``python -m repertoires.cli_repertoire SUBCOMMAND ...``."""
    from mfbase.cliutil import standalone

    return standalone(register, argv, "repertoire")

if __name__ == "__main__":
    sys.exit(main())
