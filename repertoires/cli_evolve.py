"""``mfswarm evolve`` and ``mfswarm reevaluate``.

``register(sub)`` adds both subcommands to the ``mfswarm`` dispatcher; each ``func`` takes the
parsed namespace and returns an exit code (0 ok, 2 bad input via :class:`MfswarmError`, 130
interrupted). Standalone: ``python -m repertoires.cli_evolve evolve|reevaluate ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mfbase.cliutil import check_output_path
from mfbase.errors import MfswarmError
from mfbase.scenario import LIMITS_HELP
from repertoires.noise import NOISE_DEFAULTS, NOISE_STRATEGIES

_SCALE_HELP = """\
where the simulations run (the result is identical for every choice):
  default          this process, all cores: the batch simulator runs every simulation of a
                   generation in parallel on numba threads (NUMBA_NUM_THREADS limits them).
                   This is the local multi-core path; nothing else is needed on one machine.
  --workers N      N local worker processes (one numba thread each) instead.
  --dask local     a dask.distributed LocalCluster (N workers with --workers, else one per core).
  --dask tcp://HOST:PORT
                   an existing Dask scheduler; start workers on each node with
                   'dask worker tcp://HOST:PORT --nthreads 1 --nworkers auto'. A task whose
                   worker dies is rerun elsewhere (retries), nothing is lost.
"""


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _nonneg(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def _share(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 <= v < 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {v}")
    return v


def _add_backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="evaluate on Dask: 'local' (start a LocalCluster) or the scheduler "
                        "address tcp://HOST:PORT")
    p.add_argument("--workers", type=_positive, default=None, metavar="N",
                   help="N local worker processes (without --dask), or the LocalCluster's "
                        "worker count (with --dask local); default: in-process on all cores")
    p.add_argument("--quiet", action="store_true", help="no progress bar / summary")


def _inputs(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected input numbers like 0,6; got {text!r}"
                                         ) from None
    if any(not 0 <= i <= 7 for i in out):
        raise argparse.ArgumentTypeError(f"inputs are 0..7; got {text!r}")
    return out


def cmd_evolve(args: argparse.Namespace) -> int:
    """``mfswarm evolve``."""
    from repertoires.evolve import EvolutionInterrupted, evolve

    try:
        res = evolve(args.out, args.scenario, init=args.init, batch=args.batch,
                     generations=args.generations, evals=args.evals, seed=args.seed,
                     emitter=args.emitter, mutation=args.mutation, resume=args.resume,
                     dask=args.dask, workers=args.workers,
                     progress=False if args.quiet else None,
                     disabled_inputs=args.disable_inputs, noise=args.noise,
                     noise_params={"max_samples": args.max_samples, "depth": args.depth,
                                   "reeval_share": args.reeval_share,
                                   "final_share": args.final_share},
                     predict=args.predict)
    except EvolutionInterrupted as exc:
        print(f"mfswarm evolve: {exc}", file=sys.stderr)
        return 130
    if not args.quiet:
        rep = res.repertoire
        t = res.totals
        over = 100 * (1 - t.eval_s / t.wall_s) if t.wall_s > 0 else 0.0
        print(f"{res.out / 'repertoire.npz'}: {len(rep)} elites, coverage "
              f"{100 * rep.coverage:.2f} %, QD-score {rep.qd_score:.3f}, id "
              f"0x{rep.repertoire_id:06x}")
        print(f"{t.simulations} simulations in {t.wall_s:.1f} s "
              f"({t.simulations / t.eval_s if t.eval_s else 0:.0f} sims/s evaluating, "
              f"archive+emitter overhead {over:.1f} %)")
        if rep.predictions is not None:
            print(f"predictions: {int(rep.predictions.evals[0]) if len(rep) else 0} fresh "
                  "simulations per elite (mean and q10-q90 of one flight) in repertoire.npz")
        if res.config.noise != "plain":
            print(f"--noise {res.config.noise}: {t.genomes} genomes, {t.resimulations} of the "
                  f"{t.simulations} simulations re-evaluated stored genomes; elites' means over "
                  f"{int(rep.elites.n_evals.min()) if len(rep) else 0}-"
                  f"{int(rep.elites.n_evals.max()) if len(rep) else 0} simulations")
    return 0


def _evals_list(text: str) -> tuple[int, ...]:
    """``20`` or ``20,50,100`` -> the evaluation counts (each >= 1, no repeats)."""
    out = tuple(_positive(part.strip()) for part in text.split(","))
    if len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"repeated count in {text!r}")
    return out


def cmd_reevaluate(args: argparse.Namespace) -> int:
    """``mfswarm reevaluate``."""
    from repertoires.reevaluate import reevaluate_many
    from repertoires.repertoire import Repertoire

    counts: tuple[int, ...] = args.evals
    if len(counts) > 1 and "{evals}" not in args.out:
        raise MfswarmError(f"--evals {','.join(map(str, counts))} writes one file per count: "
                           "put {evals} in --out, e.g. --out 'reeval{evals}.npz'")
    outs = [Path(args.out.replace("{evals}", str(R))) for R in counts]
    for out in outs:
        check_output_path(out, "--out")  # before the simulations, not after them
        if out.resolve() == Path(args.file).resolve():
            raise MfswarmError(f"--out {out} is the input file; write the re-evaluated "
                               "repertoire to a new file")
    rep = Repertoire.load(args.file)
    results = reevaluate_many(rep, counts, seed=args.seed, dask=args.dask, workers=args.workers,
                              progress=not args.quiet and sys.stderr.isatty())
    for out, (new, report) in zip(outs, results, strict=True):
        new.save(out)
        if args.json:
            print(json.dumps(report.as_dict(), sort_keys=True))
        elif not args.quiet:
            print(report.text())
            print(f"written {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``evolve`` and ``reevaluate`` to the dispatcher's subparsers."""
    p = sub.add_parser(
        "evolve", formatter_class=argparse.RawDescriptionHelpFormatter,
        help="evolve a repertoire with MAP-Elites (resumable, local or on Dask)",
        description="Evolve a repertoire with MAP-Elites: an initial batch of random genomes, "
                    "then generations of offspring of uniformly chosen elites, each evaluated "
                    "--evals times. Writes DIR/checkpoint after every generation, DIR/log.csv, "
                    "and at the end DIR/repertoire.npz, DIR/repertoire.png, DIR/run.json. "
                    "Budget defaults come from the scenario's 'evolution' section.",
        epilog=_SCALE_HELP + "\nCtrl-C stops after saving (exit 130); --resume continues "
               "exactly where the last finished generation left off, also after kill -9.")
    p.add_argument("--scenario", default=None,
                   help="preset name (default, frontiers2020) or YAML path; required for a new "
                        "run, optional with --resume (taken from the checkpoint); "
                        + LIMITS_HELP)
    p.add_argument("--out", required=True, metavar="DIR", help="run directory")
    p.add_argument("--init", type=_positive, default=None,
                   help="initial random genomes (scenario default: 200)")
    p.add_argument("--batch", type=_positive, default=None,
                   help="offspring per generation (scenario default: 200)")
    p.add_argument("--generations", type=_nonneg, default=None,
                   help="generations after the initial batch (scenario default: 200); may be "
                        "raised on --resume to extend a run")
    p.add_argument("--evals", type=_positive, default=None,
                   help="simulations per genome, descriptors averaged (scenario default: 5)")
    p.add_argument("--seed", type=_nonneg, default=None, help="master seed (default 0)")
    p.add_argument("--emitter", choices=("paper", "iso_line", "cma_me"), default=None,
                   help="paper: the paper's one-gene Gaussian mutation (default); iso_line: "
                        "ribs Iso+LineDD (also with the robust --noise strategies); cma_me: "
                        "ribs CMA-ME (5 CMA-ES emitters; --noise plain only)")
    p.add_argument("--mutation", choices=("ffi2020", "uniform"), default=None,
                   help="paper emitter's gene choice: uniform over the 32 genes, or ffi2020 "
                        "(the original's index bug: c1 and s1 never mutate); default from "
                        "the scenario")
    p.add_argument("--disable-inputs", metavar="I,J", type=_inputs, default=None,
                   help="switch controller inputs off in every simulation (the ablation "
                        "study): 0-5 neighbours 1-6, 6 least-visited cell, 7 emitter estimate")
    p.add_argument("--noise", choices=NOISE_STRATEGIES, default=None,
                   help="noise handling (same simulation budget for all): plain, the paper's "
                        "(default; each genome --evals simulations, filed once); adaptive "
                        "(Justesen et al. 2019: challenged elites and their challengers get "
                        "more samples); deep-grid (Flageat & Cully 2020: --depth genomes per "
                        "cell, parents re-evaluated); archive-sampling (Flageat et al. 2023: "
                        "the least-sampled elites re-evaluated every generation, --depth per "
                        "cell). A sample is --evals simulations; means average all samples")
    p.add_argument("--max-samples", type=_positive, default=None, metavar="N",
                   help="--noise adaptive: most samples per genome (default "
                        f"{NOISE_DEFAULTS['adaptive']['max_samples']})")
    p.add_argument("--depth", type=_positive, default=None, metavar="N",
                   help="--noise deep-grid / archive-sampling: genomes kept per cell "
                        f"(default {NOISE_DEFAULTS['deep-grid']['depth']} / "
                        f"{NOISE_DEFAULTS['archive-sampling']['depth']})")
    p.add_argument("--reeval-share", type=_share, default=None, metavar="F",
                   help="--noise archive-sampling: share of each generation's simulations "
                        "spent re-evaluating elites, in [0, 1) (default "
                        f"{NOISE_DEFAULTS['archive-sampling']['reeval_share']})")
    p.add_argument("--predict", type=_nonneg, default=None, metavar="N",
                   help="at the end, add single-flight predictions (mean and q10-q90 of one "
                        "flight) from N fresh simulations per elite to repertoire.npz, as "
                        "'mfswarm repertoire predict' does; 100 or more for an operator "
                        "(default: none; not counted in the evolution budget)")
    p.add_argument("--final-share", type=_share, default=None, metavar="F",
                   help="--noise archive-sampling: share of the budget kept for the end, "
                        "spent only re-evaluating elites (default "
                        f"{NOISE_DEFAULTS['archive-sampling']['final_share']})")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in DIR from its checkpoint (omitted settings are "
                        "taken from it; differing ones are refused)")
    _add_backend_args(p)
    p.set_defaults(func=cmd_evolve)

    r = sub.add_parser(
        "reevaluate", formatter_class=argparse.RawDescriptionHelpFormatter,
        help="re-simulate every elite N times and re-file it (the paper's Table 1)",
        description="Re-simulate every elite of FILE --evals times, re-file it by its new "
                    "descriptor mean into a fresh archive (several in one cell: the fittest "
                    "stays), store per-elite mean, std and n_evals in --out, and report how "
                    "many elites stayed in their cell ('retained') and the corrected QD-score.",
        epilog=_SCALE_HELP)
    r.add_argument("file", metavar="FILE", help="repertoire file (.npz)")
    r.add_argument("--evals", type=_evals_list, required=True, metavar="N[,N...]",
                   help="simulations per elite, e.g. 20; several (20,50,100) cost as much as "
                        "the largest: the first 20 of 100 simulations are the 20-simulation "
                        "re-evaluation")
    r.add_argument("--out", required=True, metavar="FILE2",
                   help="re-evaluated repertoire; with several --evals a pattern with {evals}, "
                        "e.g. 'reeval{evals}.npz'")
    r.add_argument("--seed", type=_nonneg, default=1, help="simulation seed (default 1)")
    r.add_argument("--json", action="store_true", help="print the report as one JSON line")
    _add_backend_args(r)
    r.set_defaults(func=cmd_reevaluate)


def main(argv: list[str] | None = None) -> int:
    """Standalone entry point (same behaviour as the ``mfswarm`` dispatcher)."""
    from mfbase.cliutil import standalone

    return standalone(register, argv)

if __name__ == "__main__":
    sys.exit(main())
