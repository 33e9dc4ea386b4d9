"""Wall time of one 2D Table I row's test evaluation with the fast matcher and the full-window grid search
(issue 14): ``run_episodes`` with the follow controller, the same test episodes, the two
``estimator.matcher`` settings one after the other in one process, and the row's statistics compared.

Run: ``.venv/bin/python benchmarks/bench_matcher_eval.py`` (parabolic_2d, 3 UAVs, 200 episodes in
batches of 100, as ``depoint evaluate``; ``--episodes``, ``--n-uavs``, ``--env``, ``--set`` to change).
Single-threaded BLAS so that figures do not depend on how many cores happen to be free.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rllib_depoint.env import BatchedDepointEnv, load_scenario  # noqa: E402
from rllib_depoint.evaluation.controllers import FollowController  # noqa: E402
from rllib_depoint.evaluation.rollout import run_episodes  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="parabolic_2d", help="scenario YAML name in env/ (default parabolic_2d)")
    ap.add_argument("--n-uavs", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--num-envs", type=int, default=100, help="batch size (default 100, as depoint evaluate)")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="scenario overrides")
    args = ap.parse_args(argv)
    overrides = dict(s.split("=", 1) for s in args.set)
    rows, seconds, cpu = {}, {}, {}
    for kind in ("fast", "grid"):
        cfg = load_scenario(REPO / "env" / f"{args.env}.yaml", n_uavs=args.n_uavs,
                            **{**overrides, "estimator.matcher": kind})
        env = BatchedDepointEnv(cfg, num_envs=min(args.num_envs, args.episodes))
        controller = FollowController(env)  # the CRB formation (cached after the first)
        t0, c0 = time.perf_counter(), time.process_time()
        stats = run_episodes(env, controller, args.episodes)
        seconds[kind], cpu[kind] = time.perf_counter() - t0, time.process_time() - c0
        rows[kind] = stats
        row = stats.row()
        print(f"{kind:>4}: {seconds[kind]:7.1f} s wall, {cpu[kind]:7.1f} s CPU for {args.episodes} episodes x {cfg.episode.length} steps "
              f"(E = {env.num_envs}); avg RMSE {row['mean_rmse_deg']:.5f} deg, min / max "
              f"{row['min_rmse_deg']:.5f} / {row['max_rmse_deg']:.5f}, CRB {row['crb_rmse_deg']:.5f}", flush=True)
    same = np.array_equal(rows["fast"].rmse_deg, rows["grid"].rmse_deg)
    print(f"{args.env} {args.n_uavs} UAVs {overrides or ''}: evaluation wall time grid {seconds['grid']:.1f} s, "
          f"fast {seconds['fast']:.1f} s ({seconds['grid'] / seconds['fast']:.1f}x); CPU time grid {cpu['grid']:.1f} s, "
          f"fast {cpu['fast']:.1f} s ({cpu['grid'] / cpu['fast']:.1f}x); per-episode RMSEs "
          f"{'identical' if same else 'DIFFER'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
