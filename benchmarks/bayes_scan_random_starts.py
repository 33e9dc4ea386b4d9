"""How often does the policy's Bayes base lose lock from the paper's random starts (issue 19)?  The zero residual
of row ``2d_2uav_bscan`` (the scan on the Bayes filter's prediction, ``reproduce_rows.BAYES_SCAN_BASE``: 4,000
particles, 3x the CRB radius, 0.2 rad per step, the env's form-up rule) from random UAV starts, on N
validation episodes from OFFSET, in batches of BATCH; the env's own tracker is the measurement:

    python benchmarks/bayes_scan_random_starts.py N OFFSET BATCH    # 50 episodes: 220-350 s on one core

An episode "lost lock" where its RMSE exceeds 0.5 deg (a lost one measures 3-8 deg, a locked one 0.07-0.11).
Prints the mean, median, lost episodes (their validation index) and the per-episode RMSEs as JSON.
"""

import sys
import time

import numpy as np

from rllib_depoint.env.batched import BatchedDepointEnv
from rllib_depoint.env.config import load_scenario
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.controllers import ZeroResidualController
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.experiments.reproduce_rows import BAYES_SCAN_BASE

LOST_DEG = 0.5

if __name__ == "__main__":
    n, offset, batch = (int(a) for a in sys.argv[1:4])
    cfg = load_scenario("env/parabolic_2d.yaml", setting="project", n_uavs=2, **BAYES_SCAN_BASE)
    env = BatchedDepointEnv(cfg, num_envs=batch)
    first = int(seeds.split("validation").seeds(n, offset)[0])
    t = time.time()
    stats = run_episodes(env, ZeroResidualController(), n, seed=first, with_crb=False, with_kalman=True)
    r = np.asarray(stats.kalman_rmse_deg)  # the env's own tracker (the Bayes filter) on the flight
    lost = np.where(r > LOST_DEG)[0]
    print(f"validation episodes {offset}-{offset + n - 1} (seeds {first}-): mean {r.mean():.4f} median "
          f"{np.median(r):.4f} max {r.max():.3f}; lost lock {len(lost)} {(lost + offset).tolist()} "
          f"({time.time() - t:.0f} s)", flush=True)
    print(np.round(r, 5).tolist())
