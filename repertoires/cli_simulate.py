"""``mfswarm simulate``: batch-simulate one primitive and report its descriptors and fitness."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from mfbase.cliutil import check_output_path
from mfbase.errors import MfswarmError
from mfbase.scenario import LIMITS_HELP
from onboard.repfile import load_error_text

GENOME_HELP = ("a genome file: .npy with 32 float64, or a text/CSV file with 32 numbers "
               "(k1..k8, t1..t8, c1..c8, s1..s8; one optional header line)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="batch-simulate one primitive: descriptors, fitness, trace figure",
        description="Simulate one primitive N times (run e flies emitter case e mod 5) and print "
        "its descriptors (mean +- std over runs) and fitness. Pick the primitive from the "
        "published repertoire, from any repertoire file, or give a genome file.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--published", metavar="CELL",
                     help="a published elite by its cell as in the paper's CSV, "
                     "'i_expl,i_loc,i_net' (e.g. 4,7,60)")
    src.add_argument("--repertoire", metavar="FILE", type=Path,
                     help="a repertoire file; pick the elite with --cell or --label")
    src.add_argument("--genome", metavar="FILE", type=Path, help=GENOME_HELP)
    p.add_argument("--cell", metavar="I,J,K",
                   help="with --repertoire: cell (i_exploration,i_network,i_localization)")
    p.add_argument("--label", help="with --repertoire: an elite's label, e.g. HM7")
    p.add_argument("--runs", type=int, default=5, metavar="N",
                   help="simulations (default 5, as in evolution)")
    p.add_argument("--scenario", metavar="NAME",
                   help="scenario preset or YAML path (default: the repertoire's own scenario; "
                   "'frontiers2020' for --published; 'default' for --genome); " + LIMITS_HELP)
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--trace", metavar="OUT.npz", type=Path,
                   help="write the full trace of one run (the run flying --emitter)")
    p.add_argument("--plot", metavar="OUT.png", type=Path,
                   help="write the trace figure of that run (paths, links, coverage, "
                   "predictions, emitter)")
    p.add_argument("--emitter", type=int, default=0, metavar="I",
                   help="emitter case of the traced run (default 0)")
    p.set_defaults(func=run)


def _parse_cell(text: str, what: str) -> tuple[int, int, int]:
    try:
        parts = tuple(int(x) for x in text.replace(" ", "").split(","))
    except ValueError:
        parts = ()
    if len(parts) != 3:
        raise MfswarmError(f"{what}: expected three integers 'a,b,c', got {text!r}")
    return parts  # type: ignore[return-value]


def _all_numbers(words: list[str]) -> bool:
    try:
        [float(w) for w in words]
    except ValueError:
        return False
    return True


def read_genome_file(path: Path) -> np.ndarray:
    """A (32,) float64 genome from ``path`` (see ``GENOME_HELP``)."""
    if not path.exists():
        raise MfswarmError(f"genome file {path} does not exist")
    try:
        with path.open("rb") as f:
            head = f.read(2)
    except OSError as exc:
        raise MfswarmError(f"genome file {path}: cannot read it ({exc.strerror})") from None
    if path.suffix == ".npz" or head == b"PK":
        raise MfswarmError(f"genome file {path}: an .npz archive, not a genome; " + GENOME_HELP
                           + " (a repertoire: --repertoire FILE --cell I,J,K or --label L)")
    try:
        if path.suffix == ".npy":
            g = np.load(path, allow_pickle=False)
        else:
            lines = [ln for ln in path.read_text(encoding="utf-8").splitlines()
                     if ln.strip() and not ln.lstrip().startswith("#")]
            rows = [ln.replace(",", " ").split() for ln in lines]
            if rows and not _all_numbers(rows[0]):
                rows = rows[1:]  # a header line such as k1,...,s8
            g = np.array([float(x) for row in rows for x in row])
    except UnicodeDecodeError:
        raise MfswarmError(f"genome file {path}: not text and not .npy; " + GENOME_HELP
                           ) from None
    except (ValueError, OSError) as exc:
        raise MfswarmError(f"genome file {path}: cannot read numbers ({load_error_text(exc)})"
                           ) from None
    g = np.asarray(g, dtype=np.float64).ravel()
    if g.shape != (32,):
        raise MfswarmError(f"genome file {path}: expected 32 numbers (k1..k8, t1..t8, c1..c8, "
                           f"s1..s8), found {g.size}")
    if not np.isfinite(g).all():
        raise MfswarmError(f"genome file {path}: gene {int(np.argmin(np.isfinite(g)))} is not "
                           "finite")
    return g


def run(args: argparse.Namespace) -> int:
    from repertoires.repertoire import Repertoire
    from sim import Scenario, evaluate

    if args.runs < 1:
        raise MfswarmError(f"--runs must be >= 1, got {args.runs}")
    for flag, path in (("--trace", args.trace), ("--plot", args.plot)):
        if path is not None:  # before the work, not after it
            check_output_path(path, flag)
    if (args.cell or args.label) and not args.repertoire:
        raise MfswarmError("--cell and --label go with --repertoire")
    published = None
    title = ""
    if args.published:
        from repertoires.published import load_shipped

        a, b, c = _parse_cell(args.published, "--published")
        rep = load_shipped()
        try:
            elite = rep.cell((a, c, b))
        except KeyError:
            raise MfswarmError(f"--published {args.published}: no published elite in that cell "
                               "(cells are i_expl,i_loc,i_net as in the paper's CSV; "
                               "see 'mfswarm repertoire export')") from None
        genome = np.array(elite.genome)
        published = elite
        scn_default = rep.scenario
        title = f"published ({a},{b},{c})"
    elif args.repertoire:
        rep = Repertoire.load(args.repertoire)
        if bool(args.cell) == bool(args.label):
            raise MfswarmError("with --repertoire give exactly one of --cell I,J,K or --label L")
        if args.label:
            try:
                elite = rep[args.label]
            except KeyError:
                raise MfswarmError(f"{args.repertoire}: no elite labelled {args.label!r} "
                                   f"(labels: {', '.join(sorted(rep.labels)) or 'none'})") from None
        else:
            cell = _parse_cell(args.cell, "--cell")
            try:
                elite = rep.cell(cell)
            except KeyError:
                raise MfswarmError(f"{args.repertoire}: cell {cell} is empty") from None
        genome = np.array(elite.genome)
        published = elite
        scn_default = rep.scenario
        title = elite.label or f"cell {elite.cell}"
    else:
        genome = read_genome_file(args.genome)
        scn_default = Scenario.load("default")
        title = args.genome.name
    scn = Scenario.load(args.scenario) if args.scenario else scn_default
    try:
        scn.check_genomes(genome, f"genome file {args.genome}" if args.genome
                          else f"genome {title}")
    except MfswarmError as exc:
        raise MfswarmError(f"{exc}; a genome of another scenario? give --scenario") from None
    if args.trace or args.plot:
        from sim.trace import MAX_TRACE_BYTES, trace_bytes

        if trace_bytes(scn) > MAX_TRACE_BYTES:  # refuse before the runs, not after them
            raise MfswarmError(f"--trace/--plot: scenario {scn.name!r} is too long to trace "
                               f"({trace_bytes(scn) / 1e9:.1f} GB, at most "
                               f"{MAX_TRACE_BYTES / 1e9:g} GB); drop --trace/--plot or "
                               "shorten time.duration_s")
    ev = evaluate(genome[None, :], scn, evals=args.runs, seed=args.seed)
    mean, std = ev.descriptors[0], ev.descriptor_std[0]
    cell = tuple(int(x) for x in scn.archive.index_of(mean))
    print(f"primitive   {title}")
    print(f"scenario    {scn.name}, {args.runs} runs, seed {args.seed}")
    halted = int((ev.snapshots[0] < scn.time.n_snapshots).sum())
    if halted:
        print(f"stalled     {halted} of {args.runs} runs halted early (stall rule)")
    ref = published.descriptor if published is not None else None
    head = "               mean      std" + ("     stored" if ref is not None else "")
    print(head)
    for i, name in enumerate(("exploration", "network", "localization")):
        line = f"{name:12s} {mean[i]:7.4f} ± {std[i]:6.4f}"
        if ref is not None:
            line += f"    {ref[i]:7.4f}"
        print(line)
    print(f"fitness      {ev.fitness[0]:7.4f}")
    line = f"cell         {cell} (exploration, network, localization)"
    if published is not None:
        line += f"; stored in {tuple(published.cell)}"
    print(line)
    if args.trace or args.plot:
        from sim.trace import simulate_trace

        tr = simulate_trace(genome, scn, seed=args.seed, emitter_index=args.emitter)
        if args.trace:
            tr.save(args.trace)
            print(f"trace       {args.trace}")
        if args.plot:
            from repertoires.trace_plot import plot_trace

            e, n, lo = tr.descriptors
            plot_trace(tr, args.plot, title=f"{title} — {scn.name}, emitter {args.emitter}: "
                       f"expl {e:.2f}, net {n:.2f}, loc {lo:.2f}")
            print(f"figure      {args.plot}")
    return 0
