"""A trained learned filter in the measurement path (``depoint measure / serve --learned-filter DIR``,
``MeasurementSession(..., learned_filter=DIR)``).

The filter was trained, gated and scored in its base's formation (the Kalman controller's: the CRB
formation on the tracker's prediction, ``learned_filter.data``), not in an RL policy's: its inputs (the
UAVs relative to the prediction, the probe powers) are in distribution only there.  So with a filter the
chain is the filter's, as the ``depoint evaluate --learned-filter`` column flies it: ``ReplayEnv`` on the
filter's scenario (step actions) with ``learned_filter.baseline.LearnedFilterController`` -- the same
controller, the same per-step feature rows (``data.RecordingKalmanController``), the same GRU state
carried from the first row -- and

* the delivered de-pointing is the filter's estimate (the Kalman posterior + the GRU's correction) where
  the filter's stored validation gate (``gate_validation.json``, keyed by the weights' sha256) chose it,
  else the Kalman posterior; the result says which and why (``estimator``);
* the suggested next positions are the Kalman controller's formation, and every row after the first must
  be the previous row's suggestion within ``FORMATION_TOL_DEG`` (else refused, naming the row and column:
  the filter's inputs would be out of distribution).  The first row may be anywhere where training flew
  random starts (``settings.random_start_fraction`` > 0), else it must be the formation's start.

Refused (``UserInputError``, exit 2, naming the field): a folder that is not a filter, a filter of another
scenario (any field of ``scenario``), features of another version, a Bayes base (not supported here yet),
no gate record for these weights (``depoint filter export DIR`` chooses it), a scenario the replay cannot
measure (a track or real UAVs).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..env import load_scenario
from ..errors import UserInputError
from ..learned_filter.baseline import (
    FLAG,
    GATE_FILE,
    LearnedFilterController,
    load_checked_filter,
    stored_gate,
)
from ..learned_filter.data import EXPLORATION_RESIDUAL_DEG, PHASE_STEPS, filter_scenario
from ..learned_filter.model import load_filter
from ..learned_filter.onnx_export import ONNX_FILE, OnnxFilter
from .chain import MeasuringPolicy, ReplayEnv, StepResult
from .format import position_columns

#: a recorded formation is the Kalman controller's if every coordinate is within this of its suggestion
#: (deg): the largest exploration-residual std training flew (2 x 0.05 deg); the gate's episodes fly it exactly
FORMATION_TOL_DEG = 2 * EXPLORATION_RESIDUAL_DEG


class MeasuringFilter:
    """A checked filter folder as it measures: model (torch, or ``onnx_export.OnnxFilter``), filter.json,
    its stored gate, the scenario it flies (step actions)."""

    def __init__(self, folder: str | Path, cfg, backend: str = "torch"):
        """``folder`` checked against the scenario ``cfg`` (the policy's, or the filter's own)."""
        self.folder = Path(folder)
        self.cfg = filter_scenario(cfg)
        self.model, self.meta, base = load_checked_filter(self.folder, self.cfg)
        if base is not None:
            raise UserInputError(f"{FLAG} {self.folder}: filter.json field 'base_tracker' is {base.name!r}; the "
                                 f"measurement runtime takes filters on the kalman base only (for now)")
        gate = stored_gate(self.folder)
        if gate is None:
            raise UserInputError(f"{FLAG} {self.folder}: no {GATE_FILE} for these weights (field weights_sha256): "
                                 f"choose the gate on the filter's validation episodes first with "
                                 f"`depoint filter export {self.folder}` (or depoint evaluate RUN --learned-filter)")
        self.gate = gate
        if backend == "onnx":
            path = self.folder / ONNX_FILE
            self.model = OnnxFilter(self.folder, path if path.is_file() else None)
        self.random_starts = float((self.meta.get("settings") or {}).get("random_start_fraction", 0.0)) > 0

    @property
    def use_learned(self) -> bool:
        return bool(self.gate["use_learned"])

    def estimator(self) -> dict:
        """Which estimator the delivered de-pointing is, and why (the gate's validation figures)."""
        g = self.gate
        figures = (f"learned - base {g['diff_deg']:+.5f} +- {g['paired_se_deg']:.5f} deg paired SE on "
                   f"{g['validation_episodes']} validation episodes")
        if self.use_learned:
            name = "learned_filter"
            why = (f"the learned filter {self.folder} (Kalman posterior + GRU correction): its validation gate "
                   f"chose it ({figures})")
        else:
            name = "kalman"
            why = (f"the Kalman tracker's posterior: the learned filter {self.folder}'s validation gate kept its "
                   f"base ({figures})")
        return {"name": name, "why": why, "folder": str(self.folder), "weights_sha256": g["weights_sha256"],
                "gate": g, "formation": "the Kalman controller's (the filter's base)",
                "formation_tol_deg": FORMATION_TOL_DEG}

    def label(self) -> str:
        return (f"{self.cfg.name} learned filter {self.folder.name} in the Kalman controller's formation "
                f"({self.cfg.geometry.n_uavs} UAVs; gate: {'learned' if self.use_learned else 'kalman'})")


def filter_measuring_policy(mf: MeasuringFilter) -> MeasuringPolicy:
    """A ``MeasuringPolicy`` (what check_session and the report read) for a filter measuring without a
    policy: the filter's scenario, no policy."""
    return MeasuringPolicy(policy=None, cfg=mf.cfg, label=mf.label(), source=str(mf.folder), start="formation")


def scenario_of_filter(folder: str | Path):
    """The scenario a filter folder was trained on (filter.json's ``scenario``), validated."""
    try:
        _, meta = load_filter(folder)
    except UserInputError as exc:
        raise UserInputError(f"{FLAG} {folder}: {exc}") from exc
    if not isinstance(meta.get("scenario"), dict):
        raise UserInputError(f"{FLAG} {folder}: filter.json has no field 'scenario' (the scenario it was trained on)")
    return load_scenario(meta["scenario"])


class LearnedFilterChain:
    """The filter's measurement of E recordings in lockstep: ``MeasurementChain``'s ``step`` with the
    filter's controller in place of the policy (module docstring)."""

    def __init__(self, mf: MeasuringFilter, num_envs: int = 1):
        self.mf = mf
        self.env = ReplayEnv(mf.cfg, num_envs)
        self.ctl = LearnedFilterController(self.env, mf.model, None, mf.use_learned)
        self._action = self._plan = None
        self.rows = 0

    def check_formation(self, positions_deg: np.ndarray) -> float:
        """The largest deviation (deg) of ``positions_deg`` (E, N, d) from the formation the filter flies;
        UserInputError naming the row and column beyond ``FORMATION_TOL_DEG``."""
        pos = np.asarray(positions_deg, float)
        if self._plan is None:
            if self.mf.random_starts:
                return 0.0
            g = self.env.cfg.geometry
            want = np.clip(np.broadcast_to(self.ctl.initial_positions_deg(self.env), pos.shape),
                           -g.area_halfwidth_deg, g.area_halfwidth_deg)
        else:
            want = self._plan
        dev = np.abs(pos - want)
        if dev.max() > FORMATION_TOL_DEG:
            _, i, j = np.unravel_index(int(np.argmax(dev)), dev.shape)
            col = position_columns(pos.shape[1], pos.shape[2])[i * pos.shape[2] + j]
            what = "the formation's start" if self._plan is None else "the previous row's suggestion"
            raise UserInputError(
                f"row {self.rows}, column {col!r}: {pos.flat[int(np.argmax(dev))]:.6g} deg, {what} "
                f"{want.flat[int(np.argmax(dev))]:.6g} deg (beyond {FORMATION_TOL_DEG:g} deg): {FLAG} measures only "
                f"sessions flown in the Kalman controller's formation, where the filter was trained and gated "
                f"(fly the suggested positions; depoint simulate --env flies it)")
        return float(dev.max())

    def step(self, positions_deg: np.ndarray, powers_db: np.ndarray) -> StepResult:
        self.check_formation(positions_deg)  # before any state moves: a refused row changes nothing
        if self._plan is None:
            self.env.start(positions_deg, powers_db)
            self.ctl.reset(self.env)
        else:
            self.env.replay(self._action, positions_deg, powers_db)
        est = self.ctl.estimate_deg(None)
        self._action = self.ctl.act(None, self.env)
        self._plan = self.env.planned_positions(self._action)
        self.rows += 1
        self._forget()
        return StepResult(np.array(est, float), self.env.estimate.copy(), self._plan.copy())

    def _forget(self) -> None:
        """Drop the recorded rows the filter has consumed, keeping ``PHASE_STEPS`` (the phase feature counts
        the rows up to that many): a session's memory stays bounded however long it flies."""
        base, ctl = self.ctl.base, self.ctl
        drop = len(base.rows) - PHASE_STEPS
        if drop >= PHASE_STEPS and ctl._fed == len(base.rows):
            for rows in (base.rows, base.truth, base.tracker_deg):
                del rows[:drop]
            ctl._fed -= drop

    @property
    def tracker_deg(self) -> np.ndarray:
        """The Kalman posterior (E, d), degrees, after the last step (the estimate where the gate is off)."""
        return self.ctl.base.tracker_deg[-1].astype(np.float64)
