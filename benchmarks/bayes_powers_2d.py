"""The Bayes filter on the raw powers as the 2-UAV 2D row's model-based limit (issue 19): its particles and
roughening tuned on validation episodes, then scored once on the row's test episodes (``--stage test``
writes ``bayes_powers`` into ``docs/results/trackers/scores_2d_2uav.json``, the episodes every tracker of
that row met), and the scanning formation (``evaluation.bayes_scan``) likewise.

    python benchmarks/bayes_powers_2d.py --stage tune --episodes 50
    python benchmarks/bayes_powers_2d.py --stage test --episodes 50
    python benchmarks/bayes_powers_2d.py --stage tune-scan --episodes 20
    python benchmarks/bayes_powers_2d.py --stage test-scan --episodes 50
    python benchmarks/bayes_powers_2d.py --row 2d_2uav_cal --stage tune --episodes 24   # calibrated level

``--row 2d_2uav_cal`` does the same on the calibrated-level row (its own files and candidates, below).

The tuned record replaces ``bayes_powers`` in ``tracker_params_2d_2uav.json`` (the previous one is kept
there as ``bayes_powers_round8``), with every candidate's validation score and wall time.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from trackers_vs_learned import ROWS, config

from rllib_depoint.env.batched import BatchedDepointEnv
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.bayes_scan import RADIUS_KEY, ROTATION_KEY, scan_candidates, scan_controller
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.evaluation.tracker_baselines import score_tracker

OUT = Path("docs/results/trackers")
#: the candidates (level_memory 1: one level per episode, 0.19 against 0.52-0.59 with a new level every
#: step on the earlier 5 validation episodes; tracker_params_2d_2uav.json's bayes_powers_round8)
CANDIDATES = [{"q_scale": 4.0, "level_memory": 1.0, "n_particles": 4000},
              {"q_scale": 1.0, "level_memory": 1.0, "n_particles": 4000},
              {"q_scale": 4.0, "level_memory": 1.0, "n_particles": 1000}]
#: the scan's rotation per step, degrees: the issue's 0.2 rad (11.46 deg), half and twice that (the
#: calibrated row's grid below; the unknown-level row tunes ``bayes_scan.scan_candidates``: these rotations
#: at 1, 2 and 3 times the CRB pair's radius, and no rotation)
SCAN_RATES = [round(float(np.degrees(r)), 3) for r in (0.1, 0.2, 0.4)]
#: the calibrated-level row: its stored parameters (q_scale 1, tuned on 3 validation episodes; level_memory
#: has no effect with a known level) at 1000 and 4000 particles; the scan at 0 (the filter's own
#: prediction, no rotation), 0.1 and 0.2 rad per step
ROW_CANDIDATES = {"2d_2uav_cal": [{"q_scale": 1.0, "level_memory": 0.0, "n_particles": 1000},
                                  {"q_scale": 1.0, "level_memory": 0.0, "n_particles": 4000}]}
ROW_SCAN_RATES = {"2d_2uav_cal": [0.0] + SCAN_RATES[:2]}
#: the row the stages run on (``--row``)
ROW = "2d_2uav"


def _files():
    return OUT / f"tracker_params_{ROW}.json", OUT / f"scores_{ROW}.json"


def tune(episodes: int) -> None:
    params_file, _ = _files()
    everything = json.loads(params_file.read_text())
    record = everything["parabolic_2d"]["trackers"]
    env = BatchedDepointEnv(config(ROWS[ROW]), num_envs=episodes)
    scored = []
    for p in ROW_CANDIDATES.get(ROW, CANDIDATES):
        t = time.time()
        rmse = score_tracker(env, "bayes_powers", p, episodes)
        scored.append({"params": p, "mean_rmse_deg": float(rmse.mean()), "median_rmse_deg": float(np.median(rmse)),
                       "max_rmse_deg": float(rmse.max()), "wall_s": round(time.time() - t, 1)})
        print(json.dumps(scored[-1]), flush=True)
    best = min(scored, key=lambda s: s["mean_rmse_deg"])
    if "bayes_powers_round8" not in record:
        record["bayes_powers_round8"] = record["bayes_powers"]
    record["bayes_powers"] = {"params": best["params"], "validation_episodes": episodes,
                              "first_episode_seed": int(seeds.VALIDATION.start),
                              "validation_mean_rmse_deg": best["mean_rmse_deg"], "candidates": scored,
                              "tuned_by": f"benchmarks/bayes_powers_2d.py --row {ROW} --stage tune"}
    params_file.write_text(json.dumps(everything, indent=2))
    print(f"chosen: {best['params']}")


def _bayes_params() -> dict:
    params_file, _ = _files()
    return json.loads(params_file.read_text())["parabolic_2d"]["trackers"]["bayes_powers"]["params"]


def _store_score(name: str, params: dict, rmse: np.ndarray, wall: float) -> None:
    _, scores_file = _files()
    scores = json.loads(scores_file.read_text())
    if name == "bayes_powers" and "bayes_powers_round8" not in scores:
        scores["bayes_powers_round8"] = scores["bayes_powers"]
    kept = "bayes_scan_crb_radius"  # the scan at the CRB pair's radius, before the radius was tuned
    if name == "bayes_scan" and name in scores and RADIUS_KEY not in scores[name]["params"]:
        scores.setdefault(kept, scores[name])
    scores[name] = {"params": params, "episodes": int(rmse.size), "wall_s": round(wall, 1),
                    "per_episode_rmse_deg": [round(float(x), 6) for x in rmse]}
    scores_file.write_text(json.dumps(scores, indent=1))


def test(episodes: int) -> None:
    p = _bayes_params()
    t = time.time()
    rmse = score_tracker(config(ROWS[ROW]), "bayes_powers", p, episodes, split="test")
    _store_score("bayes_powers", p, rmse, time.time() - t)
    print(f"bayes_powers {p}: mean {rmse.mean():.4f} median {np.median(rmse):.4f} max {rmse.max():.3f} deg "
          f"({time.time() - t:.0f} s)")


def score_scan(record: dict, episodes: int, split: str) -> np.ndarray:
    """Per-episode RMSE (deg) of a bayes_scan parameter record (filter parameters, rotation, radius)."""
    env = BatchedDepointEnv(config(ROWS[ROW]), num_envs=min(100, episodes))
    first = int(seeds.split(split).seeds(episodes, 0)[0])
    return run_episodes(env, scan_controller(env, record), episodes, seed=first, with_crb=False,
                        with_kalman=False).own_rmse_deg


def _scan_grid(p: dict) -> list[dict]:
    if ROW in ROW_SCAN_RATES:
        return [{**p, ROTATION_KEY: rate, RADIUS_KEY: 1.0} for rate in ROW_SCAN_RATES[ROW]]
    return scan_candidates(p)


def tune_scan(episodes: int) -> None:
    params_file, _ = _files()
    everything = json.loads(params_file.read_text())
    p, scored = _bayes_params(), []
    for cand in _scan_grid(p):
        t = time.time()
        rmse = score_scan(cand, episodes, "validation")
        scored.append({ROTATION_KEY: cand[ROTATION_KEY], RADIUS_KEY: cand[RADIUS_KEY],
                       "mean_rmse_deg": float(rmse.mean()), "median_rmse_deg": float(np.median(rmse)),
                       "max_rmse_deg": float(rmse.max()), "wall_s": round(time.time() - t, 1)})
        print(json.dumps(scored[-1]), flush=True)
    best = min(scored, key=lambda s: s["mean_rmse_deg"])
    trackers = everything["parabolic_2d"]["trackers"]
    if "bayes_scan" in trackers and RADIUS_KEY not in trackers["bayes_scan"]["params"]:
        trackers.setdefault("bayes_scan_crb_radius", trackers["bayes_scan"])
    trackers["bayes_scan"] = {
        "params": {**p, ROTATION_KEY: best[ROTATION_KEY], RADIUS_KEY: best[RADIUS_KEY]},
        "validation_episodes": episodes,
        "first_episode_seed": int(seeds.VALIDATION.start), "validation_mean_rmse_deg": best["mean_rmse_deg"],
        "candidates": scored, "tuned_by": f"benchmarks/bayes_powers_2d.py --row {ROW} --stage tune-scan"}
    params_file.write_text(json.dumps(everything, indent=2))
    print(f"chosen: {best[ROTATION_KEY]} deg per step at {best[RADIUS_KEY]}x the CRB pair's radius")


def test_scan(episodes: int) -> None:
    params_file, _ = _files()
    record = json.loads(params_file.read_text())["parabolic_2d"]["trackers"]["bayes_scan"]["params"]
    t = time.time()
    rmse = score_scan(record, episodes, "test")
    _store_score("bayes_scan", record, rmse, time.time() - t)
    print(f"bayes_scan {record}: mean {rmse.mean():.4f} median {np.median(rmse):.4f} max {rmse.max():.3f} "
          f"deg ({time.time() - t:.0f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stage", choices=["tune", "test", "tune-scan", "test-scan"], required=True)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--row", choices=["2d_2uav", "2d_2uav_cal"], default="2d_2uav")
    args = ap.parse_args()
    global ROW
    ROW = args.row
    t = time.time()
    {"tune": tune, "test": test, "tune-scan": tune_scan, "test-scan": test_scan}[args.stage](args.episodes)
    print(f"wall time {time.time() - t:.0f} s")


if __name__ == "__main__":
    main()
