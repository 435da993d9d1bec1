"""``mfswarm gcs`` (the ground station) and ``mfswarm demo`` (simulator + onboard nodes + GCS;
its processes and headless mode are in :mod:`gcs._demo`).

Bad input (a missing or corrupt repertoire, a malformed or unusable connection URL) raises
:class:`mfbase.errors.MfswarmError`, which the ``mfswarm`` dispatcher prints as one line (exit 2).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mfbase.cliutil import parse_speed
from mfbase.errors import MfswarmError
from onboard.repfile import (  # noqa: F401  (PUBLISHED_REPERTOIRE: re-exported)
    PUBLISHED_REPERTOIRE,
    default_repertoire,
)

ROOT = Path(__file__).resolve().parents[1]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``gcs`` and ``demo`` subcommands."""
    p = sub.add_parser(
        "gcs", help="the ground station: a terminal UI to watch the swarm and pick primitives",
        description="The operator's terminal ground station (MAVLink sysid 255, compid 190): a "
        "fleet table with health buckets, a map, the repertoire browser with an intent query, "
        "commands with acknowledgement sweeps, live descriptors vs the repertoire's prediction. "
        "Records every packet to a .tlog and every command and ack to a JSON-lines audit log. "
        "Press ? in the UI for every key.")
    _common(p)
    p.add_argument("--connect", default="udpin:0.0.0.0:14550", metavar="URL",
                   help="MAVLink link to the vehicles: udpin:HOST:PORT (listen), udp:HOST:PORT "
                   "(same), udpout:HOST:PORT or DEVICE:BAUD (default: udpin:0.0.0.0:14550)")
    p.add_argument("--swarm", default=None, metavar="URL",
                   help="the swarm network, if separate (e.g. udpout:127.0.0.1:14600 for "
                   "'mfswarm sim'): onboard-node commands go there and emitter predictions "
                   "come from there (default: none, everything on --connect)")
    p.add_argument("--replay", type=Path, default=None, metavar="FILE.tlog",
                   help="play a recorded flight back instead of connecting (p pause, < > "
                   "speed, b/f seek 10 s, B/F 60 s, J jump to a time; commands disabled)")
    p.add_argument("--rate", type=float, default=1.0, metavar="X",
                   help="replay speed: log seconds per wall second (1)")
    p.set_defaults(func=run_gcs)

    r = sub.add_parser(
        "report", help="a post-flight report (HTML + PNGs) from a telemetry log",
        description="Read a telemetry log (.tlog: mfswarm gcs's, MAVProxy's, QGroundControl's) "
        "and write one self-contained HTML page plus its figures as PNGs: trajectories, each "
        "primitive's time segments, the descriptors over time against the repertoire's "
        "predicted band, the command/acknowledgement timeline, failsafes and STATUSTEXT "
        "events, link loss per vehicle. A log cut off mid-packet is reported with a warning; "
        "a file that is not a tlog is refused (exit 2).")
    r.add_argument("tlog", type=Path, metavar="FLIGHT.tlog", help="the telemetry log")
    r.add_argument("--repertoire", type=Path, default=None, metavar="FILE",
                   help="the repertoire flown (its area, descriptor rules and predictions; "
                   "default: the file the audit log's session line names, else "
                   "repertoires/default.npz). A log whose accepted selections name another "
                   "repertoire id is reported without labels, descriptors or predictions")
    r.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default: FLIGHT.report/ beside the log)")
    r.add_argument("--audit", type=Path, default=None, metavar="FILE",
                   help="the ground station's audit log (default: FLIGHT.audit.jsonl beside "
                   "the log, if there)")
    r.set_defaults(func=run_report)

    d = sub.add_parser(
        "demo", help="simulator + onboard nodes + ground station in one command",
        description="Start 'mfswarm sim' and 'mfswarm onboard --sim N' as child processes and "
        "open the ground station on them. Quitting stops every process it started.")
    _common(d)
    d.add_argument("--vehicles", "-n", type=int, default=10, help="number of vehicles (10)")
    d.add_argument("--speed", type=parse_speed, default=1.0, metavar="X|max",
                   help="simulated seconds per wall second (1); with --lockstep the most it "
                   "may run, 'max' (or 0) for as fast as the machine goes")
    d.add_argument("--lockstep", action="store_true",
                   help="run the simulator and the onboard nodes in lockstep (sim --lockstep, "
                   "onboard --lockstep): simulated time advances only when every node has "
                   "handled the last step, so a busy host slows the flight down instead of "
                   "tripping timeouts; the ground station is not a participant "
                   "(docs/mavsim.md, Lockstep)")
    d.add_argument("--autopilot", default="px4", metavar="px4|ardupilot|LIST",
                   help="the simulated vehicles' autopilot: px4 (default), ardupilot, or a "
                   "list repeated over the fleet, e.g. px4,ardupilot (sim --autopilot); the "
                   "nodes and the ground station handle both")
    d.add_argument("--gcs", default="udp:127.0.0.1:14550", metavar="udp:HOST:PORT",
                   help="where the simulator sends telemetry and the GCS listens "
                   "(default: udp:127.0.0.1:14550)")
    d.add_argument("--also-gcs", action="append", default=[], metavar="udp:HOST:PORT",
                   help="also send every vehicle's telemetry to another ground station there "
                   "(QGroundControl, MAVProxy: it commands the vehicles through the same "
                   "link); repeatable, like MAVProxy's --out")
    d.add_argument("--port-base", type=int, default=14600,
                   help="the simulator's port base (swarm radio port; vehicle i at base+i)")
    d.add_argument("--headless", action="store_true",
                   help="no UI: print a status line every 2 s until Ctrl-C")
    d.add_argument("--seed", type=int, default=0, help="the simulator's seed (0)")
    d.add_argument("--no-onboard", action="store_true",
                   help="start only the simulator (no onboard nodes)")
    d.set_defaults(func=run_demo)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repertoire", type=Path, default=None, metavar="FILE",
                   help="repertoire file to pick primitives from (default: "
                   "repertoires/default.npz, else the published one, with a notice)")
    p.add_argument("--log-dir", type=Path, default=Path("logs"), metavar="DIR",
                   help="where the .tlog and the audit log go (default: ./logs)")
    p.add_argument("--tlog", type=Path, default=None, metavar="FILE",
                   help="telemetry log path (default: DIR/gcs-<time>.tlog)")
    p.add_argument("--audit", type=Path, default=None, metavar="FILE",
                   help="audit log path, JSON lines (default: DIR/gcs-<time>.audit.jsonl)")
    p.add_argument("--takeoff-alt", type=float, default=10.0, metavar="M",
                   help="take-off height above home [m] (10)")
    p.add_argument("--ack-timeout", type=float, default=5.0, metavar="S",
                   help="give up on a vehicle's acknowledgement after S seconds (5)")
    p.add_argument("--retry", type=float, default=0.5, metavar="S",
                   help="resend to vehicles that have not acknowledged every S seconds (0.5)")


def load_repertoire(path: Path | None) -> tuple[object, str, Path]:
    """(Repertoire, notice, its file). Without ``path``, :func:`onboard.repfile.default_repertoire`
    (the shipped default, else the published repertoire with a notice).

    Raises:
        MfswarmError: the file given is missing or corrupt (the message names it and what to do).
    """
    from repertoires.repertoire import Repertoire, RepertoireError

    notice = ""
    if path is None:
        path, notice = default_repertoire()
    try:
        rep = Repertoire.load(path)
    except RepertoireError as exc:
        raise MfswarmError(f"--repertoire: {exc}") from None
    return rep, notice, Path(path)


def _log_paths(args: argparse.Namespace, prefix: str) -> tuple[Path, Path]:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    tlog = args.tlog or args.log_dir / f"{prefix}-{stamp}.tlog"
    audit = args.audit or args.log_dir / f"{prefix}-{stamp}.audit.jsonl"
    for p, flag in ((tlog, "--tlog"), (audit, "--audit")):
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise MfswarmError(f"{flag}: cannot create {p.parent} ({exc.strerror}); choose "
                               "another --log-dir") from None
    return tlog, audit


def _check_numbers(args: argparse.Namespace) -> None:
    if not args.ack_timeout > 0:
        raise MfswarmError(f"--ack-timeout must be > 0 s, got {args.ack_timeout}")
    if not 0 < args.retry <= args.ack_timeout:
        raise MfswarmError(f"--retry must be in (0, --ack-timeout], got {args.retry}")
    if not 0 < args.takeoff_alt <= 500:
        raise MfswarmError(f"--takeoff-alt must be in (0, 500] m, got {args.takeoff_alt}")


def run_gcs(args: argparse.Namespace) -> int:
    """Entry point of ``mfswarm gcs``."""
    from .link import parse_url

    _check_numbers(args)
    if args.replay is not None:
        return _run_replay(args)
    endpoint = parse_url(args.connect)
    swarm = parse_url(args.swarm, "--swarm") if args.swarm else None
    rep, notice, rep_path = load_repertoire(args.repertoire)
    tlog, audit = _log_paths(args, "gcs")
    return _run_app(args, endpoint, swarm, rep, notice, tlog, audit, "", rep_path=rep_path)


def _run_replay(args: argparse.Namespace) -> int:
    """``mfswarm gcs --replay FILE.tlog [--rate X]``: the ground station on a recorded flight,
    with the repertoire it was flown from (:func:`_flown_repertoire`: ``--repertoire``, else the
    one the audit log beside the tlog names, else the default)."""
    from mfbase.mavlink import read_tlog

    from .app import GcsApp
    from .replay import Replay

    if not (args.rate > 0 and args.rate <= 1000):
        raise MfswarmError(f"--rate must be in (0, 1000] log seconds per second, got "
                           f"{args.rate}")
    tlog = read_tlog(args.replay)
    for w in tlog.warnings:
        print(f"mfswarm gcs --replay: warning: {w}", file=sys.stderr)
    beside = args.replay.with_suffix(".audit.jsonl")  # the flight's own audit log, if there
    rep, notice, _ = load_repertoire(
        _flown_repertoire(args.repertoire, beside if beside.exists() else None))
    replay = Replay(tlog, args.rate)
    app = GcsApp(repertoire=rep, repertoire_notice=notice, clock=replay.clock, replay=replay)
    try:
        app.run()
    finally:
        app.close()
    return int(app.return_code or 0)


def _flown_repertoire(given: Path | None, audit: Path | None) -> Path | None:
    """The repertoire file a report or a replay reads: ``given`` (``--repertoire``) if any;
    else the file the audit log's session line names, if it is still there (a warning if it
    now holds another repertoire id than the one flown); else None (the default). A session
    file that is gone is said on stderr."""
    from .report.analysis import audit_session

    if given is not None or audit is None:
        return given
    session = audit_session(audit)
    if not session or not session.get("repertoire"):
        return None
    flown = Path(session["repertoire"])
    if not flown.exists():
        print(f"mfswarm: warning: the audit log's session flew {flown}, which is not "
              "there any more: reading the default repertoire (give --repertoire the file "
              "flown)", file=sys.stderr)
        return None
    from repertoires.repertoire import Repertoire, RepertoireError

    try:
        now = Repertoire.load(flown).repertoire_id
    except RepertoireError as exc:
        raise MfswarmError(f"the repertoire the audit log names: {exc}") from None
    if now != session.get("repertoire_id"):
        print(f"mfswarm: warning: {flown} has changed since the flight (repertoire "
              f"0x{now:06x}, the session flew {session.get('repertoire_id')!r}): reading it "
              "all the same; give --repertoire the file flown", file=sys.stderr)
    return flown


def run_report(args: argparse.Namespace) -> int:
    """Entry point of ``mfswarm report``."""
    from .report import make_report

    tlog = args.tlog
    if not tlog.exists():
        raise MfswarmError(f"{tlog}: no such file")
    audit = args.audit
    if audit is None:
        guess = tlog.with_suffix(".audit.jsonl")
        audit = guess if guess.exists() else None
    elif not audit.exists():
        raise MfswarmError(f"--audit {audit}: no such file")
    rep, notice, path = load_repertoire(_flown_repertoire(args.repertoire, audit))
    out = args.out or tlog.with_suffix(".report")
    text = f"{path.name} 0x{rep.repertoire_id:06x} ({len(rep)} elites)" + \
        (f"; {notice}" if notice else "")
    page, flight = make_report(tlog, out, repertoire=rep, repertoire_text=text,
                               audit_path=audit)
    for w in flight.warnings:
        print(f"mfswarm report: warning: {w}", file=sys.stderr)
    print(f"mfswarm report: {page} ({len(flight.tracks)} vehicles, {flight.duration_s:.0f} s, "
          f"{len(flight.swarm_segments)} primitive segment(s), {len(flight.sweeps)} command "
          "sweep(s))")
    return 0


def _run_app(args: argparse.Namespace, endpoint, swarm, rep, notice: str, tlog: Path,  # noqa: ANN001
             audit: Path, demo_notice: str, on_app=None,  # noqa: ANN001
             rep_path: Path | None = None) -> int:
    """Run the terminal UI until it exits; ``on_app(app)`` is called with the app before it
    runs (the demo keeps it so that a SIGHUP/SIGTERM can ask it to exit). ``rep_path``, the
    repertoire's file, goes into the audit log's session line."""
    from .app import GcsApp
    from .link import preflight

    for ep, name in ((endpoint, "primary"), (swarm, "swarm")):
        if ep is not None:
            preflight(ep, name)  # before the UI owns the terminal
    app = GcsApp(endpoint=endpoint, swarm_endpoint=swarm, repertoire=rep,
                 repertoire_notice=notice, tlog_path=tlog, audit_path=audit,
                 retry_s=args.retry, timeout_s=args.ack_timeout,
                 takeoff_alt_m=args.takeoff_alt, notice=demo_notice,
                 repertoire_path=rep_path)
    if on_app is not None:
        on_app(app)
    try:
        app.run()
    finally:
        app.close()
    if app.fatal:
        raise MfswarmError(app.fatal)
    print(f"mfswarm gcs: telemetry log {tlog}, audit log {audit}", file=sys.stderr)
    return int(app.return_code or 0)


def run_demo(args: argparse.Namespace) -> int:
    """Entry point of ``mfswarm demo`` (:mod:`gcs._demo`)."""
    from ._demo import run_demo as _run_demo

    return _run_demo(args)
