"""Training data of the learned filter: episodes flown in the Kalman controller's formation, per step the
filter's inputs and the true de-pointing (degrees).

The formation is the Kalman controller's (the CRB formation on the tracker's prediction), so a filter
trained here is scored where only the estimator differs.  For diversity the training episodes add

* the exploration residual the RL policy trains with: TD3's N(0, 0.1) on offsets of ``offset_range_deg``
  (0.5 deg in the project setting) is 0.05 deg per UAV; each episode draws its own residual std uniformly
  in [0, 2 x 0.05] deg (0 included: the evaluation's noise-free formation), made mean-free over the UAVs
  as the env's offset actions are, so the formation stays centred on the prediction;
* random starts (the paper's uniform UAV starts) in ``random_start_fraction`` of the batches.

Inputs per step (``FEATURES``; all relative to the tracker, so one filter works wherever the beam is):
the innovation (match minus the tracker's prediction) and the match's CRB std (how much the match is
worth); the tracker's prior std, its posterior correction and std and its posterior angle (where the
window clip and the vehicle's regime show); the UAV positions relative to the prediction (the geometry
that made the match); the probe powers in dB minus their mean (an unknown level removes the mean; the
shape carries what the match's single number throws away); the step's phase min(t, 50) / 50 (the
tracker's start-up transient).  Target: true de-pointing minus the tracker's posterior (the residual).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.config import ScenarioConfig, with_step_actions
from ..errors import UserInputError
from ..evaluation import seeds
from ..evaluation.controllers import KalmanController

#: std (degrees) of the policy's exploration residual per UAV: TD3's 0.1 x the project's 0.5 deg offsets
EXPLORATION_RESIDUAL_DEG = 0.05
#: steps over which the phase feature ramps (the reward's start step in every shipped scenario)
PHASE_STEPS = 50


def feature_names(n_uavs: int, dims: int) -> list[str]:
    axes = [f"a{k}" for k in range(dims)]
    names = []
    for group in ("innovation", "match_std", "prior_std", "correction", "posterior_std", "posterior"):
        names += [f"{group}_{a}" for a in axes]
    names += [f"uav{i}_rel_{a}" for i in range(n_uavs) for a in axes]
    names += [f"power{i}_db_minus_mean" for i in range(n_uavs)]
    return names + ["phase"]


def filter_scenario(cfg: ScenarioConfig) -> ScenarioConfig:
    """The scenario the filter flies: the same physics with the Kalman controller's step actions."""
    return with_step_actions(cfg)


class Recording:
    """What a recording controller shares, whatever its base tracker: the rows it records (features, truth,
    the tracker's posterior), cleared at reset, and the exploration residual ``residual_std_deg`` (E,) on
    its formation, mean-free over the UAVs.  Mixed in before the controller class; call
    ``_start_recording`` from ``__init__``."""

    def _start_recording(self, residual_std_deg: np.ndarray | None, seed: int) -> None:
        self.residual_std_deg = residual_std_deg
        self._rng = np.random.default_rng(seed)
        self.rows: list[np.ndarray] = []
        self.truth: list[np.ndarray] = []
        self.tracker_deg: list[np.ndarray] = []

    def reset(self, env):
        self.rows, self.truth, self.tracker_deg = [], [], []
        super().reset(env)

    def act(self, obs, env):
        a = super().act(obs, env)
        if self.residual_std_deg is None:
            return a
        res = self._rng.standard_normal(env.positions.shape) * self.residual_std_deg[:, None, None]
        res -= res.mean(axis=1, keepdims=True)  # mean-free: the formation stays on the prediction
        return np.clip(a + res / env.cfg.geometry.max_step_deg, -1.0, 1.0)


class RecordingKalmanController(Recording, KalmanController):
    """The Kalman controller that records, at every match it takes, the learned filter's inputs, the
    tracker's posterior and the truth; ``residual_std_deg`` (E,) adds the exploration residual."""

    def __init__(self, env: BatchedDepointEnv, residual_std_deg: np.ndarray | None = None, seed: int = 0):
        super().__init__(env)
        self._start_recording(residual_std_deg, seed)

    def _take(self, info: dict, env: BatchedDepointEnv) -> None:
        f = self.filter
        prior, prior_var = f.prior_angle_deg.copy(), f.prior_angle_var_deg2.copy()
        var = self._feed.variance_deg2(info["positions_deg"], env.pattern)
        match = info["estimate_deg"]
        f.update(match, var)  # what MatchTracker.take does, with the variance kept for the features
        post, post_var = f.angle_deg, f.angle_var_deg2
        powers = info["powers_db"]
        rel = (info["positions_deg"] - prior[:, None, :]).reshape(env.num_envs, -1)
        phase = np.full((env.num_envs, 1), min(len(self.rows), PHASE_STEPS) / PHASE_STEPS)
        self.rows.append(np.concatenate([match - prior, np.sqrt(var), np.sqrt(prior_var), post - prior,
                                         np.sqrt(post_var), post, rel, powers - powers.mean(axis=1, keepdims=True),
                                         phase], axis=1).astype(np.float32))
        self.truth.append(info["depointing_deg"].astype(np.float32))
        self.tracker_deg.append(post.astype(np.float32))

def collect(cfg: ScenarioConfig, split: str, n_episodes: int, offset: int = 0, explore: bool = False,
            random_start_fraction: float = 0.0, num_envs: int = 250, seed: int = 0,
            progress=None, make_controller=None) -> dict[str, np.ndarray]:
    """Episodes ``offset ..`` of ``split`` in the Kalman controller's formation (``explore``: the residual and
    random starts above).  Returns float32 arrays: ``features`` (n, T, F), ``truth_deg`` and ``tracker_deg``
    (n, T, d), T = episode length + 1 (the reset's match first), plus ``episode_seeds`` (n,).
    ``make_controller(env, residual_std_deg, seed)``: another base tracker's recording controller
    (``bayes_base.BayesBase.make_controller``; default the Kalman controller's)."""
    cfg = filter_scenario(cfg)
    env = BatchedDepointEnv(cfg, num_envs=min(int(num_envs), int(n_episodes)))
    rng = np.random.default_rng(seed)
    all_seeds = seeds.split(split).seeds(n_episodes, offset)
    out: dict[str, list] = {"features": [], "truth_deg": [], "tracker_deg": []}
    for b in range(0, n_episodes, env.num_envs):
        batch = all_seeds[b:b + env.num_envs]
        batch = np.concatenate([batch, np.full(env.num_envs - batch.size, batch[-1])])  # pad the last batch
        std = rng.uniform(0.0, 2 * EXPLORATION_RESIDUAL_DEG, env.num_envs) if explore else None
        ctl = (make_controller or RecordingKalmanController)(env, std, seed=int(rng.integers(2**31)))
        random_start = explore and rng.random() < random_start_fraction
        obs = env.reset(episode_seeds=batch, positions_deg=None if random_start else ctl.initial_positions_deg(env))
        ctl.reset(env)
        for _ in range(env.episode_length):
            obs, _, truncated, _ = env.step(ctl.act(obs, env))
            ctl.estimate_deg(obs)  # takes this step's match (and records it)
            if truncated[0]:
                break
        keep = slice(0, min(env.num_envs, n_episodes - b))
        out["features"].append(np.stack(ctl.rows, 1)[keep])
        out["truth_deg"].append(np.stack(ctl.truth, 1)[keep])
        out["tracker_deg"].append(np.stack(ctl.tracker_deg, 1)[keep])
        if progress is not None:
            progress(b + env.num_envs, n_episodes)
    data = {k: np.concatenate(v) for k, v in out.items()}
    data["episode_seeds"] = all_seeds
    return data


def save_npz(path: Path, data: dict[str, np.ndarray]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **data)
    tmp.replace(path)


def load_npz(path: Path, n_features: int) -> dict[str, np.ndarray]:
    """A cached data set; raises UserInputError naming the file if it is not one of ``n_features``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise UserInputError(f"{path}: not a learned-filter data file ({exc})") from exc
    f = data.get("features")
    if f is None or f.ndim != 3 or f.shape[-1] != n_features or "truth_deg" not in data:
        raise UserInputError(f"{path}: features of shape {None if f is None else f.shape}, expected "
                             f"(episodes, steps, {n_features})")
    return data


def cached(path: Path, make, n_features: int) -> dict[str, np.ndarray]:
    """``path``'s data if it is there, else ``make()`` written there (the cache of a scenario's data)."""
    if path.is_file():
        return load_npz(path, n_features)
    data = make()
    save_npz(path, data)
    return data
