"""``mfswarm demo``: the simulator, the onboard nodes and the ground station in one command.

Split off :mod:`gcs.cli` (issue 14: files over ~500 lines): the demo's child processes, their
start-up and shut-down (SIGTERM/SIGHUP included), and the headless mode. The shared command
helpers (repertoire loading, log paths, the terminal UI runner) stay in :mod:`gcs.cli`.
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
from mfbase.cliutil import speed_text, stop_event_on_signals
from mfbase.errors import MfswarmError

from .cli import ROOT, _check_numbers, _log_paths, _run_app, load_repertoire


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
    rep, notice, rep_path = load_repertoire(args.repertoire)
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
            return asyncio.run(_headless(endpoint, swarm, rep, tlog, audit, children,
                                         rep_path))
        return _run_app(args, endpoint, swarm, rep, notice, tlog, audit, demo_notice,
                        on_app=ui.append, rep_path=rep_path)
    except KeyboardInterrupt:
        return 130
    finally:
        children.stop()
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGHUP, old_hup)


async def _headless(endpoint, swarm, rep, tlog: Path, audit: Path,  # noqa: ANN001
                    children: Children, rep_path: Path | None = None) -> int:
    """No UI: listen, record, print a status line every 2 s until Ctrl-C or a child dies."""
    from .commands import AuditLog
    from .fleet import Fleet
    from .link import MavLink, TlogWriter

    scn = rep.scenario
    fleet = Fleet((scn.area.origin_lat_deg, scn.area.origin_lon_deg))
    tl = TlogWriter(tlog)
    log = AuditLog(audit)
    log.write_session(rep, rep_path)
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
