"""Training cost per env step of GRU-TD3 by network size (the sizes the network sweep compared).

One RLlib ``TD3`` algorithm per size (1D dish, project setting, centralized, one torch thread, one update
per env step), each past its random warm-up, then ``--rounds`` interleaved rounds: every round trains each
size for one ``Algorithm.train()`` of ``--steps`` env steps, so a burst of load from another process hits
the sizes of a round alike.  Figures: the median over rounds of the CPU time (``process_time``: this
process, i.e. local EnvRunner + local Learner; it leaves out the time spent waiting for a core) and of the
wall time per 1000 env steps, and the ratio to the shipped defaults (256-256, GRU 64).

    .venv/bin/python benchmarks/bench_net_sizes.py [--rounds 3] [--steps 1000] [--json F]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIZES = {  # label: (td3.hidden, estimator.hidden)
    "256-256 / GRU 64 (defaults)": ([256, 256], 64),
    "256 / GRU 64": ([256], 64),
    "64-64 / GRU 32": ([64, 64], 32),
    "64-32-32 / GRU 16": ([64, 32, 32], 16),
    "64 / GRU 16": ([64], 16),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import ray

    from rllib_depoint.env import load_scenario
    from rllib_depoint.env.config import SETTINGS
    from rllib_depoint.policies import make_algorithm_config

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    scen = load_scenario(str(ROOT / "env" / "parabolic_1d.yaml"), **SETTINGS["project"])
    algos = {}
    for label, (hidden, gru) in SIZES.items():
        cfg = make_algorithm_config(scen, str(ROOT / "policies" / "centralized.yaml"), seed=0,
                                    env_steps_per_iteration=args.steps,
                                    **{"td3.hidden": hidden, "estimator.hidden": gru, "td3.warmup_steps": 1000})
        algo = cfg.build_algo()
        while algo._td3["env_steps"] < 1000 + args.steps:  # past the warm-up and the GRU pre-training
            algo.train()
        algos[label] = algo
    cpu = {k: [] for k in algos}
    wall = {k: [] for k in algos}
    for r in range(args.rounds):
        order = list(algos) if r % 2 == 0 else list(algos)[::-1]
        for label in order:
            c0, w0 = time.process_time(), time.perf_counter()
            algos[label].train()
            cpu[label].append((time.process_time() - c0) / args.steps * 1000)
            wall[label].append((time.perf_counter() - w0) / args.steps * 1000)
    base = next(iter(algos))
    rows = []
    print(f"{'network':<28} {'CPU s / 1000 steps':>19} {'wall s / 1000 steps':>20} {'CPU vs defaults':>16}")
    for label in algos:
        c, w = float(np.median(cpu[label])), float(np.median(wall[label]))
        ratio = float(np.median(cpu[base])) / c
        rows.append({"network": label, "cpu_s_per_1000_steps": c, "wall_s_per_1000_steps": w,
                     "cpu_speedup_vs_defaults": ratio, "rounds": args.rounds})
        print(f"{label:<28} {c:>19.2f} {w:>20.2f} {ratio:>15.1f}x")
    for algo in algos.values():
        algo.stop()
    ray.shutdown()
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
