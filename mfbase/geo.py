"""Area frame <-> WGS84, a flat-earth tangent plane at the area's south-west corner.

Area frame: x east, y north, metres from the SW corner (lat0, lon0). Accurate to centimetres over a
few kilometres, which is all a scenario spans. The simulator converts its vehicles' positions
with it and the onboard node converts ``GLOBAL_POSITION_INT`` back to the area frame.
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6378137.0


def area_to_latlon(x_m: float, y_m: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    """(lat, lon) in degrees of the area point (x east, y north) [m]."""
    lat = lat0_deg + math.degrees(y_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(x_m / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon


def latlon_to_area(lat_deg: float, lon_deg: float, lat0_deg: float,
                   lon0_deg: float) -> tuple[float, float]:
    """(x east, y north) [m] in the area frame of the point (lat, lon) [deg]."""
    y = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    x = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return x, y
