"""mfswarm sim flown by MAVSDK, PX4's own client library: discovery, health, parameters and the
(empty) mission through its plugins, take-off, offboard velocity under the acceleration limit,
the offboard-loss failsafe and landing.
"""

from __future__ import annotations

import time

import pytest
from support import SimProcess, mavsdk_ground_station, poll_until  # tests/ on sys.path

from sim.flighttest import free_port as free_udp_port


@pytest.mark.timeout(120)
async def test_mavsdk_discovers_flies_offboard_and_fails_safe() -> None:
    import asyncio

    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
    from mavsdk.plugins.offboard import VelocityNedYaw

    port = free_udp_port()
    speed = 4.0
    with SimProcess("--speed", str(speed), vehicles=3, gcs_port=port):
        async with mavsdk_ground_station(port, 3) as systems:
            drone = systems[2]
            assert await drone.has_autopilot()
            tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
            health = await poll_until(tel.health, lambda h: h.is_global_position_ok
                                and h.is_home_position_ok, 50, 0.1)
            assert health.is_global_position_ok and health.is_home_position_ok
            assert health.is_armable
            pos = await tel.position()
            assert 59.89 <= pos.latitude_deg <= 59.90 and 10.62 <= pos.longitude_deg <= 10.64
            assert (await tel.battery()).remaining_percent > 90
            # parameters and the (empty) mission through MAVSDK's own plugins
            param = ParamAsync(drone)
            assert await param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
            await param.set_param_float("MPC_XY_VEL_MAX", 8.0)
            assert await param.get_param_float("MPC_XY_VEL_MAX") == pytest.approx(8.0)
            assert await param.get_param_int("SYS_FAILURE_EN") == 1
            assert list(await MissionRawAsync(drone).download_mission()) == []
            await act.arm()
            await act.takeoff()
            await poll_until(tel.position, lambda p: p.relative_altitude_m > 2.4, 100, 0.05)
            assert await tel.in_air()
            await off.set_velocity_ned(VelocityNedYaw(0.0, 3.0, 0.0, 90.0))
            await off.start()
            t0 = time.monotonic()
            speeds = []
            while time.monotonic() - t0 < 5.0 / speed:
                v = await tel.velocity_ned()
                speeds.append(((time.monotonic() - t0) * speed, v.east_m_s))
                await asyncio.sleep(0.02)
            assert await tel.flight_mode() == FlightMode.OFFBOARD
            # the accel limit (1 m/s^2): no faster than a*t (+ heartbeat/telemetry latency)
            for t, ve in speeds:
                assert ve <= 1.0 * t + 0.6
            await poll_until(tel.velocity_ned, lambda v: v.east_m_s > 2.9, 100, 0.05)
            assert (await tel.velocity_ned()).east_m_s == pytest.approx(3.0, abs=0.1)
            # stop streaming (the plugin goes away): failsafe hold after COM_OF_LOSS_T
            off.destroy()
            await poll_until(tel.flight_mode, lambda mode: mode == FlightMode.HOLD, 60, 0.05)
            assert await tel.flight_mode() == FlightMode.HOLD
            await poll_until(tel.velocity_ned, lambda v: abs(v.east_m_s) < 0.05, 100, 0.05)
            assert abs((await tel.velocity_ned()).east_m_s) < 0.05
            await act.land()
            await poll_until(tel.armed, lambda armed: not armed, 100, 0.1)
            assert not await tel.armed()
            assert (await tel.position()).relative_altitude_m < 0.1
            assert not await TelemetryAsync(systems[1]).armed()
