"""The learned filter of the LEO row (3 saved seeds) against the registry's Bayes filter on the raw powers with
the row's true motion (``bayes_powers`` at q x 1, from docs/results/trackers/scores_leo_2d.json), on the
episodes where that particle filter holds lock (learned_filter.md, the LEO bullet).  Test episodes, no
selection: the filters were chosen on validation before.

    OMP_NUM_THREADS=1 python benchmarks/learned_filter_leo_limit.py     # ~50 s (50 LEO test episodes)
    OMP_NUM_THREADS=1 python benchmarks/learned_filter_leo_limit.py --particles 4000   # also flies that filter
    ... --particles 4000 --particle-seed 1      # the same filter with other random numbers (its spread)

``--particles N`` flies ``bayes_powers`` with the row's true motion (q x 1, one level per episode: nothing
tuned) and N particles on the same 50 test episodes in the Kalman controller's formation (4000: the count
with which the 2-UAV 2D row lost no lock, trackers.md) and keeps its per-episode RMSEs in
runs/learned_filter/leo_bayes_powers_<N>.json (the 4000-particle run of 2026-12-21 is kept as
docs/results/learned_filter_leo_bayes_powers_4000.json); the stored 1000-particle column otherwise.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from rllib_depoint.env.config import load_scenario
from rllib_depoint.learned_filter.data import collect
from rllib_depoint.learned_filter.evaluate import where_reference_holds
from rllib_depoint.learned_filter.model import load_filter
from rllib_depoint.learned_filter.train import episode_rmse_deg, scored_rows

EPISODES = 50
#: a per-episode RMSE above this (degrees) is a lost lock (the particle filter's lost episodes: 0.4-7.8)
LOST_DEG = 0.2


def fly_reference(cfg, particles: int, particle_seed: int = 0) -> np.ndarray:
    """bayes_powers with the true motion and ``particles`` particles on the test episodes (cached); the
    particle filter's own random numbers from ``particle_seed`` (0: what score_tracker uses)."""
    from rllib_depoint.env.batched import BatchedDepointEnv
    from rllib_depoint.evaluation import seeds
    from rllib_depoint.evaluation.rollout import run_episodes
    from rllib_depoint.evaluation.tracker_baselines import TrackerController

    tail = "" if particle_seed == 0 else f"_pseed{particle_seed}"
    path = Path(f"runs/learned_filter/leo_bayes_powers_{particles}{tail}.json")
    kept = Path(f"docs/results/learned_filter_leo_bayes_powers_{particles}{tail}.json")
    path = path if path.is_file() or not kept.is_file() else kept
    if path.is_file():
        return np.asarray(json.loads(path.read_text())["per_episode_rmse_deg"])
    params = {"q_scale": 1.0, "level_memory": 1.0, "n_particles": int(particles)}
    t0 = time.time()
    env = BatchedDepointEnv(cfg, num_envs=EPISODES)
    ctl = TrackerController(env, "bayes_powers", params, seed=particle_seed)
    first = int(seeds.split("test").seeds(EPISODES, 0)[0])
    r = run_episodes(env, ctl, EPISODES, seed=first, with_crb=False, with_kalman=False).own_rmse_deg
    path.write_text(json.dumps({"params": params, "particle_seed": particle_seed, "split": "test",
                                "seconds": round(time.time() - t0, 1), "per_episode_rmse_deg": [float(v) for v in r]}))
    print(f"bayes_powers {params} particle seed {particle_seed}: {r.mean():.5f} deg (median {np.median(r):.5f}, "
          f"max {r.max():.4f}), {time.time() - t0:.0f} s")
    return r


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=None, help="fly bayes_powers with this many particles")
    ap.add_argument("--particle-seed", type=int, default=0, help="the particle filter's random numbers (default 0)")
    ap.add_argument("--runs", default="leo_2d_s", help="the filters' folders runs/learned_filter/<runs><seed>")
    args = ap.parse_args()
    scores = json.load(open("docs/results/trackers/scores_leo_2d.json"))
    reference = np.asarray(scores["bayes_powers"]["per_episode_rmse_deg"][:EPISODES])
    if args.particles:
        _, meta = load_filter(f"runs/learned_filter/{args.runs}0")
        reference = fly_reference(load_scenario(meta["scenario"]), args.particles, args.particle_seed)
    data = rows = None
    for seed in (0, 1, 2):
        model, meta = load_filter(f"runs/learned_filter/{args.runs}{seed}")
        if data is None:
            cfg = load_scenario(meta["scenario"])
            data = collect(cfg, "test", EPISODES)
            rows = scored_rows(cfg, data["features"].shape[1])
        learned = episode_rmse_deg(data["tracker_deg"] + model.correct_episodes(data["features"]),
                                   data["truth_deg"], rows)
        print(f"seed {seed}:", json.dumps({k: round(v, 5) if isinstance(v, float) else v
                                           for k, v in where_reference_holds(learned, reference, LOST_DEG).items()}))


if __name__ == "__main__":
    main()
