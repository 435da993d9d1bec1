"""``mfswarm sim``: argparse registration of the MAVLink vehicle simulator (see docs/mavsim.md)."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path

from mfbase.cliutil import check_output_path, parse_speed
from mfbase.errors import MfswarmError
from mfbase.ports import DEFAULT_PORT_BASE
from mfbase.scenario import LIMITS_HELP

from .mavsim.config import DEFAULT_RATES_HZ, SimConfig, parse_endpoint, parse_fault, parse_sysids


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``sim`` subcommand to ``sub``; its ``func`` runs the simulator."""
    p = sub.add_parser(
        "sim", help="run N simulated PX4- or ArduPilot-style vehicles that speak MAVLink",
        description="A point-mass MAVLink simulator standing in for a swarm of PX4 (or "
        "ArduPilot Copter, --autopilot) vehicles: "
        "each vehicle (sysid 1..N, compid 1) streams telemetry to every --gcs endpoint and "
        "listens on its own autopilot port (port-base + sysid); the swarm radio is the port "
        "port-base. Standard clients (MAVSDK, QGroundControl, pymavlink) work unchanged. "
        "Times are simulated seconds. See docs/mavsim.md.")
    p.add_argument("--vehicles", "-n", type=int, default=None,
                   help="number of vehicles, 1-250 (default: the scenario's agents)")
    p.add_argument("--scenario", default="default",
                   help="scenario preset name (default, frontiers2020) or YAML path (default: "
                   "default); " + LIMITS_HELP)
    p.add_argument("--gcs", action="append", default=None, metavar="udp:HOST:PORT",
                   help="GCS endpoint that receives every vehicle's telemetry; repeatable; "
                   "'none' for no GCS (default: udp:127.0.0.1:14550)")
    p.add_argument("--speed", type=parse_speed, default=1.0, metavar="X|max",
                   help="simulated seconds per wall second (default: 1); with --lockstep the "
                   "most it may run, 'max' (or 0) for as fast as the participants go")
    p.add_argument("--autopilot", default="px4", metavar="px4|ardupilot|LIST",
                   help="the vehicles' autopilot: px4 (default) or ardupilot (ArduCopter's "
                   "modes, parameters, GUIDED and failsafes); a comma-separated list is "
                   "repeated over the fleet (px4,ardupilot: odd sysids PX4, even ArduPilot)")
    p.add_argument("--lockstep", action="store_true",
                   help="lockstep: simulated time advances one physics step only when every "
                   "participant (e.g. 'mfswarm onboard --lockstep') has handled the previous "
                   "one; the protocol is SYSTEM_TIME on each autopilot link (docs/mavsim.md)")
    p.add_argument("--lockstep-participants", type=int, default=None, metavar="N",
                   help="with --lockstep: hold simulated time at 0 until N participants have "
                   "joined (default: one per vehicle; 0: start at once); more may join later")
    p.add_argument("--lockstep-join-timeout", type=float, default=120.0, metavar="S",
                   help="with --lockstep: start after S wall seconds even if not all have "
                   "joined (default: 120)")
    p.add_argument("--lockstep-timeout", type=float, default=10.0, metavar="S",
                   help="with --lockstep: drop a participant that has not answered a tick for "
                   "S wall seconds, with a STATUSTEXT (default: 10); answering one re-joins")
    p.add_argument("--autostart", type=float, default=None, metavar="ALT",
                   help="arm every vehicle at simulated time 0 and take off to ALT m above "
                   "home, as MAV_CMD_COMPONENT_ARM_DISARM + MAV_CMD_NAV_TAKEOFF would")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of every random draw: start positions, RSS noise, radio "
                   "(default: 0)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address the simulator's ports bind to; 0.0.0.0 for the network "
                   "(default: 127.0.0.1)")
    p.add_argument("--port-base", type=int, default=DEFAULT_PORT_BASE,
                   help="swarm radio port; vehicle i's autopilot port is port-base + i (default: "
                   "14600)")
    p.add_argument("--emitter", type=int, default=0,
                   help="index of the scenario emitter that the RSS sensors measure (default: 0)")
    p.add_argument("--physics-hz", type=float, default=20.0,
                   help="physics rate [Hz of simulated time]; also the finest telemetry rate "
                   "(default: 20)")
    p.add_argument("--rss-hz", type=float, default=1.0,
                   help="rate of the DEBUG_VECT 'RSS' readings on each autopilot port, 0 = off "
                   "(default: 1)")
    p.add_argument("--rss-distance", choices=("2d", "3d"), default="2d",
                   help="distance used in the path-loss model: horizontal as MODEL 4.3, or 3-D "
                   "(default: 2d)")
    p.add_argument("--radio-range", type=float, default=0.0, metavar="M",
                   help="swarm radio range [m] between vehicles (default: 0 = unlimited)")
    p.add_argument("--radio-loss", type=float, default=0.0, metavar="P",
                   help="probability that a radio packet is lost, per receiver (default: 0)")
    p.add_argument("--radio-latency", type=float, default=0.0, metavar="S",
                   help="radio latency [simulated s] (default: 0)")
    p.add_argument("--radio-jitter", type=float, default=0.0, metavar="S",
                   help="extra uniform random radio delay in [0, S] [simulated s] (default: 0)")
    p.add_argument("--radio-telemetry-hz", type=float, default=2.0,
                   help="rate of each vehicle's GLOBAL_POSITION_INT on the radio (plus 1 Hz "
                   "HEARTBEAT); 0 = the radio carries only what members send (default: 2)")
    p.add_argument("--radio-fail", default="", metavar="SYSIDS",
                   help="vehicles whose radio link is down from the start (e.g. 2,5 or 3-4)")
    p.add_argument("--battery-minutes", type=float, default=30.0,
                   help="hover endurance of a full battery [simulated minutes] (default: 30)")
    p.add_argument("--fault", action="append", default=[], metavar="[T@]KIND[=V]:SYSIDS",
                   help="inject a fault at simulated time T: kill, gps[=restore_after_s], "
                   "battery[=level], link[=duration_s], radio[=duration_s]; e.g. 30@kill:3")
    p.add_argument("--rate", action="append", default=[], metavar="MSG=HZ",
                   help="default rate of a telemetry message, e.g. ATTITUDE=20 (0 = off); "
                   f"defaults: {', '.join(f'{k}={v:g}' for k, v in DEFAULT_RATES_HZ.items())}")
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing key file: exactly 32 raw bytes, 64 hex digits, or "
                   "a text passphrase (SHA-256 of it); other binary content is refused; "
                   "unsigned or badly signed packets are then rejected and counted")
    p.add_argument("--stats", type=Path, default=None, metavar="FILE",
                   help="write counters as JSON to FILE every second and on exit (SIGUSR1: now)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds (default: run until interrupted)")
    p.add_argument("--quiet", "-q", action="store_true", help="no event lines on stderr")
    p.set_defaults(func=run)
    return p


def config_from_args(args: argparse.Namespace) -> SimConfig:
    """Build and validate a :class:`SimConfig` from the parsed flags."""
    from mfbase.scenario import Scenario

    scn = Scenario.load(args.scenario)
    n = scn.agents if args.vehicles is None else args.vehicles
    if args.gcs is None:
        gcs = [("127.0.0.1", 14550)]
    elif [g.lower() for g in args.gcs] == ["none"]:
        gcs = []
    else:
        gcs = [parse_endpoint(g) for g in args.gcs]
    if not 1 <= n <= 250:
        raise MfswarmError(f"--vehicles: must be in 1..250, got {n}")
    try:
        radio_fail = parse_sysids(args.radio_fail, n) if args.radio_fail else ()
    except ValueError as exc:
        raise MfswarmError(f"--radio-fail {args.radio_fail!r}: {exc}; e.g. 2,5 or 3-4") from exc
    faults = [parse_fault(f, n) for f in args.fault]
    faults += [parse_fault(f"radio:{s}", n) for s in radio_fail]
    rates = dict(DEFAULT_RATES_HZ)
    for r in args.rate:
        name, _, hz = r.partition("=")
        name = name.strip().upper()
        try:
            value = float(hz)
        except ValueError:
            value = -1.0
        if name not in rates or not 0 <= value <= 1000:
            raise MfswarmError(f"--rate {r!r}: expected MSG=HZ with MSG one of "
                               f"{', '.join(rates)} and 0 <= HZ <= 1000")
        rates[name] = value
    if args.stats is not None:
        check_output_path(args.stats, "--stats")
    key = None
    if args.signing_key is not None:
        from mfbase.mavlink import read_signing_key

        key, form = read_signing_key(args.signing_key)
        if not args.quiet:
            print(f"mfswarm sim: signing key: {args.signing_key} read as {form}",
                  file=sys.stderr, flush=True)
    cfg = SimConfig(
        vehicles=n, scenario=scn, gcs=gcs, speed=args.speed, seed=args.seed, bind=args.bind,
        port_base=args.port_base, emitter=args.emitter, physics_hz=args.physics_hz,
        rss_hz=args.rss_hz, rss_distance=args.rss_distance, radio_range_m=args.radio_range,
        radio_loss=args.radio_loss, radio_latency_s=args.radio_latency,
        radio_jitter_s=args.radio_jitter, radio_telemetry_hz=args.radio_telemetry_hz,
        radio_fail=radio_fail, battery_s=args.battery_minutes * 60.0, faults=faults,
        signing_key=key, stats_path=args.stats, duration_s=args.duration, rates_hz=rates,
        quiet=args.quiet, lockstep=args.lockstep,
        lockstep_participants=args.lockstep_participants,
        lockstep_join_timeout_s=args.lockstep_join_timeout,
        lockstep_timeout_s=args.lockstep_timeout, autostart_alt_m=args.autostart,
        autopilot=args.autopilot)
    cfg.validate()
    return cfg


def run(args: argparse.Namespace) -> int:
    """Entry point of ``mfswarm sim``."""
    from .mavsim.world import serve

    cfg = config_from_args(args)
    stats = asyncio.run(serve(cfg))
    summary = {k: stats[k] for k in ("sim_time_s", "wall_time_s", "cpu_fraction", "tx_packets",
                                     "overruns", "lag_max_s")}
    ls = stats.get("lockstep")
    if ls is not None:
        for k in ("overruns", "lag_max_s"):  # free-running figures
            del summary[k]
        summary["lockstep"] = {"participants": ls["participants"], "left": ls["left"],
                               "waiting_wall_s": ls["waiting_wall_s"]}
    rx = stats["rx"]
    summary.update(rx_packets=rx["packets"], garbage_bytes=rx["garbage_bytes"],
                   bad_frames=rx["bad_frames"], unsigned_rejected=rx["unsigned_rejected"],
                   bad_signature_rejected=rx["bad_signature_rejected"],
                   radio_garbage_bytes=stats["radio"]["rx"]["garbage_bytes"],
                   handler_errors=stats["counters"].get("handler_errors", 0),
                   fields_clamped=stats["fields_clamped"])
    print(f"mfswarm sim: stopped: {json.dumps(summary)}", file=sys.stderr, flush=True)
    return 0
