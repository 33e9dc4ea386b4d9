"""The learned filter on the Bayes filter's base (``depoint filter train --base-tracker bayes_powers``): the
GRU's residual is taken over the particle filter on the raw powers (``physics.trackers.particle``) instead
of the Kalman tracker, and the episodes are flown in that filter's formation (the CRB pair on its own
prediction), so the learned filter is scored where only the estimator differs from the row's Bayes filter.

Why: on the ambiguous 2D rows (2 UAVs, unknown level) the Kalman tracker loses the beam and its formation
follows the lost track, which no post-processing of its episodes recovers; the Bayes filter on the powers
keeps the beam (its own prediction places the UAVs) and is the row's model-based limit, so a residual over
it starts at the limit (output 0 = the Bayes filter) and learns only what that filter misses (its particle
error, the motion model's q, the flat level prior).

Inputs per step (``feature_names``; relative to the filter, like the Kalman base's): the filter's prior
std, its correction (posterior minus prior), posterior std, posterior angle and rate, the posterior's
angle correlation across the axes (the ridge of a 2-probe measurement), the UAV positions relative to the
prediction, the powers minus their mean (the unknown level removed) and the phase.  Target: truth minus the
filter's posterior.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..errors import UserInputError
from ..evaluation.bayes_scan import (
    ISSUE_ROTATION_DEG_PER_STEP,
    RADIUS_KEY,
    ROTATION_KEY,
    ScanningBayesController,
    split_scan_params,
)
from .data import EXPLORATION_RESIDUAL_DEG, PHASE_STEPS, Recording

#: the base trackers ``--base-tracker`` accepts (kalman: the default, ``data.RecordingKalmanController``;
#: bayes_scan: the Bayes filter in the scanning formation, ``evaluation.bayes_scan``)
BASE_TRACKERS = ("kalman", "bayes_powers", "bayes_scan")
#: the Bayes base's parameters unless a tracker parameter file says otherwise: the 2-UAV 2D row's tuned
#: ones (docs/results/trackers/tracker_params_2d_2uav.json)
DEFAULT_BAYES_PARAMS = {"q_scale": 4.0, "level_memory": 1.0, "n_particles": 4000}


def feature_names(n_uavs: int, dims: int) -> list[str]:
    axes = [f"a{k}" for k in range(dims)]
    names = []
    for group in ("prior_std", "correction", "posterior_std", "posterior", "rate"):
        names += [f"{group}_{a}" for a in axes]
    if dims == 2:
        names.append("posterior_corr")
    names += [f"uav{i}_rel_{a}" for i in range(n_uavs) for a in axes]
    names += [f"power{i}_db_minus_mean" for i in range(n_uavs)]
    return names + ["phase"]


class RecordingBayesController(Recording, ScanningBayesController):
    """The Bayes filter's controller (the CRB formation on its prediction, rotated by
    ``rotation_deg_per_step`` about it: 0, the Kalman controller's formation) recording, at every step's
    powers, the learned filter's inputs, the filter's posterior and the truth; ``residual_std_deg`` (E,)
    adds the exploration residual (mean-free over the UAVs, as ``data.RecordingKalmanController``)."""

    def __init__(self, env: BatchedDepointEnv, params: dict, residual_std_deg: np.ndarray | None = None,
                 seed: int = 0, rotation_deg_per_step: float = 0.0, radius_scale: float = 1.0):
        super().__init__(env, params, rotation_deg_per_step, radius_scale=radius_scale)
        self._start_recording(residual_std_deg, seed)

    def _take(self, info: dict, env: BatchedDepointEnv) -> None:
        f = self.filter
        prior, prior_var = f.prior_angle_deg.copy(), f.prior_angle_var_deg2.copy()
        # what take_powers does, with the posterior read between the weights and the prediction
        f.reweight(f.powers_log_likelihood(info["powers_db"], info["positions_deg"], env.pattern, commit=True))
        post, post_var = f.angle_deg.copy(), f.angle_var_deg2.copy()
        w = f._weights()
        rate = (w[..., None] * f.particles[..., 1]).sum(axis=1)  # (E, d), deg/s
        parts = [np.sqrt(prior_var), post - prior, np.sqrt(post_var), post, rate]
        if f.dims == 2:
            dev = f.particles[..., 0] - post[:, None]
            cov = (w * dev[..., 0] * dev[..., 1]).sum(axis=1)
            parts.append((cov / np.sqrt(np.maximum(post_var.prod(axis=1), 1e-30)))[:, None])
        f.predict()
        powers = info["powers_db"]
        rel = (info["positions_deg"] - prior[:, None, :]).reshape(env.num_envs, -1)
        phase = np.full((env.num_envs, 1), min(len(self.rows), PHASE_STEPS) / PHASE_STEPS)
        self.rows.append(np.concatenate(parts + [rel, powers - powers.mean(axis=1, keepdims=True), phase],
                                        axis=1).astype(np.float32))
        self.truth.append(info["depointing_deg"].astype(np.float32))
        self.tracker_deg.append(post.astype(np.float32))


@dataclass(frozen=True)
class BayesBase:
    """The Bayes filter as the learned filter's base tracker: what ``train.datasets`` needs of a base (its
    features, its recording controller) and the record kept in filter.json."""

    params: dict = field(default_factory=lambda: dict(DEFAULT_BAYES_PARAMS))
    #: the scanning formation's rotation (degrees per step; 0: the Kalman controller's formation)
    rotation_deg_per_step: float = 0.0
    #: the scanning formation's distance from the prediction over the CRB pair's (1: the CRB pair's)
    radius_scale: float = 1.0

    @property
    def name(self) -> str:
        return "bayes_scan" if self.rotation_deg_per_step or self.radius_scale != 1.0 else "bayes_powers"

    def feature_names(self, n_uavs: int, dims: int) -> list[str]:
        return feature_names(n_uavs, dims)

    def make_controller(self, env: BatchedDepointEnv, residual_std_deg=None, seed: int = 0):
        return RecordingBayesController(env, self.params, residual_std_deg, seed, self.rotation_deg_per_step,
                                        self.radius_scale)

    def record(self) -> dict:
        out = {"name": self.name, "params": dict(self.params)}
        if self.rotation_deg_per_step:
            out["params"][ROTATION_KEY] = self.rotation_deg_per_step
        if self.radius_scale != 1.0:
            out["params"][RADIUS_KEY] = self.radius_scale
        return out


def base_tracker(name: str, tracker_params: str | Path | None = None, scenario_name: str | None = None):
    """The base of ``--base-tracker name`` (None for the Kalman tracker); its parameters from a tracker
    parameter file (keyed by scenario, ``evaluation.tracker_baselines``) where given, else the defaults."""
    if name not in BASE_TRACKERS:
        raise UserInputError(f"--base-tracker {name!r}: allowed {', '.join(BASE_TRACKERS)}")
    if name == "kalman":
        return None
    if tracker_params is None:
        return BayesBase() if name == "bayes_powers" else BayesBase(rotation_deg_per_step=ISSUE_ROTATION_DEG_PER_STEP)
    try:
        record = json.loads(Path(tracker_params).read_text())
        return _from_params(dict(record[scenario_name]["trackers"][name]["params"]))
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise UserInputError(f"--base-params {tracker_params}: no {name} parameters for scenario "
                             f"{scenario_name!r} ({exc!r})") from exc


def _from_params(params: dict) -> BayesBase:
    filter_params, rotation, radius = split_scan_params(params)
    return BayesBase(filter_params, rotation, radius)


def base_of(meta: dict):
    """The base tracker a saved filter was trained on (its filter.json's ``base_tracker``; none: Kalman)."""
    b = meta.get("base_tracker") or {"name": "kalman"}
    if b.get("name") == "kalman":
        return None
    if b.get("name") not in BASE_TRACKERS:
        raise UserInputError(f"filter.json: base_tracker {b.get('name')!r}; allowed {', '.join(BASE_TRACKERS)}")
    return _from_params(dict(b.get("params") or DEFAULT_BAYES_PARAMS))


__all__ = ["BASE_TRACKERS", "BayesBase", "EXPLORATION_RESIDUAL_DEG", "RecordingBayesController", "base_of",
           "base_tracker", "feature_names"]
