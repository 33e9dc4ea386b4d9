"""The GRU's warm start (``estimator.warm_start``, issue 20): supervised data from simulated episodes flown
by the Kalman controller, before the RL begins.

Why: in the paper's setting (step actions, the GRU on raw positions and powers) the GRU learns only from the
policy's own episodes, and early on the policy flies the UAVs anywhere: the GRU chases a moving target and
the policy cannot centre on an estimate that is 0.6-1 deg off (2D 3 UAVs: held-out GRU 0.58 deg after 132k
env steps).  The same GRU, trained by supervised learning on 200 episodes of the Kalman controller's
formation from the paper's random starts with Gaussian action noise, measured 100 validation episodes of that
formation at 0.040 deg after 4 minutes, against 0.071 deg for the per-step match (docs/results/paper_setting.md).
The simulator is free to sample, so the GRU is given data of the formations a good policy flies before the
policy has learned to fly them; the RL then trains the GRU on (and gates it against) its own episodes as before.

The episodes are training-seed episodes (``env.seeds.TRAINING``), the UAVs start at random in the test area
(the paper's protocol) and every episode draws its action-noise std uniformly in [0, ``action_noise``]
(action units), so the data covers acquisition, a held formation and formations perturbed as TD3's
exploration perturbs them.
"""

from __future__ import annotations

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.config import ScenarioConfig
from ..env.seeds import TRAINING
from ..errors import ConfigError
from ..evaluation.controllers import KalmanController
from .rl_modules import DEP, DEP_NEXT, NEXT_OBS

#: envs flown together (one batched env); the rows do not depend on it
WARM_START_ENVS = 100
#: where the warm start's episode seeds begin inside the training range, one block of seeds per training seed
#: (training seeds 20 apart share theirs; the RL's own episodes draw at random from the whole range: sharing a
#: seed with one of them is harmless)
WARM_START_SEED_OFFSET = 7_000_000
SEEDS_PER_TRAINING_SEED = 100_000


def check_warm_start_scenario(cfg: ScenarioConfig) -> None:
    """The Kalman controller commands displacements: the warm start needs step actions (``ConfigError``)."""
    if cfg.action.mode != "step":
        raise ConfigError(f"estimator.warm_start.episodes > 0 needs the scenario's action.mode 'step' (the paper's "
                         f"setting), got {cfg.action.mode!r}: in offset mode the GRU refines the Kalman tracker "
                         f"from its first step (set estimator.warm_start.episodes: 0)")


def warm_start_rows(cfg: ScenarioConfig, episodes: int, action_noise: float, seed: int = 0,
                    num_envs: int = WARM_START_ENVS) -> dict[str, np.ndarray]:
    """Rows for ``learner.train_estimator`` from ``episodes`` simulated episodes (module docstring): NEXT_OBS the
    observation block after each step (R, H, F) float32, DEP_NEXT the true de-pointing after it and DEP the one
    before it (R, d), degrees.  Deterministic in ``seed`` (episode seeds and action noise)."""
    check_warm_start_scenario(cfg)
    if episodes < 1:
        raise ValueError(f"warm start: episodes {episodes}, allowed >= 1")
    first = TRAINING.start + WARM_START_SEED_OFFSET + (int(seed) % 20) * SEEDS_PER_TRAINING_SEED
    if first + episodes > TRAINING.stop:
        raise ValueError(f"warm start: {episodes} episodes run past the training seed range")
    e = max(1, min(int(num_envs), int(episodes)))
    env = BatchedDepointEnv(cfg, num_envs=e)
    rng = np.random.default_rng([int(seed), 20_201])
    obs_rows, dep_rows, prev_rows = [], [], []
    for b in range(-(-int(episodes) // e)):
        seeds = first + b * e + np.arange(e)
        keep = seeds < first + episodes  # the last batch may be partly beyond the count: flown, not kept
        obs = env.reset(episode_seeds=seeds)
        controller = KalmanController(env)
        controller.reset(env)
        std = rng.uniform(0.0, action_noise, (e, 1, 1))
        before = env.last_info["depointing_deg"]
        for _ in range(env.episode_length):  # a loop over time: each step needs the previous one
            action = controller.act(obs, env) + std * rng.standard_normal((e, env.n_uavs, env.dims))
            obs, _, _, info = env.step(np.clip(action, -1.0, 1.0))
            obs_rows.append(obs[keep].astype(np.float32))
            dep_rows.append(info["depointing_deg"][keep])
            prev_rows.append(before[keep])
            before = info["depointing_deg"]
    return {NEXT_OBS: np.concatenate(obs_rows), DEP_NEXT: np.concatenate(dep_rows).astype(np.float32),
            DEP: np.concatenate(prev_rows).astype(np.float32)}
