"""The de-pointing measurement environment, stepping E copies in lockstep as arrays.

One step:
1. each UAV moves by its action (in [-1, 1] per axis): ``action.mode: step`` moves it by ``action *
   max_step_deg``; ``offset`` heads for ``latest estimate + action * offset_range_deg`` (plus the
   CRB-optimal formation's offsets from the beam with ``action.base: crb``, scaled by
   ``action.base_radius_scale`` and turned by ``action.base_rotation_deg_per_step`` per step; the residuals
   made mean-free, so the formation stays built around the measurement), at most ``max_step_deg`` per
   axis; perfect control, clipped to the test area;
2. the AUT beam de-pointing advances by its random-acceleration motion;
3. every probe measures the received power (dB) from its (possibly mis-known) position;
4. the pattern matcher turns powers and positions into the measured de-pointing, using the previous
   estimate as the prior of its main-lobe search window; with ``observation.include_kalman`` a tracker
   takes the step (``observation.tracker``: the Kalman filter on the match, or the particle filter on the
   raw powers);
5. the shared reward, paper eq. (5)-(7): 0 before step ``start_step``, then -|error| - penalty * M, with M
   the number of UAV pairs closer than ``collision_distance_deg``.

Steps are numbered 0 .. length-1 within an episode; episodes end by truncation after ``length`` steps.
All copies reset together, so a batch never mixes episode phases.

Randomness is per episode and per purpose (``EpisodeStreams``): each env's episode seed gives separate
streams for the UAV starts, the de-pointing motion, the probe noise, the position error and the level
error.  So an episode seed fixes the de-pointing trajectory and every noise draw whatever the controller
does, where it starts and how many envs share the batch: every controller and estimator evaluated on the
same seeds meets the same episodes (paired comparisons).
"""

from __future__ import annotations

import numpy as np

from ..physics.kalman import DepointingKalmanFilter
from ..physics.trackers import MatchTracker, PowersTracker
from ..physics.trackers.registry import build_tracker
from .beyond import BeyondRuntime
from .config import ScenarioConfig, load_scenario
from .layout import ObsLayout, obs_layout
from .scenario import Scenario, build_scenario, crb_formation_deg
from .seeds import TRAINING

__all__ = ["BatchedDepointEnv", "EpisodeStreams", "ObsLayout", "obs_layout", "pair_collisions"]

#: stream indices of an episode seed (the spawn key of its SeedSequence): fixed, so a stream's draws never
#: depend on which other streams a scenario uses
STREAMS = {"starts": 0, "motion": 1, "noise": 2, "position": 3, "level": 4,
           # issue 10 (env/beyond.py): wind gusts and vehicle-driven de-pointing
           "gust": 5, "vehicle": 6}
#: bound of every observation value (degrees, dB): the observation spaces' Box(-OBS_LIMIT, OBS_LIMIT)
OBS_LIMIT = 1e4
#: pre-drawn values per refill: a refill is one generator call per env and stream, a step none
_CHUNK_VALUES = 4_000_000


class EpisodeStreams:
    """Random draws of E episodes, one generator per (episode seed, purpose), pre-drawn in chunks of steps.

    Per-step draws come from arrays filled once every ``chunk`` steps (one call per env and stream), so
    the step itself has no Python loop over envs.
    """

    def __init__(self, episode_seeds: np.ndarray, n_uavs: int, dims: int, normals_per_probe: int, length: int):
        self.seeds = np.asarray(episode_seeds, dtype=np.int64)
        self.n, self.d, self.k = n_uavs, dims, normals_per_probe
        e = self.seeds.size
        per_step = e * (dims + n_uavs * (normals_per_probe + dims))
        self.chunk = int(np.clip(_CHUNK_VALUES // max(per_step, 1), 16, max(16, length)))
        self._gens = [{name: np.random.default_rng(np.random.SeedSequence(int(s), spawn_key=(key,)))
                       for name, key in STREAMS.items()} for s in self.seeds]
        self._t = 0

    def _each(self, stream: str, draw) -> np.ndarray:
        return np.stack([draw(g[stream]) for g in self._gens])

    def draw(self, stream: str, draw) -> np.ndarray:
        """``draw(generator)`` for every env's generator of ``stream``, stacked (E, ...)."""
        return self._each(stream, draw)

    def starts(self, area_halfwidth_deg: float) -> np.ndarray:
        """Uniform UAV starts (E, N, d), degrees."""
        return self._each("starts", lambda g: g.uniform(-area_halfwidth_deg, area_halfwidth_deg, (self.n, self.d)))

    def motion_initial(self) -> np.ndarray:
        return self._each("motion", lambda g: g.standard_normal((self.d, 2)))

    def level(self) -> np.ndarray:
        """One standard normal per episode (E, 1): the calibrated level's error."""
        return self._each("level", lambda g: g.standard_normal(1))

    def next_step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(motion innovations (E, d), noise normals (E, N, K), position normals (E, N, d)) of the next step."""
        i = self._t % self.chunk
        if i == 0:
            c = self.chunk
            self._motion = self._each("motion", lambda g: g.standard_normal((c, self.d)))
            self._noise = self._each("noise", lambda g: g.standard_normal((c, self.n, self.k)))
            self._position = self._each("position", lambda g: g.standard_normal((c, self.n, self.d)))
        self._t += 1
        return self._motion[:, i], self._noise[:, i], self._position[:, i]


def pair_collisions(positions_deg: np.ndarray, distance_deg: float) -> np.ndarray:
    """Number of UAV pairs closer than ``distance_deg`` (Euclidean, all axes); positions (E, N, d)."""
    diff = positions_deg[:, :, None, :] - positions_deg[:, None, :, :]
    dist = np.sqrt(np.einsum("eijd,eijd->eij", diff, diff))
    n = positions_deg.shape[1]
    iu = np.triu_indices(n, 1)
    return (dist[:, iu[0], iu[1]] < distance_deg).sum(axis=1)


def rotated(offsets_deg: np.ndarray, angle_deg: float) -> np.ndarray:
    """The formation offsets (N, 2), degrees, rotated by ``angle_deg`` about the origin (the base formation's
    turn, and ``evaluation.bayes_scan``'s)."""
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return offsets_deg @ np.array([[c, s], [-s, c]])


def observation_tracker(cfg: ScenarioConfig, scenario: Scenario, num_envs: int) -> MatchTracker | None:
    """The tracker of the observation's ``include_kalman`` columns and of ``action.anchor: kalman``: the
    Kalman filter on the match, or (``observation.tracker: bayes_powers``) the particle filter on the raw
    powers, with particle seed 0 as the ``bayes_powers`` / ``bayes_scan`` baselines (the same filter on
    the same episodes, batched alike, gives the same estimates); None without ``include_kalman``."""
    obs = cfg.observation
    if not obs.include_kalman:
        return None
    if obs.tracker == "kalman":
        return MatchTracker(DepointingKalmanFilter(scenario.motion, num_envs), scenario.noise, scenario.matcher)
    particles = build_tracker("bayes_powers", scenario.motion, num_envs, obs.bayes_powers.model_dump(),
                              scenario.noise, scenario.matcher.known_offset, seed=0)
    return PowersTracker(particles, scenario.noise, scenario.matcher)


class BatchedDepointEnv:
    """E de-pointing environments as arrays; see the module docstring for the dynamics."""

    def __init__(self, cfg: ScenarioConfig | dict | str, num_envs: int = 1, seed: int | None = None):
        self.cfg = cfg if isinstance(cfg, ScenarioConfig) else load_scenario(cfg)
        self.scenario: Scenario = build_scenario(self.cfg)
        self.num_envs = int(num_envs)
        self.layout = obs_layout(self.cfg)
        self.n_uavs, self.dims = self.layout.n_uavs, self.layout.dims
        self.obs_shape = (self.layout.history, self.layout.width)
        self.episode_length = self.cfg.episode.length
        # training envs draw their episode seeds from here (the training range); evaluation passes its own
        self._episode_seed_rng = np.random.default_rng(seed)
        self._t = 0
        self._needs_reset = True
        self._level_error_db: np.ndarray | float = 0.0
        # offsets of the base formation from the beam it is built around (offset mode), and their mean: the
        # formation centre minus the beam (0 for the symmetric formations of an unknown level; a calibrated
        # level makes off-centre ones optimal, e.g. 2 probes at right angles around the beam in 2D)
        # (with step actions and a calibrated level, the classical controllers fly that formation: the
        # window is centred on the beam it is built around as well)

        self._kalman = observation_tracker(self.cfg, self.scenario, self.num_envs)
        self._base_offsets = np.zeros((self.n_uavs, self.dims))
        self._base_centre = np.zeros(self.dims)
        self._base_rotation_deg = 0.0
        if self.cfg.is_residual():  # action.base crb, the only base formation
            self._base_offsets = crb_formation_deg(self.cfg, prior_rms_deg=0.0)
            self._base_centre = self._base_offsets.mean(axis=0)
            # a wider or turning base (a conical scan, evaluation/bayes_scan.py) about the same centre (at scale 1
            # the offsets are kept as computed, bit for bit)
            if self.cfg.action.base_radius_scale != 1.0:
                self._base_offsets = (self._base_centre + self.cfg.action.base_radius_scale
                                      * (self._base_offsets - self._base_centre))
            self._base_rotation_deg = self.cfg.action.base_rotation_deg_per_step
        elif self.cfg.estimator.gain_offset == "calibrated":
            self._base_centre = crb_formation_deg(self.cfg, prior_rms_deg=0.0).mean(axis=0)
        # issue 10 (env/beyond.py): a moving commanded direction, real UAVs, vehicle motion; None in the paper's
        self._beyond = None
        self._collision_deg = self.cfg.geometry.collision_distance_deg
        self._position_error_deg = self.cfg.noise.position_error_deg
        #: the AUT pattern of the current step (a steered array's current steering; else the scenario's)
        self.pattern = self.scenario.pattern
        if self.scenario.beyond is not None:
            self._beyond = BeyondRuntime(self)
            self._collision_deg = self._beyond.collision_distance_deg
            self._position_error_deg = self._beyond.position_error_deg

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, positions_deg: np.ndarray | None = None,
              episode_seeds: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes; returns observation blocks (E, H, F) float32.

        ``episode_seeds`` (E,) fixes each env's episode (see ``rllib_depoint.evaluation.seeds`` for the
        validation and test ranges); without it the episode seeds are drawn from the training range by a
        generator that ``seed`` (re)seeds, as gymnasium's ``reset(seed=...)`` does.
        ``positions_deg`` (N, d) or (E, N, d) places the UAVs (e.g. a static formation); by default they
        start uniformly at random in the test area, as in the paper.
        """
        if seed is not None:
            self._episode_seed_rng = np.random.default_rng(seed)
        e, n, d = self.num_envs, self.n_uavs, self.dims
        if episode_seeds is None:
            episode_seeds = self._episode_seed_rng.integers(TRAINING.start, TRAINING.stop, size=e)
        episode_seeds = np.asarray(episode_seeds, dtype=np.int64).reshape(-1)
        if episode_seeds.size != e:
            raise ValueError(f"reset: {episode_seeds.size} episode seeds for {e} envs")
        self.episode_seeds = episode_seeds
        self._streams = EpisodeStreams(episode_seeds, n, d, self.scenario.noise.normals_per_measurement,
                                       self.episode_length)
        area = self.cfg.geometry.area_halfwidth_deg
        starts = self._streams.starts(area)
        if positions_deg is None:
            self.positions = starts
        else:
            self.positions = np.clip(np.broadcast_to(np.asarray(positions_deg, float), (e, n, d)), -area, area).copy()
        self.motion_state = self.scenario.motion.initial_state_from_normals(self._streams.motion_initial())
        if self._beyond is not None:
            self._beyond.reset(self._streams)
            self._beyond_boundary()
        est = self.cfg.estimator
        # the received level differs from the calibrated one by a fixed error per episode (with an
        # unknown level the matcher removes any offset)
        self._level_error_db = (est.calibration_error_db * self._streams.level()
                                if est.gain_offset == "calibrated" else 0.0)
        self._t = 0
        self._needs_reset = False
        powers = self._measure(self._streams.next_step())
        self.estimate = None  # no earlier estimate: a "previous" prior starts from the formation centre
        self.estimate = self._matcher().estimate(self.positions, powers, self._prior())
        if self._kalman is not None:
            self._kalman.reset(e)
            self._formed = np.zeros(e, bool)  # (the powers tracker's form-up latch: _formed_up)
            self._filter_match(powers)
        row = self._row(powers)
        self._history = np.repeat(row[:, None, :], self.layout.history, axis=1)
        self.last_info = self._info(powers, np.zeros(e), np.zeros(e, dtype=np.int64))
        return self._history.copy()

    def step(self, actions: np.ndarray):
        """Advance one step; actions (E, N, d) in [-1, 1].  Returns obs, reward, truncated, info."""
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode is truncated)")
        g = self.cfg.geometry
        a = np.asarray(actions, float).reshape(self.num_envs, self.n_uavs, self.dims)
        # a NaN action (an actor fed a bad observation) is no move, not a NaN position for the episode's rest
        a = np.clip(np.nan_to_num(a, nan=0.0), -1.0, 1.0)
        move = self._commanded_move(a)
        moved = self.positions + move if self._beyond is None else self._beyond.move(self.positions, move)
        self.positions = np.clip(moved, -g.area_halfwidth_deg, g.area_halfwidth_deg)
        draws = self._streams.next_step()
        self.motion_state = self.scenario.motion.step_with_normals(self.motion_state, draws[0])
        if self._beyond is not None:
            self._beyond_boundary()
        powers = self._measure(draws)
        self.estimate = self._matcher().estimate(self.positions, powers, self._prior())
        if self._kalman is not None:
            self._filter_match(powers)
        error = self.error_deg
        collisions = pair_collisions(self.positions, self._collision_deg)
        r = self.cfg.reward
        active = self._t >= r.start_step
        reward = np.where(active, -error - r.collision_penalty * collisions, 0.0)
        self._history = np.concatenate([self._history[:, 1:], self._row(powers)[:, None, :]], axis=1)
        info = self._info(powers, error, collisions)
        self._t += 1
        truncated = np.full(self.num_envs, self._t >= self.episode_length)
        if truncated[0]:
            self._needs_reset = True
        self.last_info = info
        return self._history.copy(), reward, truncated, info

    def base_formation_deg(self, k: int) -> np.ndarray:
        """The base formation's offsets (N, d), degrees, from the beam it is built around, for the
        measurement at step ``k`` (turned by ``k`` x ``action.base_rotation_deg_per_step`` about its
        centre; zeros without ``action.base``)."""
        if self._base_rotation_deg == 0:
            return self._base_offsets
        return self._base_centre + rotated(self._base_offsets - self._base_centre, k * self._base_rotation_deg)

    # ------------------------------------------------------------ internals
    def _commanded_move(self, a: np.ndarray) -> np.ndarray:
        """The move (E, N, d), degrees, that actions ``a`` (E, N, d, in [-1, 1]) command before the physics
        (real UAVs, the test area) has its say."""
        g = self.cfg.geometry
        if self.cfg.action.mode != "offset":
            return a * g.max_step_deg
        # the actor shapes the formation; its centre stays on the measurement (a free centre lets the
        # matcher's window, centred on the formation, drag the estimate along: runaway)
        res = a * self.cfg.action.offset_range_deg
        anchor = self._kalman.prior_angle_deg if self.cfg.action.anchor == "kalman" else self.estimate
        target = (anchor[:, None, :] + self.base_formation_deg(self._t + 1) + res
                  - res.mean(axis=1, keepdims=True))
        return np.clip(target - self.positions, -g.max_step_deg, g.max_step_deg)

    @property
    def depointing_deg(self) -> np.ndarray:
        return self.motion_state[..., 0]

    @property
    def error_deg(self) -> np.ndarray:
        diff = self.estimate - self.depointing_deg
        return np.sqrt(np.einsum("ed,ed->e", diff, diff))

    @property
    def step_index(self) -> int:
        """Index of the next step within the episode (0 right after reset)."""
        return self._t

    def _prior(self) -> np.ndarray:
        """Centre (E, d) of the matcher's search window (``estimator.prior``)."""
        est = self.cfg.estimator
        if est.prior == "nominal":  # the AUT's commanded direction: de-pointing is small by definition
            return np.zeros((self.num_envs, self.dims))
        if est.prior == "previous" and self.estimate is not None:
            centre = self.estimate
        else:  # the beam the formation is built around
            centre = self.positions.mean(axis=1) - self._base_centre
        if est.prior_limit_deg is not None:
            centre = np.clip(centre, -est.prior_limit_deg, est.prior_limit_deg)
        return centre

    def _measure(self, draws: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
        """Powers (E, N) in dB from this step's noise and position-error normals."""
        sc = self.scenario
        _, noise, position = draws
        sigma = self._position_error_deg
        where = self.positions
        if sigma > 0:  # the probe is not exactly where the UAV believes it is
            where = where + sigma * position
        gain = self.pattern.gain_db(where, self.depointing_deg[:, None, :])
        return sc.noise.measure_db_from_normals(gain, noise) + self._level_error_db

    def _beyond_boundary(self) -> None:
        """After reset or a move: the vehicle-driven de-pointing and the pattern of the new step."""
        state = self._beyond.motion_state()
        if state is not None:
            self.motion_state = state
        self.pattern = self._beyond.pattern()

    def _matcher(self):
        """The pattern matcher of the current step (a steered array's searches its current steering)."""
        return self.scenario.matcher if self._beyond is None else self._beyond.matcher()

    def _evaluation_angle_deg(self) -> np.ndarray:
        """The ESA's evaluation angle (d,), degrees, of the current step: its steering."""
        current = None if self._beyond is None else self._beyond.evaluation_angle_deg()
        return self.scenario.evaluation_angle_deg if current is None else current

    def _filter_match(self, powers: np.ndarray) -> None:
        """The tracker takes this step: the Kalman filter the match, weighted by its CRB at the formation that
        made it; the particle filter the powers (``observation.tracker``), once the formation has formed up."""
        if isinstance(self._kalman, PowersTracker):
            self._kalman.take(self.estimate, self.positions, self.pattern, powers, self._formed_up())
        else:
            self._kalman.take(self.estimate, self.positions, self.pattern, powers)

    def _formed_up(self) -> np.ndarray:
        """(E,) bool: whether each env's probes have formed up about the tracker's prediction (every probe
        within the base formation's commanded radius plus one step of it), latched for the episode.

        Why the particle filter waits for it: from the paper's random starts the probes cross the sidelobes
        on their way in, where the powers are nearly flat in the de-pointing and their likelihood ripples; the
        4000 particles collapse onto a wrong ripple and follow it (8 of 30 validation episodes lost lock,
        1.97 deg mean, against 0.085 on the others; docs/results/policy_bayes_tracker.md).  A test engineer
        forms up, then measures: until then the filter only predicts."""
        radius = float(np.max(np.linalg.norm(self._base_offsets - self._base_centre, axis=-1), initial=0.0))
        reach = radius + self.cfg.geometry.max_step_deg * np.sqrt(self.dims)
        rel = self.positions - (self._kalman.prior_angle_deg + self._base_centre)[:, None, :]
        self._formed |= np.all(np.linalg.norm(rel, axis=-1) <= reach, axis=1)
        return self._formed

    @property
    def tracker_kind(self) -> str | None:
        """The env's own tracker (``observation.tracker``: kalman or bayes_powers); None without
        ``observation.include_kalman``."""
        return None if self._kalman is None else self.cfg.observation.tracker

    @property
    def kalman_deg(self) -> np.ndarray | None:
        """The tracker's filtered de-pointing (E, d), degrees (``observation.include_kalman``; the Kalman
        filter's, or ``observation.tracker``'s)."""
        return None if self._kalman is None else self._kalman.angle_deg

    def _row(self, powers: np.ndarray) -> np.ndarray:
        parts = [self.positions.reshape(self.num_envs, -1), powers]
        if self.layout.eval_angle is not None:
            parts.append(np.broadcast_to(self._evaluation_angle_deg(), (self.num_envs, self.dims)))
        if self.layout.estimate is not None:
            parts.append(self.estimate)
        if self._kalman is not None:
            parts += [self._kalman.angle_deg, np.sqrt(self._kalman.angle_var_deg2)]
        # within the observation space's bounds: a value beyond float32 would otherwise become inf
        return np.clip(np.concatenate(parts, axis=1), -OBS_LIMIT, OBS_LIMIT).astype(np.float32)

    def _info(self, powers, error, collisions) -> dict[str, np.ndarray]:
        return {
            "depointing_deg": self.depointing_deg.copy(),
            "estimate_deg": self.estimate.copy(),
            "error_deg": np.asarray(error, float),
            "collisions": np.asarray(collisions, np.int64),
            "step": np.full(self.num_envs, self._t, dtype=np.int64),
            "positions_deg": self.positions.copy(),
            "powers_db": powers.copy(),
        }
