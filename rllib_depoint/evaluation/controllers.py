"""Non-learning controllers: what a test engineer runs before (and beside) RL.

A controller maps the env's state to actions (E, N, d) in [-1, 1]; ``initial_positions_deg`` says where the
UAVs are placed at reset (None: at random, as for RL policies).
"""

from __future__ import annotations

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.scenario import crb_formation_deg


def crb_optimal_formation(env: BatchedDepointEnv, prior_rms_deg: float | None = None) -> np.ndarray:
    """CRB-optimal formation (N, d), degrees, with the CRB averaged over de-pointings of RMS
    ``prior_rms_deg`` (default: the scenario's motion RMS; 0: the beam exactly at the formation centre)."""
    return crb_formation_deg(env.cfg, prior_rms_deg)


class StaticController:
    """Sensors fixed at the CRB-optimal formation around the nominal direction (the paper's static rows)."""

    name = "static"

    def __init__(self, env: BatchedDepointEnv):
        self.formation = crb_optimal_formation(env)

    def initial_positions_deg(self, env: BatchedDepointEnv) -> np.ndarray:
        return self.formation

    def reset(self, env: BatchedDepointEnv) -> None:
        pass

    def act(self, obs: np.ndarray, env: BatchedDepointEnv) -> np.ndarray:
        return np.zeros((env.num_envs, env.n_uavs, env.dims))


class RandomController:
    """UAVs that move at random (uniform actions): the floor a learning test must beat."""

    name = "random"

    def __init__(self, env: BatchedDepointEnv, seed: int = 0):
        self._rng = np.random.default_rng(seed)

    def initial_positions_deg(self, env):
        return None

    def reset(self, env):
        pass

    def act(self, obs, env):
        return self._rng.uniform(-1.0, 1.0, size=(env.num_envs, env.n_uavs, env.dims))


class FollowController:
    """Keep the CRB-optimal formation on the latest de-pointing estimate (centred on it for an unknown
    reference level; at its off-centre offsets from the beam for a calibrated one).

    The pattern-match estimate is smoothed by an alpha-beta filter (the steady-state Kalman filter of a
    constant-velocity model, which is what the random-acceleration motion looks like over a few steps);
    the UAVs head for ``filtered estimate + offsets`` no faster than their step limit.  This is what a test
    engineer would try before RL.
    """

    name = "follow"

    def __init__(self, env: BatchedDepointEnv, alpha: float = 0.3, beta: float = 0.02):
        # the formation's offsets from the beam (no motion prior: the formation moves with the beam)
        self.offsets = crb_optimal_formation(env, prior_rms_deg=0.0)
        if env.cfg.estimator.gain_offset == "unknown":  # symmetric up to the optimiser's tolerance
            self.offsets -= self.offsets.mean(axis=0)
        self.alpha, self.beta = alpha, beta

    def initial_positions_deg(self, env):
        return self.offsets

    def reset(self, env):
        self.angle = env.last_info["estimate_deg"].copy()
        self.rate = np.zeros_like(self.angle)  # degrees per step

    def act(self, obs, env):
        z = env.last_info["estimate_deg"]
        pred = self.angle + self.rate
        resid = z - pred
        self.angle = pred + self.alpha * resid
        self.rate = self.rate + self.beta * resid
        # aim where the beam will be after this step
        target = (self.angle + self.rate)[:, None, :] + self.offsets[None]
        return np.clip((target - env.positions) / env.cfg.geometry.max_step_deg, -1.0, 1.0)


class ZeroResidualController:
    """Offset actions of zero: with ``action.base: crb`` the CRB-optimal centred formation on the latest
    measurement, from a random start like a policy's.  What a residual policy adds is its gain over this."""

    name = "formation"

    def initial_positions_deg(self, env):
        return None

    def reset(self, env):
        pass

    def act(self, obs, env):
        return np.zeros((env.num_envs, env.n_uavs, env.dims))
