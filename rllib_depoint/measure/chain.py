"""The evaluation's measurement chain, step by step on recorded data: matcher, Kalman tracker, observation
rows, the policy's GRU with its gate, and the policy's next formation.

Nothing of the chain is reimplemented: ``ReplayEnv`` is the simulator (``BatchedDepointEnv``) with its
physics replaced by the recording -- its one measuring hook, ``_measure``, hands back the recorded powers
and puts the UAVs where the session says they were -- so the matcher's window, the tracker's update, the
observation block and everything the policy reads come from the very code ``depoint evaluate`` runs.  On
a session simulated with the policy, the estimates are therefore evaluate's (``tests/test_measure.py``).
Scenarios beyond the paper with a track or real UAVs keep per-step physical state that a recording does
not hold (the steering, the UAVs' velocities), and are refused; a vehicle's or ship's motion only draws the
true de-pointing, which a recording replaces by its powers, so those scenarios replay as the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..env import load_scenario
from ..env.batched import BatchedDepointEnv
from ..errors import UserInputError
from ..experiments.registered_policy import downloaded_policy
from ..experiments.run_folder import load_run_policy, read_run_config, resolve_run
from ..policies.export import is_policy_folder, load_policy
from .format import POSITION_UNITS, POWER_UNITS, Session, position_columns, power_columns

#: a probe's powers all in (0, LINEAR_MAX] are linear (W), not dB: a received level in dB does not stay
#: above 0 and within 1.5 dB over a whole flight (the formation spans several dB of the beam)
LINEAR_MAX = 1.5
#: a row more than this many time steps after the previous one is a gap in the data (reported)
GAP_STEPS = 1.5
#: a row's positions are the suggested ones within this (deg): the float32 actor rounds differently at
#: other batch sizes (evaluate flies 100 episodes at a time; a replay one), 1.5e-8 deg seen
FLEW_TOL_DEG = 1e-6


@dataclass
class MeasuringPolicy:
    """A policy as it measures: the loaded ``InferencePolicy`` (gate applied), its scenario, a label."""

    policy: object
    cfg: object  # ScenarioConfig
    label: str
    source: str
    start: str = "random"


def load_measuring_policy(source: str, start: str = "random", tracking_uri: str | None = None) -> MeasuringPolicy:
    """A run folder, a checkpoint, an exported policy folder or ``models:/<name>@<alias>``, loaded as
    ``depoint evaluate`` loads it (a run's gate for ``start``: ``run_folder.load_run_policy``)."""
    if start not in ("random", "formation"):
        raise UserInputError(f"start {start!r}: allowed random, formation")
    if str(source).startswith("models:"):
        with downloaded_policy(str(source), tracking_uri) as (folder, _mv):
            policy = load_policy(folder)  # read into memory: the download may go
        scenario = policy.meta.get("scenario")
    elif is_policy_folder(source):
        policy = load_policy(source)
        scenario = policy.meta.get("scenario")
    else:
        ckpt, run = resolve_run(source)
        scenario = read_run_config(run / "config.json")["scenario"]
        policy = load_run_policy(ckpt, run, start)
    if scenario is None:
        raise UserInputError(f"{source!r}: the policy records no scenario to measure with")
    cfg = load_scenario(scenario)
    label = f"{cfg.name} policy ({cfg.geometry.n_uavs} UAVs)"
    if policy.residual_scale != 1.0:
        label += f", residual x{policy.residual_scale:g}"
    if policy.has_estimator and policy.estimate_scale != 1.0:
        label += ", tracker's estimate" if policy.estimate_scale == 0 else f", GRU correction x{policy.estimate_scale:g}"
    return MeasuringPolicy(policy, cfg, label, str(source), start)


class _NoDraws:
    """The streams of a replay: the recording holds every measurement, so nothing is drawn."""

    def __init__(self, e: int, n: int, d: int, k: int):
        self._draws = (np.zeros((e, d)), np.zeros((e, n, k)), np.zeros((e, n, d)))

    def next_step(self):
        return self._draws


class ReplayEnv(BatchedDepointEnv):
    """The simulator fed with recorded (positions, powers) instead of its physics (see module docstring).

    ``flown_deg``: where the env's own step would have put the UAVs for the action it was given (the
    policy's plan), before the recording's positions replaced them."""

    def __init__(self, cfg, num_envs: int = 1):
        super().__init__(cfg, num_envs=num_envs, seed=0)
        if self.cfg.track is not None or self.cfg.uav is not None:
            raise UserInputError(f"scenario {self.cfg.name!r} goes beyond the paper (track or uav sections): "
                                 f"measuring a recording of it is not supported yet")
        self._feed: tuple[np.ndarray, np.ndarray] | None = None
        self.flown_deg: np.ndarray | None = None

    def _measure(self, draws):
        positions, powers = self._feed
        self.flown_deg = self.positions.copy()
        self.positions = positions.copy()
        return powers.copy()

    def start(self, positions_deg: np.ndarray, powers_db: np.ndarray) -> np.ndarray:
        """The first recorded row (the formation's first measurement): the observation block (E, H, F)."""
        self.episode_length = self.cfg.episode.length
        self._feed = (np.asarray(positions_deg, float), np.asarray(powers_db, float))
        obs = self.reset(episode_seeds=np.zeros(self.num_envs, np.int64), positions_deg=self._feed[0])
        self._streams = _NoDraws(self.num_envs, self.n_uavs, self.dims, self.scenario.noise.normals_per_measurement)
        self.episode_length = 2**62  # a recording is as long as it is: never truncated
        return obs

    def replay(self, actions: np.ndarray, positions_deg: np.ndarray, powers_db: np.ndarray) -> np.ndarray:
        """One recorded step after the policy chose ``actions``: the new observation block."""
        self._feed = (np.asarray(positions_deg, float), np.asarray(powers_db, float))
        obs, *_ = self.step(actions)
        return obs

    def planned_positions(self, actions: np.ndarray) -> np.ndarray:
        """Where the UAVs go for ``actions`` (E, N, d), degrees: the move of ``BatchedDepointEnv.step`` for the
        paper's physics (perfect control, at most ``max_step_deg`` per axis, inside the test area), known
        before the next measurement (``flown_deg`` is the env's own answer one step later: the tests hold
        the two equal)."""
        a = np.clip(np.nan_to_num(np.asarray(actions, float).reshape(self.num_envs, self.n_uavs, self.dims),
                                  nan=0.0), -1.0, 1.0)
        half = self.cfg.geometry.area_halfwidth_deg
        return np.clip(self.positions + self._commanded_move(a), -half, half)


@dataclass
class StepResult:
    estimate_deg: np.ndarray  # (E, d): the measurement the policy delivers
    match_deg: np.ndarray  # (E, d): the pattern match of this step
    next_positions_deg: np.ndarray  # (E, N, d): where the policy sends the UAVs next


class MeasurementChain:
    """The measurement of E recordings in lockstep; ``step`` takes each step's positions and powers."""

    def __init__(self, policy, cfg, num_envs: int = 1):
        self.policy, self.env = policy, ReplayEnv(cfg, num_envs)
        self._obs = self._action = None

    def measurement(self, obs) -> np.ndarray:
        """The policy's delivered measurement: its GRU's (gated: ``estimate_scale``); the no-GRU ablation's
        is the env's Kalman tracker where the observation has one, else the pattern match."""
        est = self.policy.estimate_deg(obs) if self.policy.has_estimator else None
        if est is None:
            est = self.env.kalman_deg if self.env.kalman_deg is not None else self.env.estimate
        return np.array(est, float)

    def step(self, positions_deg: np.ndarray, powers_db: np.ndarray) -> StepResult:
        if self._obs is None:
            obs = self.env.start(positions_deg, powers_db)
            self.policy.reset(self.env.num_envs)
        else:
            obs = self.env.replay(self._action, positions_deg, powers_db)
        est = self.measurement(obs)  # before act: act reuses this step's GRU output (InferencePolicy)
        action = self.policy.act(obs)
        self._obs, self._action = obs, action
        return StepResult(est, self.env.estimate.copy(), self.env.planned_positions(action))


def check_session(session: Session, mp: MeasuringPolicy, position_unit: str = "auto",
                  power_unit: str = "auto") -> Session:
    """``session`` checked against the policy that measures it and converted to degrees and dB.

    Refused (``UserInputError``, naming the column or row): another AUT or number of UAVs or dims; a time
    step other than the scenario's; positions outside the test area; units that look wrong -- powers that
    cannot be dB (the *linear-power heuristic*: a probe column all > 0 and either at most ``LINEAR_MAX`` or
    spanning a ratio over 1e4, or any value beyond +-400) and positions that look like radians (the *radians
    heuristic*: every position within +-area_halfwidth in radians).  ``position_unit`` / ``power_unit``
    ``deg`` / ``db`` trust the file, ``rad`` / ``w`` convert it.  Gaps (a row more than ``GAP_STEPS`` time
    steps after the previous one) are listed in ``session.notes``: measured as consecutive, never filled."""
    cfg, where = mp.cfg, session.path or "session"
    if position_unit not in POSITION_UNITS or power_unit not in POWER_UNITS:
        raise UserInputError(f"position unit {position_unit!r} / power unit {power_unit!r}: allowed "
                             f"{', '.join(POSITION_UNITS)} / {', '.join(POWER_UNITS)}")
    aut = session.meta.get("aut")
    if aut != cfg.name:
        raise UserInputError(f"{where}: a session of AUT {aut!r} (sidecar 'aut'); the policy measures {cfg.name!r}")
    n, d = cfg.geometry.n_uavs, cfg.geometry.dims
    if (session.n_uavs, session.dims) != (n, d):
        raise UserInputError(f"{where}: {session.n_uavs} UAVs in {session.dims}D (sidecar n_uavs, dims); the policy "
                             f"flies {n} UAVs in {d}D")
    units = session.meta.get("units", {})
    pos, pw = session.positions.copy(), session.powers.copy()

    area = cfg.geometry.area_halfwidth_deg
    punit = position_unit if position_unit != "auto" else units.get("position", "deg")
    if punit == "rad":
        pos = np.degrees(pos)
    elif position_unit == "auto" and np.abs(pos).max() <= np.radians(area):
        raise UserInputError(f"{where}: every position (columns {position_columns(n, d)[0]}...) lies within "
                             f"+-{np.radians(area):.4f}, the test area's +-{area:g} deg in radians: the positions "
                             f"look like radians (radians heuristic); pass --position-unit rad to convert, or "
                             f"--position-unit deg if they are degrees")
    outside = np.abs(pos) > area + 1e-9
    if outside.any():
        r, i, j = np.argwhere(outside)[0]
        raise UserInputError(f"{where}: row {r}, column {position_columns(n, d)[i * d + j]!r}: {pos[r, i, j]:.4g} deg "
                             f"lies outside the policy's test area +-{area:g} deg")
    wunit = power_unit if power_unit != "auto" else {"W": "w", "dB": "db"}.get(units.get("power", "dB"))
    if wunit == "w":
        if (pw <= 0).any():
            r, i = np.argwhere(pw <= 0)[0]
            raise UserInputError(f"{where}: row {r}, column {power_columns(n)[i]!r}: {float(pw[r, i])!r} W is no power")
        pw = 10.0 * np.log10(pw)
    elif power_unit == "auto":
        for i, col in enumerate(power_columns(n)):
            v = pw[:, i]
            linear = (v > 0).all() and (v.max() <= LINEAR_MAX or v.max() / v.min() > 1e4)
            if linear or (np.abs(v) > 400).any():
                raise UserInputError(f"{where}: column {col!r} ({v.min():.4g} .. {v.max():.4g}) cannot be dB: it "
                                     f"looks like a linear power (linear-power heuristic); pass --power-unit w to "
                                     f"convert watts to dB, or --power-unit db if it is dB")
    step = cfg.motion.step_s
    dt = np.diff(session.time_s)
    if abs(np.median(dt) / step - 1) > 0.01:
        raise UserInputError(f"{where}: column 'time_s' steps {np.median(dt):.6g} s (median); the policy's scenario "
                             f"measures every {step:g} s (motion.step_s)")
    if session.meta.get("step_s") not in (None, step):
        raise UserInputError(f"{where}: sidecar step_s {session.meta['step_s']!r}; the policy's scenario measures "
                             f"every {step:g} s")
    notes = list(session.notes)
    for r in np.flatnonzero(dt > GAP_STEPS * step) + 1:
        notes.append(f"gap in the data before row {r}: {dt[r - 1]:.6g} s after row {r - 1} (about "
                     f"{round(dt[r - 1] / step) - 1} step(s) missing); not interpolated: measured as the next step")
    if session.steering_deg is not None:
        fixed = np.broadcast_to(ReplayEnv(cfg).scenario.evaluation_angle_deg, session.steering_deg.shape)
        if not np.allclose(session.steering_deg, fixed, atol=1e-6):
            r = int(np.argmax(np.abs(session.steering_deg - fixed).max(axis=1) > 1e-6))
            raise UserInputError(f"{where}: row {r}, column esa_steering: {session.steering_deg[r].tolist()} deg; "
                                 f"the policy's scenario measures at steering {fixed[0].tolist()} deg")
    return Session(meta=session.meta, time_s=session.time_s, positions=pos, powers=pw,
                   steering_deg=session.steering_deg, truth_deg=session.truth_deg, path=session.path, notes=notes)


def measure_session(session: Session, mp: MeasuringPolicy, chain=None) -> dict[str, np.ndarray]:
    """Run the chain over a checked session; arrays per row: ``estimate_deg`` (T, d), ``match_deg`` (T, d),
    ``next_positions_deg`` (T, N, d) (where the policy would send the UAVs after that row) and
    ``flew_suggested`` (T,) (whether the row's positions are the previous row's suggestion, to
    ``FLEW_TOL_DEG``).  ``chain``: another chain to run (default the policy's): a ``learned.LearnedFilterChain``
    measures with a learned filter, its formation's suggestions, and the result adds ``tracker_deg`` (T, d)
    (the Kalman posterior) and ``estimator`` (which estimator is delivered, and why)."""
    learned = getattr(chain, "mf", None)
    chain = chain or MeasurementChain(mp.policy, mp.cfg, num_envs=1)
    est, match, nxt, tracker = [], [], [], []
    for k in range(session.time_s.size):
        r = chain.step(session.positions[k][None], session.powers[k][None])
        est.append(r.estimate_deg[0])
        match.append(r.match_deg[0])
        nxt.append(r.next_positions_deg[0])
        if learned is not None:
            tracker.append(chain.tracker_deg[0])
    nxt = np.asarray(nxt)
    flew = np.zeros(session.time_s.size, bool)
    flew[1:] = np.abs(session.positions[1:] - nxt[:-1]).max(axis=(1, 2)) <= FLEW_TOL_DEG
    out = {"time_s": session.time_s, "estimate_deg": np.asarray(est), "match_deg": np.asarray(match),
           "next_positions_deg": nxt, "flew_suggested": flew}
    if learned is not None:
        out.update(tracker_deg=np.asarray(tracker), estimator=learned.estimator())
    return out
