"""A planar ESA steered along a track: the pattern of the current steering, in the moving measuring frame.

``patterns.PlanarArray`` evaluates a fixed steering (``evaluation_angle_deg``) with offsets added to its
azimuth/elevation.  Here the commanded direction ``c`` moves over the scan range during the test
(``physics.orbit``: a scan profile or a satellite pass in the array's frame), and offsets are the measuring
frame's (degrees from ``c`` along the transported axes ``e0``, ``e1``; azimuthal-equidistant).  A probe
offset ``x`` and a beam offset ``delta`` map to unit vectors ``p`` and ``b`` in the array frame (u, v along
the array axes, w along its normal), and

    gain = | AF_x(u_p - u_b) AF_y(v_p - v_b) | * w_p^q      (normalised to the broadside peak)

with the same separable array factors and cos^q element amplitude as ``PlanarArray``.  That holds both
steering effects through the direction cosines: the scan loss (the element amplitude at the scan angle
theta, cos^q theta, i.e. 20 q log10 cos theta dB at the peak) and the beam broadening (the array factor is
fixed in (u, v), and a step in u is 1 / cos theta wider in angle along the scan plane).

``SteeredArrayView`` is the pattern at one steering (one step of the track): what a probe sees and what
the matcher searches (its reference is the pattern of the current steering, computed exactly like the
truth, as ``PlanarArray``'s is).  All envs of a batch share the step, so a view needs no env axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .patterns import Pattern, _array_factor, _array_weights, amplitude_to_db


def _exp_map(offsets_deg: np.ndarray, c: np.ndarray, e0: np.ndarray, e1: np.ndarray) -> np.ndarray:
    x = np.radians(np.asarray(offsets_deg, float))
    rho = np.sqrt(x[..., 0] ** 2 + x[..., 1] ** 2)[..., None]
    sinc = np.where(rho > 1e-12, np.sin(rho) / np.where(rho > 0, rho, 1.0), 1.0)
    return np.cos(rho) * c + sinc * (x[..., :1] * e0 + x[..., 1:2] * e1)


@dataclass
class SteeredArrayView(Pattern):
    """A planar array's pattern at one steering ``c`` with measuring axes ``e0``, ``e1`` (array-frame unit
    vectors); directions and beams are offsets (..., 2) in degrees from ``c``."""

    dims: int = 2
    c: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    e0: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    e1: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    wx: np.ndarray = field(default_factory=lambda: np.ones(12))
    wy: np.ndarray = field(default_factory=lambda: np.ones(12))
    spacing_wl: float = 0.5
    element_exponent_q: float = 1.0
    candidate_step_deg: float = 0.05
    is_esa: bool = True

    @property
    def scan_angle_deg(self) -> float:
        """Angle of the steering from the array normal, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.c[2], -1.0, 1.0))))

    def gain_db(self, direction_deg, beam_deg):
        p = _exp_map(direction_deg, self.c, self.e0, self.e1)
        b = _exp_map(beam_deg, self.c, self.e0, self.e1)
        du, dv = np.broadcast_arrays(p[..., 0] - b[..., 0], p[..., 1] - b[..., 1])
        af = _array_factor(self.wx, self.spacing_wl, du) * _array_factor(self.wy, self.spacing_wl, dv)
        element = np.maximum(p[..., 2], 0.0) ** self.element_exponent_q
        return amplitude_to_db(af * np.broadcast_to(element, af.shape))


@dataclass
class SteeredPlanarArray:
    """The array itself (weights, spacing, element exponent) and its views along a track."""

    n_x: int = 12
    n_y: int = 12
    spacing_wl: float = 0.5
    taper: str = "uniform"
    taylor_sidelobe_db: float = -30.0
    element_exponent_q: float = 1.0
    candidate_step_deg: float = 0.05

    def __post_init__(self) -> None:
        self._wx = _array_weights(self.n_x, self.taper, self.taylor_sidelobe_db)
        self._wy = _array_weights(self.n_y, self.taper, self.taylor_sidelobe_db)

    def view(self, c: np.ndarray, e0: np.ndarray, e1: np.ndarray) -> SteeredArrayView:
        """The pattern at steering ``c`` (array-frame unit vector) with measuring axes ``e0``, ``e1``."""
        return SteeredArrayView(c=np.asarray(c, float), e0=np.asarray(e0, float), e1=np.asarray(e1, float),
                                wx=self._wx, wy=self._wy, spacing_wl=self.spacing_wl,
                                element_exponent_q=self.element_exponent_q,
                                candidate_step_deg=self.candidate_step_deg)

    def views_along(self, frame) -> list[SteeredArrayView]:
        """One view per step boundary of a ``orbit.MovingFrame`` (T + 1 views)."""
        return [self.view(frame.c[k], frame.e0[k], frame.e1[k]) for k in range(frame.c.shape[0])]
