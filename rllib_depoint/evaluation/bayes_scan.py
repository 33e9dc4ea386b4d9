"""A scanning formation for the Bayes filter on the raw powers (issue 19): the CRB pair rotating around the
filter's prediction (a conical scan).

Why: with two probes and an unknown level, a step's power ratio fixes the de-pointing along the pair's
axis only (for a near-Gaussian main lobe the log-ratio is linear in the along-axis offset and blind to the
cross-axis one); a pair fixed in orientation leaves the cross-axis direction to the motion model's
restoring term.  Rotating the pair turns the blind direction round, so over a few steps every direction is
measured, as a conical scan does with one feed.  The Kalman controller's formation is the special case
``rotation_deg_per_step = 0``.
"""

from __future__ import annotations

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.config import ScenarioConfig
from .tracker_controller import TrackerController

#: the issue's rotation per step: 0.2 rad
ISSUE_ROTATION_DEG_PER_STEP = float(np.degrees(0.2))
#: the rotations ``depoint evaluate --baselines bayes_scan`` tunes over on validation episodes, degrees per
#: step: none (the Kalman controller's formation: a row where the scan does not pay keeps the fixed pair),
#: the issue's 0.2 rad, half and twice that (benchmarks/bayes_powers_2d.py's SCAN_RATES)
SCAN_RATES_DEG = (0.0, *(round(float(np.degrees(r)), 3) for r in (0.1, 0.2, 0.4)))
#: the key of the rotation in a bayes_scan parameter record (the rest are bayes_powers's)
ROTATION_KEY = "rotation_deg_per_step"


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
    """The bayes_scan candidates: the tuned ``bayes_powers`` parameters at every rotation of ``SCAN_RATES_DEG``."""
    return [{**filter_params, ROTATION_KEY: rate} for rate in SCAN_RATES_DEG]


def scan_controller(env: BatchedDepointEnv, params: dict) -> ScanningBayesController:
    """The scanning controller of a bayes_scan parameter record (``scan_candidates``)."""
    p = dict(params)
    return ScanningBayesController(env, p, rotation_deg_per_step=float(p.pop(ROTATION_KEY, 0.0)))


def rotated(offsets_deg: np.ndarray, angle_deg: float) -> np.ndarray:
    """The formation offsets (N, 2), degrees, rotated by ``angle_deg`` about their centre (the origin)."""
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return offsets_deg @ np.array([[c, s], [-s, c]])


class ScanningBayesController(TrackerController):
    """The Kalman controller's formation on the ``bayes_powers`` filter's prediction, rotated by
    ``rotation_deg_per_step`` (degrees per step) about it; the filter's estimate is its own measurement."""

    name = "bayes_scan"

    def __init__(self, env: BatchedDepointEnv, params: dict | None = None,
                 rotation_deg_per_step: float = ISSUE_ROTATION_DEG_PER_STEP, seed: int = 0):
        if env.dims != 2 and rotation_deg_per_step != 0:
            raise ValueError(f"a conical scan needs a 2D pattern (the scenario has {env.dims} axis)")
        if not np.isfinite(rotation_deg_per_step):
            raise ValueError(f"rotation_deg_per_step {rotation_deg_per_step}: allowed a finite angle in degrees")
        super().__init__(env, "bayes_powers", params, seed)
        self.rotation_deg_per_step = float(rotation_deg_per_step)
        self.own_measurement = ("filtered", "bayes_powers tracker, scanning formation (its own)")
        self._base = self.offsets.copy()

    def formation_at(self, k: int) -> np.ndarray:
        """The formation's offsets (N, d), degrees, from the prediction at step boundary ``k``."""
        if self.rotation_deg_per_step == 0:
            return self._base
        return rotated(self._base, k * self.rotation_deg_per_step)

    def initial_positions_deg(self, env):
        return self.formation_at(0)

    def act(self, obs, env):
        # the formation of the step the UAVs will measure at next, around where the filter predicts the beam
        self.offsets = self.formation_at(env.step_index + 1)
        return super().act(obs, env)
