"""What the scanning pair of ``bayes_scan`` flies on the 2-UAV 2D unknown-level row (issue 19): the commanded
circle against the flown one.  The UAVs move at most ``geometry.max_step_deg`` per axis and step, so a pair
commanded to turn faster than they can follow lags inside its circle.

    PYTHONPATH=benchmarks python benchmarks/bayes_scan_flown.py [--episodes 2]

Prints, per commanded radius (1x and 3x the CRB pair's), the probes' mean distance from the pair's centre and
its turn per step over the scored steps, with the episodes' RMSE (validation episodes).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import with_step_actions
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.bayes_scan import scan_controller
from rllib_depoint.evaluation.rollout import run_episodes

PARAMS = Path("docs/results/trackers/tracker_params_2d_2uav.json")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    args = ap.parse_args()
    rec = json.loads(PARAMS.read_text())["parabolic_2d"]["trackers"]["bayes_scan"]["params"]
    cfg = with_step_actions(load_scenario("env/parabolic_2d.yaml", setting="project", n_uavs=2))
    start = cfg.reward.start_step
    for radius in (1.0, rec["radius_scale"]):
        env = BatchedDepointEnv(cfg, num_envs=args.episodes)
        ctl = scan_controller(env, {**rec, "radius_scale": radius})
        stats, tr = run_episodes(env, ctl, args.episodes, seed=int(seeds.VALIDATION.start), with_crb=False,
                                 with_kalman=False, record=True)
        pos = tr["positions_deg"][:, start:]  # (E, T, N, d)
        rel = pos[:, :, 0] - pos.mean(axis=2)
        r = np.linalg.norm(rel, axis=-1)
        turn = np.degrees(np.diff(np.unwrap(np.arctan2(rel[..., 1], rel[..., 0]), axis=1), axis=1)).mean()
        step = np.linalg.norm(np.diff(pos, axis=1), axis=-1).mean()
        print(f"radius_scale {radius:g}: commanded radius {np.linalg.norm(ctl.formation_at(0)[0]):.3f} deg, flown "
              f"{r.mean():.3f} deg (SD {r.std():.3f}); turn {turn:.2f} deg/step (commanded "
              f"{rec['rotation_deg_per_step']}); UAV step {step:.3f} deg (max {cfg.geometry.max_step_deg} per axis); "
              f"RMSE {np.round(stats.own_rmse_deg, 4)} deg")


if __name__ == "__main__":
    main()
