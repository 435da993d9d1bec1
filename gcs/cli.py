"""``mfswarm gcs`` (the ground station) and ``mfswarm demo`` (simulator + onboard nodes + GCS).

Bad input (a missing or corrupt repertoire, a malformed or unusable connection URL) raises
:class:`mfbase.errors.MfswarmError`, which the ``mfswarm`` dispatcher prints as one line (exit 2).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

from mfbase.autopilots import parse_autopilots
from mfbase.cliutil import parse_speed, speed_text, stop_event_on_signals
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
                   "default: repertoires/default.npz)")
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


def load_repertoire(path: Path | None) -> tuple[object, str]:
    """(Repertoire, notice). The default falls back to the published repertoire with a notice.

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
    return rep, notice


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
    rep, notice = load_repertoire(args.repertoire)
    tlog, audit = _log_paths(args, "gcs")
    return _run_app(args, endpoint, swarm, rep, notice, tlog, audit, "")


def _run_replay(args: argparse.Namespace) -> int:
    """``mfswarm gcs --replay FILE.tlog [--rate X]``: the ground station on a recorded flight."""
    from mfbase.mavlink import read_tlog

    from .app import GcsApp
    from .replay import Replay

    if not (args.rate > 0 and args.rate <= 1000):
        raise MfswarmError(f"--rate must be in (0, 1000] log seconds per second, got "
                           f"{args.rate}")
    tlog = read_tlog(args.replay)
    for w in tlog.warnings:
        print(f"mfswarm gcs --replay: warning: {w}", file=sys.stderr)
    rep, notice = load_repertoire(args.repertoire)
    replay = Replay(tlog, args.rate)
    app = GcsApp(repertoire=rep, repertoire_notice=notice, clock=replay.clock, replay=replay)
    try:
        app.run()
    finally:
        app.close()
    return int(app.return_code or 0)


def run_report(args: argparse.Namespace) -> int:
    """Entry point of ``mfswarm report``."""
    from .report import make_report

    tlog = args.tlog
    if not tlog.exists():
        raise MfswarmError(f"{tlog}: no such file")
    rep, notice = load_repertoire(args.repertoire)
    audit = args.audit
    if audit is None:
        guess = tlog.with_suffix(".audit.jsonl")
        audit = guess if guess.exists() else None
    elif not audit.exists():
        raise MfswarmError(f"--audit {audit}: no such file")
    out = args.out or tlog.with_suffix(".report")
    path = args.repertoire or default_repertoire()[0]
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
             audit: Path, demo_notice: str, on_app=None) -> int:  # noqa: ANN001
    """Run the terminal UI until it exits; ``on_app(app)`` is called with the app before it
    runs (the demo keeps it so that a SIGHUP/SIGTERM can ask it to exit)."""
    from .app import GcsApp
    from .link import preflight

    for ep, name in ((endpoint, "primary"), (swarm, "swarm")):
        if ep is not None:
            preflight(ep, name)  # before the UI owns the terminal
    app = GcsApp(endpoint=endpoint, swarm_endpoint=swarm, repertoire=rep,
                 repertoire_notice=notice, tlog_path=tlog, audit_path=audit,
                 retry_s=args.retry, timeout_s=args.ack_timeout,
                 takeoff_alt_m=args.takeoff_alt, notice=demo_notice)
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


# ---------------------------------------------------------------------------------- demo


def onboard_available() -> bool:
    """True if this mfswarm has the ``onboard`` subcommand."""
    try:
        import onboard.cli  # noqa: F401
        import onboard.node  # noqa: F401
    except ImportError:
        return False
    return True


class Children:
    """The processes the demo started; :meth:`stop` ends them all (terminate, then kill)."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, cmd: list[str], log: Path,
              ready_pipe: bool = False) -> subprocess.Popen:
        """Start ``cmd``; stderr (and stdout unless ``ready_pipe``) go to ``log``."""
        f = open(log, "ab")  # noqa: SIM115 - the child owns it; closed in stop()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE if ready_pipe else f,
                                stderr=f, start_new_session=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        proc._mfswarm_log = f  # type: ignore[attr-defined]
        self.procs.append((name, proc))
        return proc

    def stop(self, timeout_s: float = 5.0) -> None:
        for _name, p in self.procs:
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for _name, p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for _name, p in self.procs:
            if p.stdout is not None:
                p.stdout.close()
            p._mfswarm_log.close()  # type: ignore[attr-defined]
        self.procs.clear()


def _last_resort(app, code: int) -> None:  # noqa: ANN001
    """End the process now (a demo whose UI did not exit after SIGHUP/SIGTERM): write out what
    the telemetry log holds, then ``os._exit(code)``."""
    try:
        if app.tlog is not None:
            app.tlog.flush()
    except Exception:  # noqa: BLE001 - best effort: the process ends either way
        pass
    os._exit(code)


def _wait_ready(proc: subprocess.Popen, what: str, log: Path, timeout_s: float = 60.0) -> None:
    """Wait for the child's "ready" line on stdout (or its death)."""
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    buf = b""
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            tail = log.read_text(errors="replace").strip().splitlines()[-1:] if log.exists() \
                else []
            raise MfswarmError(f"{what} exited with code {proc.returncode}: "
                               f"{tail[0] if tail else 'no message'} (log: {log})")
        if sel.select(0.2):
            chunk = os.read(proc.stdout.fileno(), 4096)
            buf += chunk
            if b"ready" in buf:
                import threading

                def drain() -> None:  # keep the pipe from filling up
                    try:
                        while os.read(proc.stdout.fileno(), 4096):
                            pass
                    except (OSError, ValueError):
                        pass

                threading.Thread(target=drain, daemon=True).start()
                return
    raise MfswarmError(f"{what} did not get ready within {timeout_s:.0f} s (log: {log})")


def _check_port_free(host: str, port: int) -> None:
    """Raise MfswarmError if the GCS cannot listen on host:port (before starting anything)."""
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind((host, port))
    except OSError as exc:
        raise MfswarmError(f"--gcs udp:{host}:{port}: cannot listen there ({exc.strerror}); is "
                           "another ground station running? choose another --gcs port") from None
    finally:
        s.close()


def run_demo(args: argparse.Namespace) -> int:
    """Entry point of ``mfswarm demo``."""
    from .link import parse_url

    _check_numbers(args)
    if not 1 <= args.vehicles <= 250:
        raise MfswarmError(f"--vehicles must be in 1..250, got {args.vehicles}")
    if not args.speed > 0:
        raise MfswarmError(f"--speed must be > 0, got {args.speed}")
    if args.speed == float("inf") and not args.lockstep:
        raise MfswarmError("--speed max needs --lockstep (free-running time needs a rate)")
    try:
        parse_autopilots(args.autopilot, args.vehicles)
    except ValueError as exc:
        raise MfswarmError(f"--autopilot {args.autopilot!r}: {exc}") from None
    gcs_ep = parse_url(args.gcs, "--gcs")
    if gcs_ep.kind != "udpin":
        raise MfswarmError(f"--gcs {args.gcs!r}: expected udp:HOST:PORT (where the simulator "
                           "sends telemetry and the GCS listens)")
    _check_port_free(gcs_ep.host, gcs_ep.port)
    also = []
    for url in args.also_gcs:  # checked here: a bad one must not start the simulator
        ep = parse_url(url, "--also-gcs")
        if ep.kind != "udpin" or (ep.host, ep.port) == (gcs_ep.host, gcs_ep.port):
            raise MfswarmError(f"--also-gcs {url!r}: expected udp:HOST:PORT of another ground "
                               f"station (not the demo's own --gcs {args.gcs})")
        also += ["--gcs", f"udp:{ep.host}:{ep.port}"]
    rep, notice = load_repertoire(args.repertoire)
    rep_path = args.repertoire or default_repertoire()[0]
    tlog, audit = _log_paths(args, "demo")
    # the simulator flies the world the repertoire was evolved in (its exact scenario)
    scenario_file = tlog.with_suffix(".scenario.yaml").resolve()
    try:
        scenario_file.write_text(rep.scenario.yaml_text)
    except OSError as exc:
        raise MfswarmError(f"--log-dir: cannot write {scenario_file} ({exc.strerror}); choose "
                           "another --log-dir") from None
    py = sys.executable
    host = gcs_ep.host if gcs_ep.host not in ("0.0.0.0", "") else "127.0.0.1"
    speed = speed_text(args.speed)
    have_onboard = onboard_available() and not args.no_onboard
    # in lockstep the nodes are the participants: without them time starts at once
    lockstep = (["--lockstep", "--lockstep-participants",
                 str(args.vehicles if have_onboard else 0)] if args.lockstep else [])
    sim_cmd = [py, "-m", "mfswarm_cli", "sim", "--vehicles", str(args.vehicles), "--speed",
               speed, "--gcs", f"udp:{host}:{gcs_ep.port}", "--port-base",
               str(args.port_base), "--seed", str(args.seed),
               "--scenario", str(scenario_file), "--autopilot", args.autopilot, *also,
               *lockstep]
    onboard_cmd = [py, "-m", "mfswarm_cli", "onboard", "--sim", str(args.vehicles),
                   "--port-base", str(args.port_base), "--speed", speed,
                   "--repertoire", str(Path(rep_path).resolve()),
                   *(["--lockstep"] if args.lockstep else [])]
    children = Children()
    sim_log = tlog.with_suffix(".sim.log")
    onboard_log = tlog.with_suffix(".onboard.log")
    old_term = signal.getsignal(signal.SIGTERM)
    ui: list = []  # the terminal UI once it runs

    def on_term(signum, frame) -> None:  # noqa: ANN001
        """SIGTERM, or SIGHUP (the terminal went away): stop the children first, whatever the UI
        does next, then end. Without a UI: KeyboardInterrupt, caught below. With one, raising
        inside Textual's loop is not a reliable way out (its teardown writes to and reads from
        a terminal that may be gone), so the app is asked to exit, and a watchdog ends the
        process if that has not happened 10 s later (after writing out the telemetry log's
        last second; the audit log is written line by line)."""
        children.stop()
        if not ui:
            raise KeyboardInterrupt
        ui[0].exit(return_code=128 + signum)
        watchdog = threading.Timer(10.0, _last_resort, args=(ui[0], 128 + signum))
        watchdog.daemon = True  # a clean exit before it fires is not held up by it
        watchdog.start()

    old_hup = signal.getsignal(signal.SIGHUP)
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGHUP, on_term)  # the terminal went away: still stop the children
    try:
        sim = children.start("sim", sim_cmd, sim_log, ready_pipe=True)
        _wait_ready(sim, "the simulator", sim_log)
        if have_onboard:
            children.start("onboard", onboard_cmd, onboard_log)
            demo_notice = ""
        else:
            why = "--no-onboard" if args.no_onboard else "'mfswarm onboard' is not available"
            demo_notice = (f"demo: simulator only ({why}): primitives cannot be selected or "
                           "engaged")
        swarm = parse_url(f"udpout:127.0.0.1:{args.port_base}")
        endpoint = parse_url(f"udpin:{gcs_ep.host}:{gcs_ep.port}")
        if args.headless:
            print(f"mfswarm demo: simulator ready ({args.vehicles} vehicles, speed "
                  f"{speed}{', lockstep' if args.lockstep else ''}); onboard nodes: "
                  f"{'yes' if have_onboard else 'NO'}; logs {tlog.parent}", flush=True)
            if demo_notice:
                print(f"mfswarm demo: {demo_notice}", flush=True)
            return asyncio.run(_headless(endpoint, swarm, rep, tlog, audit, children))
        return _run_app(args, endpoint, swarm, rep, notice, tlog, audit, demo_notice,
                        on_app=ui.append)
    except KeyboardInterrupt:
        return 130
    finally:
        children.stop()
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGHUP, old_hup)


async def _headless(endpoint, swarm, rep, tlog: Path, audit: Path,  # noqa: ANN001
                    children: Children) -> int:
    """No UI: listen, record, print a status line every 2 s until Ctrl-C or a child dies."""
    from .commands import AuditLog
    from .fleet import Fleet
    from .link import MavLink, TlogWriter

    scn = rep.scenario
    fleet = Fleet((scn.area.origin_lat_deg, scn.area.origin_lon_deg))
    tl = TlogWriter(tlog)
    log = AuditLog(audit)
    links = [MavLink(endpoint, lambda m, f, a: fleet.handle(m), tl, on_frame=fleet.track_seq),
             MavLink(swarm, lambda m, f, a: fleet.handle(m), tl, on_frame=fleet.track_seq,
                     name="swarm")]
    stop = stop_event_on_signals()
    try:
        for link in links:
            await link.open()
        t0 = time.monotonic()
        while not stop.is_set():
            try:
                await asyncio.wait_for(stop.wait(), 2.0)
            except TimeoutError:
                pass
            for link in links:
                link.heartbeat()
            tl.flush()
            fleet.roll_link_window()
            b = fleet.buckets()
            modes = Counter(v.mode for v in fleet.vehicles.values())
            prims = Counter(v.active_cell for v in fleet.vehicles.values())
            onboard = sum(v.onboard_last is not None for v in fleet.vehicles.values())
            print(f"t={time.monotonic() - t0:6.1f}s vehicles {len(fleet)} "
                  + " ".join(f"{k} {len(x)}" for k, x in b.items())
                  + f" | armed {sum(v.armed for v in fleet.vehicles.values())}"
                  + f" | modes {dict(modes)} | onboard {onboard}"
                  + f" | primitives {dict((str(k), n) for k, n in prims.items())}", flush=True)
            for name, p in children.procs:
                if p.poll() is not None:
                    print(f"mfswarm demo: {name} exited with code {p.returncode}", flush=True)
                    stop.set()
    finally:
        for link in links:
            link.close()
        tl.close()
        log.close()
    return 0
