"""The RF model (MODEL 4.3): the received signal strength of the emitter, one implementation for
the batch kernel and the MAVLink vehicle simulator.

Log-distance path loss: P = tx - 10 alpha log10(d) [dB] at distance d [m] (tx at d = 0), to which
the callers add their N(0, noise_std^2) noise. The kernel uses the horizontal distance; the
vehicle simulator the horizontal or the 3-D one (``--rss-distance``).
"""

from __future__ import annotations

import math

from numba import njit

from onboard.fastmath import fast_log


@njit(cache=True, inline="always")
def rss_db_d2(d2: float, tx_db: float, alpha: float) -> float:
    """Noise-free RSS [dB] at squared distance ``d2`` [m^2] from the emitter:
    tx - 10 alpha log10(d) = tx - (5 alpha / ln 10) ln(d^2); tx at d = 0. Branch-free, the log
    :func:`onboard.fastmath.fast_log` (loops over agents vectorise)."""
    v = tx_db - (5.0 * alpha / math.log(10.0)) * fast_log(d2)
    return tx_db if d2 == 0.0 else v


@njit(cache=True, inline="always")
def rss_db(x: float, y: float, ex: float, ey: float, tx_db: float, alpha: float) -> float:
    """Noise-free RSS [dB] at (x, y) of an emitter at (ex, ey) [m] (horizontal distance)."""
    dx = x - ex
    dy = y - ey
    return rss_db_d2(dx * dx + dy * dy, tx_db, alpha)
