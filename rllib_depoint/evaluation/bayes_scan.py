"""A scanning formation for the Bayes filter on the raw powers (issue 19): the CRB pair rotating around the
filter's prediction (a conical scan).

Why: with two probes and an unknown level, a step's power ratio fixes the de-pointing along the pair's
axis only (for a near-Gaussian main lobe the log-ratio is linear in the along-axis offset and blind to the
cross-axis one); a pair fixed in orientation leaves the cross-axis direction to the motion model's
restoring term.  Rotating the pair turns the blind direction round, so over a few steps every direction is
measured, as a conical scan does with one feed.  The Kalman controller's formation is the special case
``rotation_deg_per_step = 0``, ``radius_scale = 1``.

Why a radius: the commanded circle is not the flown one.  The UAVs move at most ``geometry.max_step_deg``
per axis and step, and a pair turning 0.2 rad per step at the CRB pair's distance (0.64 deg on the 2-UAV 2D
row) would need 0.13 deg per step: the speed-limited UAVs lag inside it (flown 0.57 deg).  Commanded 3x as
far, they run at their limit and settle on a circle of 0.63 deg, about the CRB pair's distance, turning at
the commanded rate (2 validation episodes, 2026-12-25:
benchmarks/bayes_scan_flown.py, docs/results/trackers.md).  So the radius is tuned
with the rotation (on validation episodes: 3x measured 0.0822 against 0.0987 at 1x), and what it buys is a
pair at the CRB distance that keeps up with the turn.
"""

from __future__ import annotations

import numpy as np

from ..env.batched import BatchedDepointEnv, rotated  # noqa: F401  (rotated: re-exported)
from ..env.config import ScenarioConfig
from .tracker_controller import TrackerController

#: the issue's rotation per step: 0.2 rad
ISSUE_ROTATION_DEG_PER_STEP = float(np.degrees(0.2))
#: the rotations ``depoint evaluate --baselines bayes_scan`` tunes over on validation episodes, degrees per
#: step: none (the Kalman controller's formation: a row where the scan does not pay keeps the fixed pair),
#: the issue's 0.2 rad, half and twice that (benchmarks/bayes_powers_2d.py's SCAN_RATES)
SCAN_RATES_DEG = (0.0, *(round(float(np.degrees(r)), 3) for r in (0.1, 0.2, 0.4)))
#: the formation's distances from the prediction over the CRB pair's, tuned with each non-zero rotation
SCAN_RADIUS_SCALES = (1.0, 2.0, 3.0)
#: the keys of the rotation and the radius in a bayes_scan parameter record (the rest are bayes_powers's)
ROTATION_KEY = "rotation_deg_per_step"
RADIUS_KEY = "radius_scale"


def scan_mismatch(cfg: ScenarioConfig) -> str | None:
    """Why ``bayes_scan`` cannot fly scenario ``cfg`` (None: it can): the scan turns the formation about a 2D
    prediction, so it needs a 2D pattern (every scenario has 2 or more UAVs: ``geometry.n_uavs``)."""
    if cfg.geometry.dims == 2:
        return None
    return (f"bayes_scan rotates the CRB formation about the Bayes filter's 2D prediction: it needs "
            f"geometry.dims 2; {cfg.name!r} has geometry.dims {cfg.geometry.dims} (allowed: the 2D scenarios, "
            f"e.g. parabolic_2d, ship_2d, leo_550_dish, ura_2d, esa_scan_2d; bayes_powers flies the fixed "
            f"formation on any scenario)")


def scan_candidates(filter_params: dict) -> list[dict]:
    """The bayes_scan candidates: the tuned ``bayes_powers`` parameters at every rotation of ``SCAN_RATES_DEG``,
    each non-zero one at every radius of ``SCAN_RADIUS_SCALES`` (no rotation: the Kalman controller's pair)."""
    return [{**filter_params, ROTATION_KEY: rate, RADIUS_KEY: radius}
            for rate in SCAN_RATES_DEG for radius in (SCAN_RADIUS_SCALES if rate else (1.0,))]


def split_scan_params(params: dict) -> tuple[dict, float, float]:
    """A bayes_scan parameter record -> (the bayes_powers parameters, rotation in degrees per step, radius
    scale); a record without a radius (written before it was tuned) has the CRB pair's, 1."""
    p = dict(params)
    return p, float(p.pop(ROTATION_KEY, 0.0)), float(p.pop(RADIUS_KEY, 1.0))


def scan_label(params: dict) -> str:
    """How a bayes_scan record flies, in words (for tables and evaluate's condition column)."""
    _, rate, radius = split_scan_params(params)
    return f"rotating {rate:g} deg per step" + (f", {radius:g}x the CRB pair's radius" if radius != 1.0 else "")


def scan_controller(env: BatchedDepointEnv, params: dict) -> ScanningBayesController:
    """The scanning controller of a bayes_scan parameter record (``scan_candidates``)."""
    p, rate, radius = split_scan_params(params)
    return ScanningBayesController(env, p, rotation_deg_per_step=rate, radius_scale=radius)


class ScanningBayesController(TrackerController):
    """The Kalman controller's formation on the ``bayes_powers`` filter's prediction, its offsets scaled by
    ``radius_scale`` and rotated by ``rotation_deg_per_step`` (degrees per step) about it; the filter's
    estimate is its own measurement."""

    name = "bayes_scan"

    def __init__(self, env: BatchedDepointEnv, params: dict | None = None,
                 rotation_deg_per_step: float = ISSUE_ROTATION_DEG_PER_STEP, seed: int = 0,
                 radius_scale: float = 1.0):
        if env.dims != 2 and rotation_deg_per_step != 0:
            raise ValueError(f"a conical scan needs a 2D pattern (the scenario has {env.dims} axis)")
        if not np.isfinite(rotation_deg_per_step):
            raise ValueError(f"rotation_deg_per_step {rotation_deg_per_step}: allowed a finite angle in degrees")
        if not (np.isfinite(radius_scale) and radius_scale > 0):
            raise ValueError(f"radius_scale {radius_scale}: allowed a finite number > 0 (1: the CRB pair's)")
        super().__init__(env, "bayes_powers", params, seed)
        self.rotation_deg_per_step, self.radius_scale = float(rotation_deg_per_step), float(radius_scale)
        self.own_measurement = ("filtered", "bayes_powers tracker, scanning formation (its own)")
        self.offsets = self.offsets * self.radius_scale
        self._base = self.offsets.copy()

    def formation_at(self, k: int) -> np.ndarray:
        """The formation's offsets (N, d), degrees, from the prediction at step boundary ``k``."""
        if self.rotation_deg_per_step == 0:  # (a scaled fixed pair where radius_scale != 1)
            return self._base
        return rotated(self._base, k * self.rotation_deg_per_step)

    def initial_positions_deg(self, env):
        return self.formation_at(0)

    def act(self, obs, env):
        # the formation of the step the UAVs will measure at next, around where the filter predicts the beam
        self.offsets = self.formation_at(env.step_index + 1)
        return super().act(obs, env)
