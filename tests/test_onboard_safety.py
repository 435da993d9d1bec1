"""Setpoint safety (geofence, limits) and connection-string parsing."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mfbase.errors import MfswarmError
from mfbase.mavlink import parse_url
from onboard.safety import fence_velocity, safe_velocity

W = H = 1000.0
MARGIN, LOOK = 20.0, 3.0

pos = st.floats(-200.0, 1200.0)
vel = st.floats(-50.0, 50.0)


@settings(max_examples=500, deadline=None)
@given(pos, pos, vel, vel)
def test_fence_never_lets_the_drone_out_and_brings_it_back(x, y, vx, vy):
    ux, uy = safe_velocity(x, y, vx, vy, width=W, height=H, margin=MARGIN, lookahead_s=LOOK,
                           max_speed=10.0)
    assert math.hypot(ux, uy) <= 10.0 + 1e-9
    for p, u, size in ((x, ux, W), (y, uy, H)):
        if -MARGIN <= p <= size + MARGIN:
            assert -MARGIN - 1e-9 <= p + u * LOOK <= size + MARGIN + 1e-9
        elif p < -MARGIN:
            assert u > 0
        else:
            assert u < 0


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1000.0), st.floats(0.0, 1000.0), vel, vel)
def test_fence_leaves_inside_motion_alone(x, y, vx, vy):
    if -MARGIN <= x + vx * LOOK <= W + MARGIN and -MARGIN <= y + vy * LOOK <= H + MARGIN:
        assert fence_velocity(x, y, vx, vy, W, H, MARGIN, LOOK, 2.0) == (vx, vy)


@pytest.mark.parametrize("bad", [(math.nan, 1.0), (1.0, math.inf), (-math.inf, math.nan)])
def test_non_finite_requests_become_a_stop(bad):
    assert safe_velocity(500.0, 500.0, *bad, width=W, height=H, margin=MARGIN, lookahead_s=LOOK,
                         max_speed=10.0) == (0.0, 0.0)


@pytest.mark.parametrize("url,kind,host,port", [
    ("udpout:127.0.0.1:14601", "udpout", "127.0.0.1", 14601),
    ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
    ("udp:127.0.0.1:14550", "udpin", "127.0.0.1", 14550),  # pymavlink: udp = listen
    ("udpin::14550", "udpin", "0.0.0.0", 14550),
])
def test_parse_udp_urls(url, kind, host, port):
    ep = parse_url(url)
    assert (ep.kind, ep.host, ep.port) == (kind, host, port)


def test_parse_serial_urls():
    assert parse_url("serial:/dev/ttyAMA0:921600").baud == 921600
    ep = parse_url("/dev/ttyUSB0,57600")
    assert (ep.kind, ep.host, ep.baud) == ("serial", "/dev/ttyUSB0", 57600)


@pytest.mark.parametrize("bad", ["127.0.0.1:14550", "tcp:1.2.3.4:5", "udpout:host", "udp:x:99999",
                                 "udpout:h:-1", ""])
def test_malformed_urls_are_named(bad):
    with pytest.raises(MfswarmError, match="expected udpout"):
        parse_url(bad, "--autopilot")
