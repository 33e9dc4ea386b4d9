"""Antenna-under-test (AUT) radiation patterns, normalised gain in dB, vectorised.

Every pattern answers two questions:

* ``gain_db(direction_deg, beam_deg)``: the true gain seen by a probe in ``direction_deg`` while the AUT
  beam points at ``beam_deg`` (what the simulator measures);
* ``reference_db(direction_deg, beam_deg)``: the *pre-collected* pattern the estimator matches against,
  tabulated with the paper's granularity (0.05 deg in angle; for the ULA one pattern per steering angle
  every 0.01 deg).

Directions are arrays ``(..., d)`` with ``d = 1`` (a 1D cut, angle in degrees) or ``d = 2``
(azimuth/elevation in degrees); broadcasting follows numpy.  Angles are measured from the scenario's
nominal direction, so a de-pointing of zero means the beam points at the nominal (or, for an ESA, the
evaluation) direction.  Gains never go below ``GAIN_FLOOR_DB`` so that no dB value is ever ``-inf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import special
from scipy.signal.windows import taylor

GAIN_FLOOR_DB = -80.0
SPEED_OF_LIGHT_M_S = 299_792_458.0


def amplitude_to_db(amplitude: np.ndarray) -> np.ndarray:
    """20 log10 |amplitude|, floored at ``GAIN_FLOOR_DB``."""
    power = np.abs(amplitude) ** 2
    return 10.0 * np.log10(np.maximum(power, 10.0 ** (GAIN_FLOOR_DB / 10.0)))


def off_axis_angle_deg(direction_deg: np.ndarray, beam_deg: np.ndarray) -> np.ndarray:
    """Angle between a direction and the beam axis, in degrees; shape ``(...)``.

    1D: the plain difference.  2D: the great-circle angle between the two azimuth/elevation directions.
    """
    direction_deg = np.asarray(direction_deg, dtype=float)
    beam_deg = np.asarray(beam_deg, dtype=float)
    if direction_deg.shape[-1] == 1:
        return np.abs(direction_deg[..., 0] - beam_deg[..., 0])
    az1, el1 = np.radians(direction_deg[..., 0]), np.radians(direction_deg[..., 1])
    az2, el2 = np.radians(beam_deg[..., 0]), np.radians(beam_deg[..., 1])
    # Haversine form: accurate for the sub-degree angles that matter here (arccos of a dot is not).
    hav = np.sin((el1 - el2) / 2) ** 2 + np.cos(el1) * np.cos(el2) * np.sin((az1 - az2) / 2) ** 2
    return np.degrees(2.0 * np.arcsin(np.sqrt(np.clip(hav, 0.0, 1.0))))


def direction_cosines(direction_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of an azimuth/elevation direction in degrees: u = cos(el) sin(az), v = sin(el)."""
    az, el = np.radians(direction_deg[..., 0]), np.radians(direction_deg[..., 1])
    return np.cos(el) * np.sin(az), np.sin(el)


def half_power_beamwidth_deg(cut_db, start_deg: float = 0.0, max_deg: float = 90.0) -> float:
    """Full -3 dB beamwidth of a symmetric or steered cut ``cut_db(theta_deg)`` around ``start_deg``."""

    def edge(sign: float) -> float:
        theta = start_deg + sign * np.linspace(0.0, max_deg, 200_001)
        below = np.nonzero(cut_db(theta) <= cut_db(np.array([start_deg]))[0] - 3.0103)[0]
        if below.size == 0:
            raise ValueError("pattern never drops 3 dB below its peak")
        i = below[0]
        # linear interpolation between the last sample above and the first below -3 dB
        t0, t1 = theta[i - 1], theta[i]
        g0, g1 = cut_db(np.array([t0, t1])) - cut_db(np.array([start_deg]))[0]
        return float(t0 + (t1 - t0) * (-3.0103 - g0) / (g1 - g0))

    return abs(edge(+1.0) - edge(-1.0))


@dataclass
class Pattern:
    """Base class: a pattern with ``dims`` angular dimensions and a tabulated reference."""

    dims: int = 1
    #: spacing in degrees of the estimator's candidate de-pointings
    candidate_step_deg: float = 0.05
    #: angular granularity of the pre-collected reference pattern, degrees
    reference_step_deg: float = 0.05
    is_esa: bool = False

    def gain_db(self, direction_deg: np.ndarray, beam_deg: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reference_db(self, direction_deg: np.ndarray, beam_deg: np.ndarray) -> np.ndarray:
        return self.gain_db(direction_deg, beam_deg)

    def hpbw_deg(self) -> float:
        """Half-power beamwidth (full width, degrees) of the beam at zero de-pointing, along axis 0."""
        zero = np.zeros(self.dims)

        def cut(theta: np.ndarray) -> np.ndarray:
            direction = np.zeros(theta.shape + (self.dims,))
            direction[..., 0] = theta
            return self.gain_db(direction, zero)

        return half_power_beamwidth_deg(cut)


@dataclass
class _RadialTable:
    """Linear interpolation of a function of a non-negative angle on a uniform grid (vectorised)."""

    step_deg: float
    values: np.ndarray

    def __call__(self, angle_deg: np.ndarray) -> np.ndarray:
        x = np.asarray(angle_deg, dtype=float) / self.step_deg
        last = self.values.size - 1
        x = np.clip(x, 0.0, last)
        i = np.minimum(x.astype(np.int64), last - 1)
        frac = x - i
        return self.values[i] * (1.0 - frac) + self.values[i + 1] * frac


@dataclass
class ParabolicDish(Pattern):
    """Circular aperture with (1 - r^2)^p illumination.

    E(u) = 2^(p+1) (p+1)! J_{p+1}(u) / u^(p+1),  u = (pi D / lambda) sin(theta).
    p = 0: uniform (HPBW 58.9 lambda/D deg, first sidelobe -17.6 dB); p = 1: HPBW 72.7 lambda/D deg, -24.6 dB.
    """

    diameter_m: float = 0.6
    frequency_hz: float = 14.25e9
    taper_p: int = 1
    reference_extent_deg: float = 30.0
    _table: _RadialTable = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = int(round(self.reference_extent_deg / self.reference_step_deg))
        grid = np.arange(n + 1) * self.reference_step_deg
        self._table = _RadialTable(self.reference_step_deg, self.off_axis_gain_db(grid))

    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_M_S / self.frequency_hz

    def off_axis_gain_db(self, theta_deg: np.ndarray) -> np.ndarray:
        """Gain in dB at off-axis angle ``theta_deg`` (degrees)."""
        p = self.taper_p
        u = math.pi * self.diameter_m / self.wavelength_m * np.sin(np.radians(np.asarray(theta_deg, float)))
        small = np.abs(u) < 1e-6
        safe_u = np.where(small, 1.0, u)
        e = 2.0 ** (p + 1) * math.factorial(p + 1) * special.jv(p + 1, safe_u) / safe_u ** (p + 1)
        return amplitude_to_db(np.where(small, 1.0, e))

    def gain_db(self, direction_deg, beam_deg):
        return self.off_axis_gain_db(off_axis_angle_deg(direction_deg, beam_deg))

    def reference_db(self, direction_deg, beam_deg):
        return self._table(off_axis_angle_deg(direction_deg, beam_deg))


def _array_weights(n_elements: int, taper: str, sidelobe_db: float) -> np.ndarray:
    if taper == "uniform":
        return np.ones(n_elements)
    if taper == "taylor":
        # scipy wants the suppression as a positive number of dB; the config gives the level (negative)
        return taylor(n_elements, nbar=4, sll=abs(sidelobe_db), norm=True)
    raise ValueError(f"taper must be 'uniform' or 'taylor', got {taper!r}")


def _array_factor(weights: np.ndarray, spacing_wl: float, du: np.ndarray) -> np.ndarray:
    """Normalised array factor of a linear array at direction-cosine offsets ``du`` (any shape)."""
    n = weights.size
    if np.all(weights == weights[0]):
        # uniform weights: the closed-form Dirichlet kernel, N times cheaper than the element sum
        half = np.pi * spacing_wl * du
        s = np.sin(half)
        tiny = np.abs(s) < 1e-12
        ratio = np.sin(n * half) / (n * np.where(tiny, 1.0, s))
        # at the grating-lobe points sin(half) = 0 and the kernel tends to cos(k pi)^(n-1) = +-1
        return np.where(tiny, np.cos(half * (n - 1)), ratio)
    positions = (np.arange(n) - (n - 1) / 2.0) * spacing_wl  # centred: real-valued AF for symmetric weights
    phase = 2.0 * np.pi * du[..., None] * positions
    return (np.cos(phase) @ weights) / weights.sum()


@dataclass
class UniformLinearArray(Pattern):
    """Electronically steered uniform linear array in one plane.

    The beam is steered to ``evaluation_angle_deg + de-pointing``; directions and de-pointings are measured
    from the evaluation angle (the paper evaluates at 5 deg).  Gain includes the element pattern: the
    exponent ``element_exponent_q`` applies to the amplitude, cos^q of the angle from the array normal, so
    the power pattern goes as cos^(2q) (20 q log10 cos dB); the peak drops with scan, and the gain is
    normalised to the broadside peak.  The reference library holds one
    pattern per steering angle every ``candidate_step_deg`` (0.01 deg), sampled every
    ``reference_step_deg`` (0.05 deg) in angle, as in the paper.
    """

    n_elements: int = 16
    spacing_wl: float = 0.5
    taper: str = "uniform"
    taylor_sidelobe_db: float = -30.0
    element_exponent_q: float = 1.0  # amplitude ~ cos^q of the angle from the normal, power ~ cos^(2q)
    evaluation_angle_deg: float = 5.0
    candidate_step_deg: float = 0.01
    is_esa: bool = True
    #: half-width of the steering-angle library and of the sampled angle range (degrees from evaluation)
    library_halfwidth_deg: float = 10.0
    _library: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._weights = _array_weights(self.n_elements, self.taper, self.taylor_sidelobe_db)
        n_steer = int(round(self.library_halfwidth_deg / self.candidate_step_deg))
        self._steer_grid = np.arange(-n_steer, n_steer + 1) * self.candidate_step_deg
        n_ang = int(round(self.library_halfwidth_deg / self.reference_step_deg))
        self._angle_grid = np.arange(-n_ang, n_ang + 1) * self.reference_step_deg
        self._library = self._cut_db(self._angle_grid[None, :], self._steer_grid[:, None])

    def _cut_db(self, theta_rel_deg: np.ndarray, steer_rel_deg: np.ndarray) -> np.ndarray:
        theta = np.radians(self.evaluation_angle_deg + theta_rel_deg)
        steer = np.radians(self.evaluation_angle_deg + steer_rel_deg)
        du = np.sin(theta) - np.sin(steer)
        af = _array_factor(self._weights, self.spacing_wl, np.broadcast_to(du, np.broadcast(du).shape))
        element = np.maximum(np.cos(theta), 0.0) ** self.element_exponent_q
        return amplitude_to_db(af * element)

    def gain_db(self, direction_deg, beam_deg):
        return self._cut_db(np.asarray(direction_deg)[..., 0], np.asarray(beam_deg)[..., 0])

    def reference_db(self, direction_deg, beam_deg):
        theta = np.asarray(direction_deg, float)[..., 0]
        steer = np.asarray(beam_deg, float)[..., 0]
        # Nearest library pattern (candidates lie on its grid), linear interpolation in angle.
        s = np.clip(np.rint((steer - self._steer_grid[0]) / self.candidate_step_deg), 0, self._steer_grid.size - 1)
        x = np.clip((theta - self._angle_grid[0]) / self.reference_step_deg, 0.0, self._angle_grid.size - 1)
        i = np.minimum(x.astype(np.int64), self._angle_grid.size - 2)
        frac = x - i
        flat = s.astype(np.int64) * self._angle_grid.size + i  # one flat gather is cheaper than 2D indexing
        lib = self._library.ravel()
        return np.take(lib, flat) * (1.0 - frac) + np.take(lib, flat + 1) * frac

    def hpbw_deg(self) -> float:
        return half_power_beamwidth_deg(lambda t: self._cut_db(t, np.zeros_like(t)))


@dataclass
class PlanarArray(Pattern):
    """Electronically steered rectangular planar array (2D), separable weights, in direction cosines.

    Computed on the fly (no library): amplitude AF = AF_x(u - u0) AF_y(v - v0) times cos^q of the angle from
    the array normal (q = ``element_exponent_q``, an amplitude exponent: the power goes as cos^(2q)).  Directions are azimuth/elevation in degrees measured from the evaluation direction.
    """

    dims: int = 2
    n_x: int = 12
    n_y: int = 12
    spacing_wl: float = 0.5
    taper: str = "uniform"
    taylor_sidelobe_db: float = -30.0
    element_exponent_q: float = 1.0  # amplitude ~ cos^q of the angle from the normal, power ~ cos^(2q)
    evaluation_angle_deg: tuple[float, float] = (0.0, 5.0)
    candidate_step_deg: float = 0.05
    is_esa: bool = True

    def __post_init__(self) -> None:
        self._wx = _array_weights(self.n_x, self.taper, self.taylor_sidelobe_db)
        self._wy = _array_weights(self.n_y, self.taper, self.taylor_sidelobe_db)
        self._eval = np.asarray(self.evaluation_angle_deg, dtype=float)

    def gain_db(self, direction_deg, beam_deg):
        u, v = direction_cosines(np.asarray(direction_deg, float) + self._eval)
        u0, v0 = direction_cosines(np.asarray(beam_deg, float) + self._eval)
        du, dv = np.broadcast_arrays(u - u0, v - v0)
        af = _array_factor(self._wx, self.spacing_wl, du) * _array_factor(self._wy, self.spacing_wl, dv)
        cos_normal = np.sqrt(np.clip(1.0 - u**2 - v**2, 0.0, 1.0))
        return amplitude_to_db(af * cos_normal**self.element_exponent_q)


@dataclass
class MeasuredPattern(Pattern):
    """A user's measured pattern: gain in dB on an angle grid in degrees, as a function of the offset from
    the beam axis (1D: ``offset``; 2D: ``(offset_az, offset_el)``), interpolated linearly.

    Outside the measured grid the gain is the file's minimum (a probe there sees the pattern's floor).
    """

    grid_deg: tuple[np.ndarray, ...] = ()
    values_db: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        self.dims = len(self.grid_deg)
        self._floor = float(np.min(self.values_db))

    def gain_db(self, direction_deg, beam_deg):
        offset = np.asarray(direction_deg, float) - np.asarray(beam_deg, float)
        return _interp_regular(self.grid_deg, self.values_db, offset, self._floor)


def _interp_regular(grids, values, points, fill):
    """Multilinear interpolation on a rectilinear (monotonic, not necessarily uniform) grid."""
    shape = points.shape[:-1]
    out = np.zeros(shape)
    inside = np.ones(shape, dtype=bool)
    idx, fracs = [], []
    for axis, g in enumerate(grids):
        x = points[..., axis]
        inside &= (x >= g[0]) & (x <= g[-1])
        i = np.clip(np.searchsorted(g, x, side="right") - 1, 0, g.size - 2)
        idx.append(i)
        fracs.append(np.clip((x - g[i]) / (g[i + 1] - g[i]), 0.0, 1.0))
    for corner in range(2 ** len(grids)):
        weight = np.ones(shape)
        index = []
        for axis in range(len(grids)):
            bit = (corner >> axis) & 1
            weight = weight * (fracs[axis] if bit else 1.0 - fracs[axis])
            index.append(idx[axis] + bit)
        out = out + weight * values[tuple(index)]
    return np.where(inside, out, fill)
