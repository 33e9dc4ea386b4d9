"""Constants the dish lattice's numpy bounds (``bounds``) and their compiled kernels (``dish_kernels``) must
share exactly, so that both widen every interval by the same amount (a test compares the two)."""

from __future__ import annotations

import math

# widening of angle / direction-cosine / dB values, relative and absolute: far above float64 rounding
WIDEN_REL, WIDEN_ABS = 1e-9, 1e-9
# degrees per radian: np.degrees(x) is exactly x * DEG_PER_RAD, one multiplication cheaper to call
DEG_PER_RAD = 180.0 / math.pi
