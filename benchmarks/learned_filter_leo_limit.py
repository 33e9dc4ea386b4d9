"""The learned filter of the LEO row (3 saved seeds) against the registry's Bayes filter on the raw powers with
the row's true motion (``bayes_powers`` at q x 1, from docs/results/trackers/scores_leo_2d.json), on the
episodes where that particle filter holds lock (learned_filter.md, the LEO bullet).  Test episodes, no
selection: the filters were chosen on validation before.

    OMP_NUM_THREADS=1 python benchmarks/learned_filter_leo_limit.py     # ~50 s (50 LEO test episodes)
"""

from __future__ import annotations

import json

import numpy as np

from rllib_depoint.env.config import load_scenario
from rllib_depoint.learned_filter.data import collect
from rllib_depoint.learned_filter.evaluate import where_reference_holds
from rllib_depoint.learned_filter.model import load_filter
from rllib_depoint.learned_filter.train import episode_rmse_deg, scored_rows

EPISODES = 50
#: a per-episode RMSE above this (degrees) is a lost lock (the particle filter's lost episodes: 0.4-7.8)
LOST_DEG = 0.2


def main() -> None:
    scores = json.load(open("docs/results/trackers/scores_leo_2d.json"))
    reference = np.asarray(scores["bayes_powers"]["per_episode_rmse_deg"][:EPISODES])
    data = rows = None
    for seed in (0, 1, 2):
        model, meta = load_filter(f"runs/learned_filter/leo_2d_s{seed}")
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
