"""``depoint filter evaluate`` for a learned filter on the Bayes base (``bayes_base``): the filter
post-processes the Bayes filter's own episodes (its formation, the CRB pair on its prediction), so the
learned filter and the ``bayes_powers`` column meet the same draws and the same UAV positions; the other
trackers' per-episode RMSEs on exactly these episodes are read from a scores JSON
(``benchmarks/trackers_vs_learned.py``, ``benchmarks/bayes_powers_2d.py``), the Kalman controller flown
here if that file lacks it.

Figures: the learned filter against its base, against the row's model-based limit (the best of the Bayes
filter in the Kalman formation and in the scanning one, ``bayes_scan``) and against the strongest
match-fed classical tracker (every scored tracker that is neither a Bayes filter nor learned).
"""

from __future__ import annotations

import json
import time
from functools import partial
from pathlib import Path

import numpy as np

from ..env.config import load_scenario
from ..evaluation.tracker_baselines import score_tracker
from . import DEFAULT_CACHE
from .bayes_base import BayesBase
from .data import cached, collect
from .evaluate import RESULT_FILE, format_gated, gated_result, paired, read_scores
from .model import LearnedFilter
from .train import data_key, episode_rmse_deg, scored_rows

#: the scores of a row's Bayes filters (the model-based limit's candidates): not "classical" competitors
BAYES_NAMES = ("bayes_powers", "bayes_scan")


def _stored(path, episodes: int) -> dict[str, dict]:
    if path is None:
        return {}
    scores = read_scores(path)
    return {n: s for n, s in scores.items() if len(s.get("per_episode_rmse_deg", [])) >= episodes}


def evaluate_bayes_filter(folder: str | Path, model: LearnedFilter, meta: dict, base: BayesBase, episodes: int,
                          split: str = "test", scores: str | Path | None = None, log=print,
                          cache_dir: str | Path = DEFAULT_CACHE, gate: dict | None = None) -> dict:
    """Score the filter in ``folder`` on ``episodes`` episodes of ``split`` against its Bayes base and the
    trackers of ``scores`` (test split only); also written to ``folder``/evaluation_<split>.json.  ``gate``:
    the filter's validation gate, for the measurement as delivered (``evaluate.gated_result``)."""
    folder = Path(folder)
    cfg = load_scenario(meta["scenario"])
    t0 = time.time()
    # the base's episodes are the costly part (the particle filter) and the same for every training seed:
    # cached like the training data
    make = partial(collect, cfg, split, episodes, num_envs=min(100, episodes), make_controller=base.make_controller)
    names = base.feature_names(cfg.geometry.n_uavs, cfg.geometry.dims)
    data = cached(Path(cache_dir) / data_key(cfg, split, episodes, False, 0.0, base), make, len(names))
    rows = scored_rows(cfg, data["features"].shape[1])
    learned = episode_rmse_deg(data["tracker_deg"] + model.correct_episodes(data["features"]), data["truth_deg"],
                               rows)
    per_episode = {"learned_filter": learned, base.name: episode_rmse_deg(data["tracker_deg"], data["truth_deg"],
                                                                          rows)}
    wall = {"learned_and_base_s": round(time.time() - t0, 1)}
    stored = _stored(scores, episodes) if split == "test" else {}
    check = None
    if base.name in stored and stored[base.name].get("params") == base.record()["params"]:
        # the same filter on the same episodes: the recorded base must equal the stored column
        check = float(np.max(np.abs(np.asarray(stored[base.name]["per_episode_rmse_deg"][:episodes])
                                    - per_episode[base.name])))
    for name, s in stored.items():
        if name not in per_episode and not name.startswith("learned"):
            per_episode[name] = np.asarray(s["per_episode_rmse_deg"][:episodes], float)
    if "kalman" not in per_episode:
        t0 = time.time()
        per_episode["kalman"] = score_tracker(cfg, "kalman", None, episodes, split=split)
        wall["kalman_s"] = round(time.time() - t0, 1)
    limits = [n for n in BAYES_NAMES if n in per_episode]
    limit = min(limits, key=lambda n: per_episode[n].mean())
    classical = [n for n in per_episode if n not in BAYES_NAMES and n != "learned_filter"
                 and not n.startswith("bayes_powers")]
    strongest = min(classical, key=lambda n: per_episode[n].mean())
    result = {
        "scenario": cfg.name, "n_uavs": cfg.geometry.n_uavs, "split": split, "episodes": int(episodes),
        "first_episode_seed": int(data["episode_seeds"][0]), "base_tracker": base.record(),
        "mean_rmse_deg": {n: float(v.mean()) for n, v in per_episode.items()},
        "median_rmse_deg": {n: float(np.median(v)) for n, v in per_episode.items()},
        "vs_base": paired(learned, per_episode[base.name]),
        "model_based_limit": limit, "vs_limit": paired(learned, per_episode[limit]),
        "strongest_classical": strongest, "vs_strongest": paired(learned, per_episode[strongest]),
        "vs": {n: paired(learned, v) for n, v in per_episode.items() if n != "learned_filter"},
        "base_matches_stored_scores_max_abs_deg": check,
        "filter_val_rmse_deg": meta.get("training", {}).get("val_rmse_deg"),
        "per_episode_rmse_deg": {"learned_filter": [round(float(x), 6) for x in learned]},
        "wall_s": wall,
    }
    result = gated_result(result, per_episode, base.name, gate, limit, strongest)
    (folder / RESULT_FILE.format(split=split)).write_text(json.dumps(result, indent=2))
    return result


def format_bayes_result(r: dict) -> str:
    lines = [f"{r['scenario']} ({r['n_uavs']} UAVs), {r['episodes']} {r['split']} episodes from seed "
             f"{r['first_episode_seed']}, learned filter on the Bayes base {r['base_tracker']['params']}: "
             "mean per-episode RMSE, degrees"]
    for n, v in sorted(r["mean_rmse_deg"].items(), key=lambda kv: kv[1]):
        vs = r["vs"].get(n)
        extra = "" if vs is None else (f"   learned - this: {vs['diff_deg']:+.5f} +- {vs['paired_se_deg']:.5f} "
                                       f"(paired SE), ratio {vs['ratio']:.3f}")
        lines.append(f"  {n:20s} {v:.5f} (median {r['median_rmse_deg'][n]:.4f}){extra}")
    lines.append(f"learned / base = {r['vs_base']['ratio']:.3f}; learned / model-based limit ({r['model_based_limit']}) "
                 f"= {r['vs_limit']['ratio']:.3f}; learned / strongest classical ({r['strongest_classical']}) = "
                 f"{r['vs_strongest']['ratio']:.3f}")
    if r["base_matches_stored_scores_max_abs_deg"] is not None:
        lines.append(f"base vs the stored {r['base_tracker']['name']} column: max |difference| {r['base_matches_stored_scores_max_abs_deg']:.2e} deg")
    return "\n".join(lines + format_gated(r))
