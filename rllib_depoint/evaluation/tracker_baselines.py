"""Tracker baselines by name (``physics.trackers.registry``): each flown in the Kalman controller's formation
so that only the estimator differs, its parameters tuned on validation episodes only.

``tune_tracker`` scores every candidate of a tracker's grid on the same validation episodes (paired: the
same de-pointing and noise draws) by the RMSE of the tracker's own estimate and returns the best;
``tracker_parameters`` keeps the tuned parameters in a JSON (``TRACKER_PARAMS_FILE``) beside a run's or a
baseline's outputs, so that a test evaluation reads them unchanged instead of tuning again.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.beyond import vehicle_model
from ..env.config import ScenarioConfig
from ..errors import UserInputError
from ..physics.trackers.registry import LIMITS, NAMES, candidates
from . import seeds
from .bayes_scan import scan_candidates, scan_controller
from .controllers import KalmanController
from .rollout import run_episodes
from .tracker_controller import TrackerController  # re-exported: the tracker baselines' controller

#: where tuned tracker parameters are kept (beside a run's config.json, or in a baseline's output folder)
TRACKER_PARAMS_FILE = "tracker_params.json"
#: validation episodes per candidate (``depoint evaluate --baselines``; the benchmark passes its own)
TUNE_EPISODES = 50
#: the tracker baselines (every tracker but ``kalman``, which is ``KalmanController`` itself)
TRACKER_BASELINES = tuple(n for n in NAMES if n != "kalman")
#: the model-based limits (a column, not a competitor): causal filters given the scenario's true dynamics
MODEL_LIMITS = tuple(LIMITS)
#: baselines that fly a formation of their own (``evaluation.bayes_scan``: the Bayes filter with the CRB pair
#: rotating about its prediction), tuned like the trackers: the filter's parameters are bayes_powers's, tuned
#: first, then the formation's on the same validation episodes
FORMATION_BASELINES = ("bayes_scan",)


def limit_params(cfg: ScenarioConfig) -> dict:
    """The parameters of a model-based limit: the scenario's own vehicle model (``physics.vehicle``); read
    from the scenario, nothing tuned.  Lives here, not in ``physics``, because it reads the env's config."""
    return {"vehicle": vehicle_model(cfg)}


#: what each model-based limit models: the vehicle model's class name and the axes it covers (None: any)
LIMIT_APPLIES = {"vehicle_imm": ("LandVehicleMotion", 1), "ship_oscillators": ("ShipMotion", None)}


def limit_mismatch(name: str, cfg: ScenarioConfig) -> str | None:
    """Why model-based limit ``name`` does not model scenario ``cfg`` (None: it does), checked before any
    filter is built so that a user's wrong pairing gets a message, not an internal error."""
    kind, dims = LIMIT_APPLIES[name]
    vehicle = vehicle_model(cfg)
    allowed = ", ".join(f"{n} ({k}{'' if d is None else f', {d}D'})" for n, (k, d) in LIMIT_APPLIES.items())
    if vehicle is None or type(vehicle).__name__ != kind:
        got = "no vehicle motion" if vehicle is None else type(vehicle).__name__
        return f"{name} models a {kind} scenario; {cfg.name!r} has {got} (motion.kind {cfg.motion.kind}); limits: {allowed}"
    if dims is not None and vehicle.dims != dims:
        return f"{name} models a {dims}D scenario; {cfg.name!r} is {vehicle.dims}D; limits: {allowed}"
    return None


def _env(scenario: ScenarioConfig | BatchedDepointEnv, episodes: int) -> BatchedDepointEnv:
    if isinstance(scenario, BatchedDepointEnv):
        return scenario
    return BatchedDepointEnv(scenario, num_envs=min(100, int(episodes)))


def score_tracker(scenario, name: str, params: dict | None, episodes: int, split: str = "validation",
                  offset: int = 0) -> np.ndarray:
    """Per-episode RMSE (degrees) of tracker ``name`` with ``params``, flown in the Kalman controller's
    formation, on ``episodes`` episodes of ``split`` from ``offset``."""
    env = _env(scenario, episodes)
    first = int(seeds.split(split).seeds(episodes, offset)[0])
    if name == "bayes_scan":
        ctl = scan_controller(env, params)
    else:
        ctl = KalmanController(env) if name == "kalman" else TrackerController(env, name, params)
    stats = run_episodes(env, ctl, episodes, seed=first, with_crb=False, with_kalman=False)
    return stats.own_rmse_deg


def tune_tracker(scenario: ScenarioConfig | BatchedDepointEnv, name: str, episodes: int = TUNE_EPISODES,
                 scores: list | None = None, grid: list[dict] | None = None) -> dict:
    """The parameters of tracker ``name`` with the lowest mean RMSE over ``episodes`` validation episodes
    (every candidate of its grid, or of ``grid`` where given, on the same episodes); ``scores``, if given,
    receives (params, mean RMSE) for every candidate."""
    best, best_rmse = None, np.inf
    for params in candidates(name) if grid is None else grid:
        rmse = float(score_tracker(scenario, name, params, episodes).mean())
        if scores is not None:
            scores.append((params, rmse))
        if rmse < best_rmse:
            best, best_rmse = params, rmse
    return best


def tracker_parameters(cfg: ScenarioConfig, names, stored: Path | None = None,
                       episodes: int = TUNE_EPISODES, env: BatchedDepointEnv | None = None) -> dict[str, dict]:
    """Tuned parameters of the tracker baselines among ``names``: read from ``stored`` (a
    ``TRACKER_PARAMS_FILE``, keyed by scenario name) where it holds them for this scenario, tuned on
    ``episodes`` validation episodes otherwise and then written there (``stored`` None: tuned, not kept)."""
    wanted = [n for n in names if n in TRACKER_BASELINES or n in FORMATION_BASELINES]
    if not wanted:
        return {}
    everything: dict = {}  # by scenario name: one file serves a run evaluated with other physics too
    if stored is not None and Path(stored).is_file():
        try:
            everything = json.loads(Path(stored).read_text())
        except json.JSONDecodeError as exc:
            raise UserInputError(f"{stored}: not a tracker parameter file ({exc})") from exc
    record = everything.setdefault(cfg.name, {"split": "validation", "trackers": {}})
    missing = [n for n in wanted if n not in record["trackers"]]
    if "bayes_scan" in missing and "bayes_powers" not in record["trackers"]:
        # the scan flies the tuned Bayes filter: bayes_powers is tuned first, whatever order the names came in
        missing = [n for n in missing if n != "bayes_powers"]
        missing.insert(missing.index("bayes_scan"), "bayes_powers")
    if missing:
        env = env or BatchedDepointEnv(cfg, num_envs=min(100, episodes))
        for n in missing:
            scores: list = []
            grid = None
            if n == "bayes_scan":
                grid = scan_candidates(record["trackers"]["bayes_powers"]["params"])
            params = tune_tracker(env, n, episodes, scores, grid)
            record["trackers"][n] = {"params": params, "validation_episodes": episodes,
                                     "first_episode_seed": int(seeds.VALIDATION.start),
                                     "validation_mean_rmse_deg": min(s for _, s in scores),
                                     "candidates": [{"params": p, "mean_rmse_deg": s} for p, s in scores]}
            if n == "bayes_scan":
                record["trackers"][n]["filter_params_from"] = "bayes_powers"
            if stored is not None:  # after each tracker: an interrupted tuning keeps what it finished
                Path(stored).parent.mkdir(parents=True, exist_ok=True)
                Path(stored).write_text(json.dumps(everything, indent=2))
    return {n: record["trackers"][n]["params"] for n in wanted}
