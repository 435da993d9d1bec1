"""Issue 15 point 1: ArduPilot's own ground station (MAVProxy) and MAVSDK fly the simulator's
ArduCopter-style vehicles (``mfswarm sim --autopilot ardupilot``): arm, take off, GUIDED velocity
(and its GUID_TIMEOUT stop), land.

The simulator runs as a process; what the vehicle really does is watched on a second telemetry
endpoint by a plain pymavlink observer, and every step waits for the observed effect of the
previous one (no fixed sleeps). MAVProxy (``pip install MAVProxy``, a test extra) runs headless
with a pipe as its console and only its text modules (no wx, no map).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M
from support import Link, SimProcess, mavsdk_ground_station, poll_until  # tests/ on sys.path

from sim.flighttest import free_port

ROOT = Path(__file__).resolve().parents[1]
MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or \
    shutil.which("mavproxy.py")


def mode_of(link: Link, sysid: int = 1) -> str:
    hb = link.last.get((sysid, "HEARTBEAT"))
    return mavutil.mode_string_v10(hb) if hb is not None else "?"


def wait_state(link: Link, pred, timeout: float, what: str) -> None:  # noqa: ANN001
    """Pump the observer until ``pred()`` holds (wall ``timeout``)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.pump(0.05)
        if pred():
            return
    raise AssertionError(f"timed out waiting for {what}; mode {mode_of(link)}")


def gpi(link: Link, sysid: int = 1):  # noqa: ANN201
    return link.last.get((sysid, "GLOBAL_POSITION_INT"))


def armed(link: Link, sysid: int = 1) -> bool:
    hb = link.last.get((sysid, "HEARTBEAT"))
    return hb is not None and bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


class Console:
    """MAVProxy's console on a pipe: lines in, everything it prints collected."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.out: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.out.append(line.rstrip("\n"))

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def text(self) -> str:
        return "\n".join(self.out)

    def wait_for(self, fragment: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if fragment in self.text():
                return
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never printed {fragment!r}:\n{self.text()[-3000:]}")


@pytest.mark.timeout(180)
@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)")
def test_mavproxy_flies_an_arducopter_vehicle(tmp_path: Path) -> None:
    """mode GUIDED; arm throttle; takeoff 15; velocity 2 0 0 (then GUID_TIMEOUT stops it);
    param set; mode LAND: the vehicle does each, and MAVProxy names ArduCopter's modes."""
    mp_port = free_port()
    obs = Link()
    speed = 3.0
    with SimProcess("--autopilot", "ardupilot", "--speed", str(speed), "--gcs",
                    f"udp:127.0.0.1:{obs.port}", vehicles=1, gcs_port=mp_port):
        proc = subprocess.Popen(
            [sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{mp_port}", "--nowait",
             f"--state-basedir={tmp_path}", f"--logfile={tmp_path / 'mavproxy.tlog'}",
             "--default-modules=cmdlong,mode,arm,link,param"],
            cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        con = Console(proc)
        try:
            wait_state(obs, lambda: mode_of(obs) == "STABILIZE", 20, "the boot mode")
            con.wait_for("STABILIZE", 30)  # MAVProxy decodes the mode with its own table
            con.wait_for("Received", 60)  # the parameter download ("Received N parameters")
            con.send("mode GUIDED")
            wait_state(obs, lambda: mode_of(obs) == "GUIDED", 20, "GUIDED")
            con.send("arm throttle")
            wait_state(obs, lambda: armed(obs), 20, "armed")
            con.send("takeoff 15")
            wait_state(obs, lambda: gpi(obs) is not None and gpi(obs).relative_alt > 14_500, 40,
                       "15 m")
            assert mode_of(obs) == "GUIDED"
            con.send("velocity 2 0 0")  # body frame, heading north: 2 m/s north
            wait_state(obs, lambda: gpi(obs).vx > 150, 20, "2 m/s north")
            # one setpoint only: GUID_TIMEOUT (3 s) later the vehicle stops, still in GUIDED
            wait_state(obs, lambda: abs(gpi(obs).vx) < 10 and abs(gpi(obs).vy) < 10, 30,
                       "the GUID_TIMEOUT stop")
            assert mode_of(obs) == "GUIDED"
            con.send("param set LAND_SPEED 150")  # 1.5 m/s descent (50 cm/s by default)
            obs.send(M.MAVLink_param_request_read_message(1, 1, b"LAND_SPEED", -1),
                     obs.addr[1])
            wait_state(obs, lambda: getattr(obs.last.get((1, "PARAM_VALUE")), "param_value",
                                            None) == 150.0, 20, "LAND_SPEED 150")
            con.send("mode LAND")
            wait_state(obs, lambda: mode_of(obs) == "LAND", 20, "LAND")
            wait_state(obs, lambda: not armed(obs), 60, "landed and disarmed")
            assert gpi(obs).relative_alt < 100
            assert "GUIDED" in con.text() and "LAND" in con.text()
        finally:
            proc.stdin.close()
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    obs.close()
    # MAVProxy's own tlog of the flight reads back in 'mfswarm report', ArduPilot's modes named
    from gcs.report import make_report

    page, flight = make_report(tmp_path / "mavproxy.tlog", tmp_path / "report")
    track = flight.tracks[1]
    assert track.autopilot == "ArduPilot"
    names = [name for _t, name in track.modes]
    for name in ("STABILIZE", "GUIDED", "LAND"):
        assert name in names, names
    assert names.index("GUIDED") < names.index("LAND")
    assert page.exists() and "mavproxy.tlog" in page.read_text()


@pytest.mark.timeout(150)
async def test_mavsdk_flies_an_arducopter_vehicle() -> None:
    """MAVSDK's action, telemetry, param and offboard plugins on an ArduPilot vehicle: arm,
    take off (MAVSDK puts it in GUIDED), offboard velocity (MAVSDK's offboard is GUIDED on
    ArduPilot), land (auto-disarm after DISARM_DELAY)."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
    from mavsdk.plugins.offboard import VelocityNedYaw

    port = free_port()
    with SimProcess("--autopilot", "ardupilot", "--speed", "3", vehicles=2, gcs_port=port):
        async with mavsdk_ground_station(port, 2) as systems:
            drone = systems[2]
            tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
            health = await poll_until(tel.health, lambda h: h.is_global_position_ok
                                and h.is_home_position_ok, 100, 0.1)
            assert health.is_armable and health.is_global_position_ok
            assert await tel.flight_mode() == FlightMode.STABILIZED  # STABILIZE at boot
            param = ParamAsync(drone)
            assert await param.get_param_float("GUID_TIMEOUT") == pytest.approx(3.0)
            assert await param.get_param_int("SYSID_THISMAV") == 2  # a C-cast integer
            await act.set_takeoff_altitude(12.0)
            await act.arm()
            await act.takeoff()
            await poll_until(tel.position, lambda p: p.relative_altitude_m > 11.5, 200, 0.05)
            assert (await tel.position()).relative_altitude_m > 11.5
            await off.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 90.0))
            await off.start()
            await poll_until(tel.velocity_ned, lambda v: v.east_m_s > 1.9, 200, 0.05)
            assert (await tel.velocity_ned()).east_m_s == pytest.approx(2.0, abs=0.1)
            assert await tel.flight_mode() == FlightMode.OFFBOARD  # MAVSDK's name for GUIDED
            await off.stop()
            await act.land()
            await poll_until(tel.armed, lambda armed: not armed, 300, 0.1)
            assert not await tel.armed()
            assert (await tel.position()).relative_altitude_m < 0.1
            assert await tel.flight_mode() == FlightMode.LAND
            assert not await TelemetryAsync(systems[1]).armed()
