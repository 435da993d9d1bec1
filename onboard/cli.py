"""``mfswarm onboard``: the onboard node, one per drone, or ``--sim N`` nodes for the simulator."""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

from mfbase.cliutil import parse_speed, stop_event_on_signals
from mfbase.errors import MfswarmError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "onboard", help="the onboard node: fly the selected primitive over MAVLink",
        description="Run the onboard node of one drone (between its autopilot and the swarm "
        "network), or --sim N nodes wired to 'mfswarm sim''s port plan. Connection strings are "
        "pymavlink style: udpout:HOST:PORT, udpin:HOST:PORT, serial:DEVICE:BAUD.")
    p.add_argument("--autopilot", metavar="URL",
                   help="link to this drone's autopilot (e.g. serial:/dev/ttyAMA0:921600 or "
                   "udpout:127.0.0.1:14601)")
    p.add_argument("--swarm", metavar="URL",
                   help="link to the swarm network (e.g. udpout:127.0.0.1:14600, or a mesh "
                   "radio's broadcast segment as udpmcast:239.255.14.60:14700); with --sim it "
                   "replaces the simulator's radio")
    p.add_argument("--sim", type=int, metavar="N",
                   help="host N nodes (sysid 1..N) in this process, wired to the simulator's "
                   "port plan (autopilot base+sysid, swarm base)")
    p.add_argument("--port-base", type=int, default=None,
                   help="with --sim: the simulator's --port-base (default 14600)")
    p.add_argument("--host", default="127.0.0.1", help="with --sim: simulator host")
    p.add_argument("--repertoire", type=Path, metavar="FILE",
                   help="repertoire file (default: repertoires/default.npz, else the published "
                   "one)")
    p.add_argument("--primitive", metavar="LABEL|CELL",
                   help="start with this primitive selected (label, 'I,J,K' or flat index); "
                   "it flies once engaged (MAV_CMD_USER_2)")
    p.add_argument("--engage", action="store_true",
                   help="engage by itself (once) as soon as the vehicle is armed and airborne "
                   "with a position: checked every 0.5 s of the node's clock")
    p.add_argument("--scenario", metavar="NAME",
                   help="scenario preset or YAML path (default: the repertoire's own)")
    p.add_argument("--sysid", type=int,
                   help="this drone's system id, 1-250 (default: the autopilot's)")
    p.add_argument("--altitude", type=float, default=20.0, help="flight altitude [m] (20)")
    p.add_argument("--setpoint-hz", type=float, default=10.0,
                   help="setpoint stream rate [Hz] (10; PX4 needs >= 2 for COM_OF_LOSS_T, "
                   "ArduPilot >= 0.4 for GUID_TIMEOUT, the contract >= 4)")
    p.add_argument("--speed", type=parse_speed, default=1.0, metavar="X",
                   help="simulated seconds per wall second (match 'mfswarm sim --speed'); "
                   "ignored with --lockstep, where the simulator's ticks are the clock")
    p.add_argument("--lockstep", action="store_true",
                   help="take part in 'mfswarm sim --lockstep': the node's clock is the "
                   "SYSTEM_TIME ticks of its autopilot link, and it answers each once it has "
                   "handled that step (docs/mavsim.md, Lockstep)")
    p.add_argument("--hold-on-gcs-loss", action="store_true",
                   help="hold position when the ground station is lost (default: fly on)")
    p.add_argument("--fence-margin", type=float, default=20.0,
                   help="geofence margin outside the area [m] (20)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the node's draws")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many simulated seconds (default: run until Ctrl-C); "
                   "with --lockstep, when the ticks reach that time")
    p.set_defaults(func=run)


def build_nodes(args: argparse.Namespace) -> list:
    from mfbase.ports import DEFAULT_PORT_BASE, autopilot_port, swarm_port
    from mfbase.scenario import Scenario
    from onboard.node import NodeConfig, OnboardNode
    from onboard.repfile import default_repertoire, read_flight_repertoire

    rep = read_flight_repertoire(args.repertoire or default_repertoire()[0])
    scn = (Scenario.load(args.scenario) if args.scenario
           else Scenario.from_yaml(rep.scenario_yaml, source=f"{rep.path}:scenario"))
    primitive = rep.resolve(args.primitive) if args.primitive else None
    if args.speed == float("inf") and not args.lockstep:
        raise MfswarmError("--speed max needs --lockstep (a free-running node needs a rate)")
    if args.sysid is not None and not 1 <= args.sysid <= 250:
        raise MfswarmError(f"--sysid must be in 1..250 (PX4's MAV_SYS_ID range), got "
                           f"{args.sysid}")
    if args.setpoint_hz < 2:
        raise MfswarmError(f"--setpoint-hz must be >= 2 (PX4 leaves OFFBOARD otherwise), got "
                           f"{args.setpoint_hz}")

    def config(sysid: int | None) -> NodeConfig:
        return NodeConfig(sysid=sysid, altitude_m=args.altitude, setpoint_hz=args.setpoint_hz,
                          speed=1.0 if args.lockstep else args.speed,
                          hold_on_gcs_loss=args.hold_on_gcs_loss,
                          fence_margin_m=args.fence_margin, seed=args.seed,
                          lockstep=args.lockstep, auto_engage=args.engage)

    if args.sim:
        if args.autopilot:
            raise MfswarmError("--sim wires the autopilot links itself: drop --autopilot")
        if not 1 <= args.sim <= 250:
            raise MfswarmError(f"--sim must be in 1..250, got {args.sim}")
        base = args.port_base or DEFAULT_PORT_BASE
        radio = args.swarm or f"udpout:{args.host}:{swarm_port(base)}"
        return [OnboardNode(scn, rep, f"udpout:{args.host}:{autopilot_port(i, base)}", radio,
                            config(i), primitive) for i in range(1, args.sim + 1)]
    if not (args.autopilot and args.swarm):
        raise MfswarmError("give --autopilot URL and --swarm URL (or --sim N)")
    return [OnboardNode(scn, rep, args.autopilot, args.swarm, config(args.sysid), primitive)]


async def _stop_at(nodes: list, duration_s: float, stop: asyncio.Event) -> None:
    """Lockstep ``--duration``: stop when the nodes' clock (the ticks) reaches it."""
    while not stop.is_set():
        if any(n.ticks and n.now() >= duration_s for n in nodes):
            stop.set()
            return
        await asyncio.sleep(0.05)


async def _main(args: argparse.Namespace) -> int:
    from onboard.node import run_nodes

    nodes = build_nodes(args)
    stop = stop_event_on_signals()
    loop = asyncio.get_running_loop()
    if args.duration is not None:
        if args.lockstep:
            loop.create_task(_stop_at(nodes, args.duration, stop))
        else:
            loop.call_later(args.duration / args.speed, stop.set)
    await run_nodes(nodes, stop)
    return 0


def run(args: argparse.Namespace) -> int:
    return asyncio.run(_main(args))
