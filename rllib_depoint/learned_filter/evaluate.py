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


def beats(a: np.ndarray, b: np.ndarray) -> dict:
    """Whether per-episode RMSEs ``a`` beat ``b`` on the same episodes: the mean difference a - b below minus
    its paired SE, and still so without the one episode most in ``a``'s favour.

    Why the second test: a particle filter that loses lock once in a validation set (a 7 deg episode among
    0.08 deg ones) gives any correction that softens that one episode a mean gain about one SE large, as
    that one difference also sets the SE; such a gain does not carry over to other episodes (the filter's
    lock losses are rare and fall elsewhere: on the 2-UAV 2D row such filters were 6-7 % worse on the test
    episodes, and only the other episodes' noise kept the one-SE rule from taking them).  A real gain
    survives losing any single episode."""
    diff = np.asarray(a, float) - np.asarray(b, float)
    whole = paired(a, b)
    rest = np.delete(diff, int(np.argmin(diff))) if diff.size > 2 else diff
    rest_se = float(rest.std(ddof=1) / np.sqrt(rest.size)) if rest.size > 1 else float("nan")
    ok_whole = bool(np.isfinite(whole["paired_se_deg"]) and whole["diff_deg"] < -whole["paired_se_deg"])
    ok_rest = bool(np.isfinite(rest_se) and rest.mean() < -rest_se)
    return {**whole, "diff_without_best_episode_deg": float(rest.mean()),
            "paired_se_without_best_episode_deg": rest_se, "wins": int((diff < 0).sum()),
            "beats": ok_whole and ok_rest}


def gated_result(result: dict, per_episode: dict[str, np.ndarray], base: str, gate: dict | None,
                 limit: str | None, strongest: str) -> dict:
    """``result`` with the measurement as delivered (``depoint evaluate --learned-filter``, ``depoint measure``):
    the learned filter where its validation gate (``gate``, ``baseline.validation_gate``) chose it, else its
    base's estimate, and that against the base, the model-based limit and the strongest classical; unchanged
    where no gate was chosen.  (The 'learned_filter' columns stay the filter's own, ungated output.)"""
    if gate is None:
        return result
    delivered = per_episode["learned_filter"] if gate["use_learned"] else per_episode[base]
    out = {"mean_rmse_deg": float(delivered.mean()), "use_learned": bool(gate["use_learned"]),
           "vs_base": paired(delivered, per_episode[base]),
           "vs_strongest": paired(delivered, per_episode[strongest])}
    if limit is not None:
        out["vs_limit"] = paired(delivered, per_episode[limit])
    keep = ("rule", "validation_episodes", "first_episode_seed", "diff_deg", "paired_se_deg",
            "diff_without_best_episode_deg", "paired_se_without_best_episode_deg", "wins", "use_learned")
    return {**result, "gate": {k: gate[k] for k in keep if k in gate}, "gated": out}


def format_gated(r: dict) -> list[str]:
    """The gated lines of a result (``gated_result``), if it has them."""
    if "gated" not in r:
        return []
    g, gate = r["gated"], r["gate"]
    used = "the learned filter" if g["use_learned"] else "its base's estimate"
    lines = [f"as delivered (the validation gate, {gate['validation_episodes']} episodes, chose {used}): "
             f"{g['mean_rmse_deg']:.5f} deg; / strongest classical {g['vs_strongest']['ratio']:.3f}"
             + (f"; / model-based limit {g['vs_limit']['ratio']:.3f}" if "vs_limit" in g else "")]
    return lines


def evaluate_filter(folder: str | Path, episodes: int, split: str = "test", trackers=TRACKER_BASELINES,
                    tune_episodes: int = 50, log=print, tracker_params: str | Path | None = None,
                    scores: str | Path | None = None, gate: dict | None = None) -> dict:
    """Score the filter in ``folder`` and the ``trackers`` on ``episodes`` episodes of ``split``; the result
    is also written to ``folder``/evaluation_<split>.json.  ``tracker_params``: a stored parameter file to
    read (default ``folder``/tracker_params.json, tuned on validation and written there if absent);
    ``scores``: per-episode RMSEs of trackers already flown on exactly these episodes (read, not flown);
    ``gate``: the filter's validation gate, for the measurement as delivered (``gated_result``)."""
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
    result = gated_result(result, per_episode, "kalman", gate, None, strongest)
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
    return "\n".join(lines + format_gated(r))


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
