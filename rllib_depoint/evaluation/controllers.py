"""Non-learning controllers: what a test engineer runs before (and beside) RL.

A controller maps the env's state to actions (E, N, d) in [-1, 1]; ``initial_positions_deg`` says where the
UAVs are placed at reset (None: at random, as for RL policies).
"""

from __future__ import annotations

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.beyond import collision_distance_deg
from ..env.scenario import Scenario, crb_formation_deg
from ..physics.crb import optimal_static_formation
from ..physics.kalman import GATE_PROBABILITY, DepointingKalmanFilter, match_variance_deg2
from ..physics.trackers import MatchTracker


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
        self.offsets = _centred_offsets(env)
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
    measurement, from a random start like a policy's (or from ``initial_positions_deg`` where the policy
    starts there too).  What a residual policy adds is its gain over this."""

    name = "formation"

    def __init__(self, initial_positions_deg=None):
        self._starts = initial_positions_deg

    def initial_positions_deg(self, env):
        return self._starts

    def reset(self, env):
        pass

    def act(self, obs, env):
        return np.zeros((env.num_envs, env.n_uavs, env.dims))


def _centred_offsets(env: BatchedDepointEnv) -> np.ndarray:
    """The CRB formation's offsets from the beam (N, d), degrees: centred for an unknown level, off-centre
    for a calibrated one (what FollowController and KalmanController fly)."""
    offsets = crb_optimal_formation(env, prior_rms_deg=0.0)
    if env.cfg.estimator.gain_offset == "unknown":  # symmetric up to the optimiser's tolerance
        offsets -= offsets.mean(axis=0)
    return offsets


def scenario_match_variance_deg2(scenario: Scenario, positions_deg, depointing_deg, pattern=None) -> np.ndarray:
    """Per-axis variance (..., d), deg^2, of the scenario's pattern match at a formation (..., N, d) and
    de-pointing (..., d): the one-step CRB (capped at the window) plus the grid's quantisation (``pattern``:
    the pattern of the current step where it changes, e.g. ``env.pattern`` of a steered array)."""
    return match_variance_deg2(scenario.pattern if pattern is None else pattern, scenario.noise, scenario.matcher,
                               positions_deg, depointing_deg)


class KalmanController:
    """The CRB formation on the Kalman filter's prediction of the de-pointing for the next step, and the
    filtered match as this controller's own measurement (``estimate_deg``).

    Each step's match is filtered with its variance from the CRB at the formation that made it and the
    de-pointing the filter predicted for it (``physics.kalman``).  Timing (``run_episodes``): ``act`` sees the
    match of the step just taken and places the formation for the next one, around where the filter
    predicts the beam will be; ``estimate_deg`` is asked after each step for that step's filtered estimate.
    The filter takes each new match exactly once, the first time either is called after the env has
    moved on (``env.step_index`` counts the matches), so calling both, or only one, is the same.
    Needs step actions (it commands displacements, like FollowController).
    """

    name = "kalman"
    own_measurement = ("filtered", "Kalman filter (its own)")

    def __init__(self, env: BatchedDepointEnv, gate_probability: float | None = GATE_PROBABILITY, tracker=None):
        """``tracker``: any tracker of ``physics.trackers`` for ``env.num_envs`` envs (default: the Kalman
        filter of the scenario's motion model), so that only the estimator differs between baselines."""
        if env.cfg.action.mode != "step":
            raise ValueError("KalmanController commands displacements: run it on an env with action.mode "
                             "'step' (config.with_step_actions)")
        self.offsets = _centred_offsets(env)
        if tracker is None:
            tracker = DepointingKalmanFilter(env.scenario.motion, env.num_envs, gate_probability)
        self.filter = tracker
        self._feed = MatchTracker(tracker, env.scenario.noise, env.scenario.matcher)
        self._env: BatchedDepointEnv | None = None
        self._seen = -1

    def initial_positions_deg(self, env):
        # around the prior mean (0) of the de-pointing, where the filter starts
        return self.offsets

    def reset(self, env):
        self._env = env
        self.filter.reset(env.num_envs)
        self._seen = -1
        self._take_match()  # the reset's match

    def _take_match(self) -> None:
        env = self._env
        if env is None:
            raise RuntimeError("KalmanController.reset(env) must be called before act / estimate_deg")
        if env.step_index == self._seen:
            return  # this match is in the filter already
        self._take(env.last_info, env)
        self._seen = env.step_index

    def _take(self, info: dict, env: BatchedDepointEnv) -> None:
        """This step's measurement into the tracker: the match with its CRB variance."""
        self._feed.take(info["estimate_deg"], info["positions_deg"], env.pattern)

    def act(self, obs, env):
        self._take_match()
        target = self.filter.prior_angle_deg[:, None, :] + self.offsets[None]
        return np.clip((target - env.positions) / env.cfg.geometry.max_step_deg, -1.0, 1.0)

    def estimate_deg(self, obs):
        """The filtered de-pointing (E, d), degrees, given every match up to the step just taken."""
        self._take_match()
        return self.filter.angle_deg.copy()


def kalman_filter_matches(scenario: Scenario | BatchedDepointEnv, matches_deg, positions_deg,
                          gate_probability: float | None = GATE_PROBABILITY) -> np.ndarray:
    """Post-hoc Kalman scoring of any controller's recorded episode: the same filter as KalmanController
    run over its per-step matches (T, E, d) and UAV positions (T, E, N, d), degrees, from the stationary
    prior.  Returns the filtered de-pointing (T, E, d), degrees.  (``run_episodes`` traces are (E, T, ...):
    swap the first two axes.)"""
    sc = scenario.scenario if isinstance(scenario, BatchedDepointEnv) else scenario
    kf = DepointingKalmanFilter(sc.motion, np.shape(matches_deg)[1], gate_probability)
    return MatchTracker(kf, sc.noise, sc.matcher).filter_sequence(matches_deg, positions_deg, sc.pattern)


class ScheduledKalmanController(KalmanController):
    """The Kalman controller with its formation scheduled on an ESA's steering (issue 10): the CRB formation
    is optimised for the pattern at ``n_schedule`` steerings spread over the track, and each step flies the
    one of the nearest steering (gain scheduling, what a test engineer would do for a scan whose beam
    broadens as 1 / cos(scan)).  Without a steered array it is the Kalman controller."""

    name = "kalman_scheduled"

    def __init__(self, env: BatchedDepointEnv, n_schedule: int = 9, gate_probability: float | None = GATE_PROBABILITY):
        super().__init__(env, gate_probability)
        beyond = env.scenario.beyond
        self._views = None if beyond is None else beyond.views
        if self._views is None:
            return

        cfg, sc = env.cfg, env.scenario
        self._at = np.unique(np.rint(np.linspace(0, len(self._views) - 1, n_schedule)).astype(int))
        self._formations = []
        for k in self._at:
            f = optimal_static_formation(self._views[k], sc.noise, cfg.geometry.n_uavs, prior_rms_deg=0.0,
                                         area_halfwidth_deg=cfg.geometry.area_halfwidth_deg,
                                         min_separation_deg=collision_distance_deg(cfg),
                                         known_offset=sc.matcher.known_offset)
            self._formations.append(f - f.mean(axis=0) if cfg.estimator.gain_offset == "unknown" else f)
        self.offsets = self._formations[0]

    def formation_at(self, k: int) -> np.ndarray:
        """The scheduled formation (N, d), degrees, for step boundary ``k``."""
        if self._views is None:
            return self.offsets
        return self._formations[int(np.argmin(np.abs(self._at - k)))]

    def initial_positions_deg(self, env):
        return self.formation_at(0)

    def act(self, obs, env):
        # the formation for the steering the UAVs will measure at after this step
        self.offsets = self.formation_at(env.step_index + 1)
        return super().act(obs, env)
