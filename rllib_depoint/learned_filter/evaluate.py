"""The learned filter against the classical trackers on the same episodes (paired), each flown in the
Kalman controller's formation: the learned filter post-processes the Kalman controller's own episodes
(it does not move the UAVs, so only the estimator differs), every tracker baseline flies that formation
on its own prediction (``evaluation.tracker_baselines``), its parameters tuned on validation episodes
once and kept in ``<filter>/tracker_params.json``.

Figures: the mean over episodes of each episode's RMSE (degrees, steps >= start_step, as Table I), the
paired standard error of the learned filter's difference to each tracker (the std of the per-episode
differences over sqrt(n): every estimator meets the same draws) and the ratio of the means.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.config import load_scenario
from ..errors import UserInputError
from ..evaluation.tracker_baselines import MODEL_LIMITS, TRACKER_BASELINES, score_tracker, tracker_parameters
from .data import collect
from .model import load_filter
from .train import episode_rmse_deg, scored_rows

RESULT_FILE = "evaluation_{split}.json"


def paired(a: np.ndarray, b: np.ndarray) -> dict:
    """Mean per-episode difference a - b, its paired standard error, and the ratio of the means."""
    diff = np.asarray(a) - np.asarray(b)
    se = float(diff.std(ddof=1) / np.sqrt(diff.size)) if diff.size > 1 else float("nan")
    return {"diff_deg": float(diff.mean()), "paired_se_deg": se, "ratio": float(np.mean(a) / np.mean(b))}


def evaluate_filter(folder: str | Path, episodes: int, split: str = "test", trackers=TRACKER_BASELINES,
                    tune_episodes: int = 50, log=print, tracker_params: str | Path | None = None,
                    scores: str | Path | None = None) -> dict:
    """Score the filter in ``folder`` and the ``trackers`` on ``episodes`` episodes of ``split``; the result
    is also written to ``folder``/evaluation_<split>.json.  ``tracker_params``: a stored parameter file to
    read (default ``folder``/tracker_params.json, tuned on validation and written there if absent);
    ``scores``: per-episode RMSEs of trackers already flown on exactly these episodes (read, not flown)."""
    folder = Path(folder)
    model, meta = load_filter(folder)
    cfg = load_scenario(meta["scenario"])  # the recorded scenario, as written (no setting over it)
    t0 = time.time()
    data = collect(cfg, split, episodes)
    rows = scored_rows(cfg, data["features"].shape[1])
    learned = episode_rmse_deg(data["tracker_deg"] + model.correct_episodes(data["features"]), data["truth_deg"], rows)
    kalman = episode_rmse_deg(data["tracker_deg"], data["truth_deg"], rows)
    times = {"learned_and_kalman_s": round(time.time() - t0, 1)}
    per_episode = {"learned_filter": learned, "kalman": kalman}
    env = BatchedDepointEnv(cfg, num_envs=min(100, max(int(episodes), int(tune_episodes))))
    t0 = time.time()
    stored = Path(tracker_params) if tracker_params else folder / "tracker_params.json"
    params = tracker_parameters(cfg, list(trackers), stored, tune_episodes, env=env)
    known = _stored_scores(scores, episodes, split, params)
    times["tuning_s"] = round(time.time() - t0, 1)
    for name in trackers:
        t0 = time.time()
        per_episode[name] = known[name] if name in known else score_tracker(env, name, params[name], episodes,
                                                                             split=split)
        times[f"{name}_s"] = round(time.time() - t0, 1)
        log(f"  {name} {params[name]}: {per_episode[name].mean():.5f} deg ({times[f'{name}_s']} s)")
    classical = [n for n in per_episode if n != "learned_filter"]
    strongest = min(classical, key=lambda n: per_episode[n].mean())
    result = {
        "scenario": cfg.name, "n_uavs": cfg.geometry.n_uavs, "split": split, "episodes": int(episodes),
        "first_episode_seed": int(data["episode_seeds"][0]), "tracker_params": params,
        "mean_rmse_deg": {n: float(v.mean()) for n, v in per_episode.items()},
        "strongest_classical": strongest,
        "vs_strongest": paired(learned, per_episode[strongest]),
        "vs": {n: paired(learned, per_episode[n]) for n in classical},
        # the model-based limits flown on these episodes (a column, not a competitor: not in "strongest")
        "vs_limit": {n: {"mean_rmse_deg": float(v.mean()), **paired(learned, v)}
                     for n, v in stored_limits(scores, episodes, split).items()},
        "filter_val_rmse_deg": meta.get("training", {}).get("val_rmse_deg"),
        "wall_s": times,
    }
    (folder / RESULT_FILE.format(split=split)).write_text(json.dumps(result, indent=2))
    return result


def read_scores(path) -> dict:
    """A scores JSON (``{tracker: {params, episodes, per_episode_rmse_deg}}``); UserInputError naming the flag
    if it is not one."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise UserInputError(f"--scores {path}: not a scores JSON ({exc})") from exc


def _stored_scores(path, episodes: int, split: str, params: dict) -> dict[str, np.ndarray]:
    """Per-episode RMSEs from a scores JSON (``{tracker: {params, episodes, per_episode_rmse_deg}}``) for the
    trackers flown on these test episodes with the parameters in use; the others are flown here."""
    if path is None or split != "test":
        return {}
    scores = read_scores(path)
    out = {}
    for name, s in scores.items():
        if name in params and s.get("params") == params[name] and len(s.get("per_episode_rmse_deg", [])) >= episodes:
            out[name] = np.asarray(s["per_episode_rmse_deg"][:episodes], float)
    return out


def stored_limits(path, episodes: int, split: str) -> dict[str, np.ndarray]:
    """Per-episode test RMSEs of the model-based limits (``MODEL_LIMITS``, given the scenario's own
    dynamics, nothing tuned) in a scores JSON that holds at least ``episodes`` of them; read, never flown
    here (benchmarks/trackers_vs_learned.py --trackers vehicle_imm flies them)."""
    if path is None or split != "test":
        return {}
    scores = read_scores(path)
    return {n: np.asarray(scores[n]["per_episode_rmse_deg"][:episodes], float) for n in MODEL_LIMITS
            if n in scores and len(scores[n].get("per_episode_rmse_deg", [])) >= episodes}


def format_result(r: dict) -> str:
    """The result as a few readable lines."""
    lines = [f"{r['scenario']} ({r['n_uavs']} UAVs), {r['episodes']} {r['split']} episodes from seed "
             f"{r['first_episode_seed']}: mean per-episode RMSE, degrees"]
    for n, v in sorted(r["mean_rmse_deg"].items(), key=lambda kv: kv[1]):
        vs = r["vs"].get(n)
        extra = "" if vs is None else (f"   learned - this: {vs['diff_deg']:+.5f} +- {vs['paired_se_deg']:.5f} "
                                       f"(paired SE), ratio {vs['ratio']:.3f}")
        lines.append(f"  {n:16s} {v:.5f}{extra}")
    s = r["vs_strongest"]
    lines.append(f"strongest classical: {r['strongest_classical']}; learned / strongest = {s['ratio']:.3f} "
                 f"({(1 - s['ratio']) * 100:+.1f} % below)")
    for n, v in r.get("vs_limit", {}).items():
        lines.append(f"model-based limit {n}: {v['mean_rmse_deg']:.5f}; learned / limit = {v['ratio']:.3f} "
                     f"(learned - limit {v['diff_deg']:+.5f} +- {v['paired_se_deg']:.5f} paired SE)")
    return "\n".join(lines)


def where_reference_holds(learned: np.ndarray, reference: np.ndarray, lost_deg: float) -> dict:
    """The learned filter against a reference filter that can lose lock (a particle filter: per-episode
    RMSE above ``lost_deg``), on the episodes where the reference holds it: a favourable estimate of a
    limit, not a bound.  Also the medians over every episode and the episodes where learned is lower."""
    learned, reference = np.asarray(learned, float), np.asarray(reference, float)
    hold = reference <= lost_deg
    return {"episodes": int(learned.size), "held": int(hold.sum()), "learned_held_deg": float(learned[hold].mean()),
            "reference_held_deg": float(reference[hold].mean()), **paired(learned[hold], reference[hold]),
            "learned_median_deg": float(np.median(learned)), "reference_median_deg": float(np.median(reference)),
            "learned_lower": int((learned < reference).sum())}
