"""Physical limits the scenario schema (env/schema.py) and the plausibility checks (env/plausibility.py)
both test against: speed of light, the dish's 3 dB points, the ESA scan range, how many UAVs fit an area.
Kept below both so that neither imports the other for a constant."""

from __future__ import annotations

import math

SPEED_OF_LIGHT_M_S = 299_792_458.0
#: u = (pi D / lambda) sin(theta) where the (1 - r^2)^p dish pattern is 3.01 dB below its peak, per taper_p
#: (numerically from the Bessel pattern in physics/patterns.py; HPBW = 2 asin(u3 lambda / (pi D)), i.e.
#: 58.96, 72.75, 84.38, 94.62, 103.88 lambda/D degrees for small angles -- the docstring's 58.9 and 72.7
#: for p = 0 and 1; the linear rule (58.9 + 13.8 p) overstates p >= 2 by up to 10%)
DISH_U3 = (1.6163400, 1.9944174, 2.3133309, 2.5941464, 2.8478266)
#: the largest steering angle (degrees from the array normal) an ESA is modelled at: its scan range
SCAN_LIMIT_DEG = 60.0
#: the largest minimum distance of n points in a unit square (n = 2..8; the optimal spreading of points):
#: a collision-free 2D formation of n UAVs needs collision distance <= side * this
_SQUARE_SPREAD = {2: math.sqrt(2.0), 3: math.sqrt(6.0) - math.sqrt(2.0), 4: 1.0, 5: math.sqrt(2.0) / 2,
                  6: 0.6009252125773316, 7: 4.0 - 2.0 * math.sqrt(3.0), 8: (math.sqrt(6.0) - math.sqrt(2.0)) / 2}
#: the matcher evaluates every candidate for every env and sensor each step: a window beyond this many
#: candidates (2D: (2 halfwidth / step + 1)^2) is a memory and time sink, not a measurement
MAX_CANDIDATES = 100_000
#: the reference tables of the dish extend this far (degrees) at least; build_pattern uses the larger of
#: it and 2 area_halfwidth_deg + 1
MIN_DISH_EXTENT_DEG = 30.0


def max_collision_distance_deg(dims: int, n_uavs: int, area_halfwidth_deg: float) -> float:
    """The largest collision distance at which ``n_uavs`` UAVs still fit into the test area without a
    collision: 1D, evenly spread over its width; 2D, the optimal spreading of n points in the square."""
    width = 2.0 * area_halfwidth_deg
    return width / (n_uavs - 1) if dims == 1 else width * _SQUARE_SPREAD[n_uavs]
