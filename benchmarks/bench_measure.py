"""Latency of the measurement service at batch 1, one session: ``MeasurementSession.step`` per step (the
whole chain: pattern match, Kalman tracker, observation row, the policy's GRU, gate and actor, the next
formation), with the ONNX policy (``backend="onnx"``) and the torch one, beside the ONNX policy alone
(``depoint export``'s graph in onnxruntime, one observation block) and the torch policy alone.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_measure.py --policy RUN [--sessions 3]

Inputs are sessions the policy flew in the simulator (test episodes); the first ``--warmup`` steps of each
session are not timed.  Single-threaded (torch and onnxruntime on one thread), one process.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _percentiles(ns: list[int]) -> str:
    us = np.asarray(ns) / 1e3
    return f"p50 {np.percentile(us, 50):7.1f} us  p99 {np.percentile(us, 99):7.1f} us  max {us.max():7.1f} us (n={us.size})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", required=True, help="run folder, exported policy folder or models:/...")
    ap.add_argument("--sessions", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=20)
    args = ap.parse_args()

    import onnxruntime as ort
    import torch

    from rllib_depoint.measure.chain import load_measuring_policy
    from rllib_depoint.measure.format import read_session
    from rllib_depoint.measure.session import MeasurementSession
    from rllib_depoint.measure.simulate import simulate_sessions
    from rllib_depoint.policies.onnx_export import export_onnx

    torch.set_num_threads(1)
    mp = load_measuring_policy(args.policy)
    with tempfile.TemporaryDirectory() as tmp:
        files = simulate_sessions(Path(tmp), args.sessions, policy=mp)
        sessions = [read_session(f) for f in files]
        onnx_path = export_onnx(mp.policy, Path(tmp) / "policy.onnx")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        ort_sess = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
        step_ns, step_onnx_ns, onnx_ns, torch_ns = [], [], [], []
        for s in sessions:
            live, live_onnx = MeasurementSession(mp), MeasurementSession(mp, backend="onnx")
            for k in range(s.time_s.size):
                t0 = time.perf_counter_ns()
                live.step(s.positions[k], s.powers[k])
                dt = time.perf_counter_ns() - t0
                t0 = time.perf_counter_ns()
                live_onnx.step(s.positions[k], s.powers[k])
                dt_onnx = time.perf_counter_ns() - t0
                obs = live.chain._obs  # the block the policy just read (batch 1)
                t1 = time.perf_counter_ns()
                ort_sess.run(None, {"obs": obs})
                t2 = time.perf_counter_ns()
                mp.policy.estimate_deg(obs)
                mp.policy.act(obs)
                t3 = time.perf_counter_ns()
                if k >= args.warmup:
                    step_ns.append(dt)
                    step_onnx_ns.append(dt_onnx)
                    onnx_ns.append(t2 - t1)
                    torch_ns.append(t3 - t2)
    lay = mp.policy.modules[0].layout
    print(f"policy {args.policy}: {mp.label}; obs block {lay.horizon}x{lay.n_features}, "
          f"{sum(p.numel() for m in mp.policy.modules for p in m.parameters())} parameters")
    print(f"MeasurementSession.step, ONNX policy  : {_percentiles(step_onnx_ns)}")
    print(f"MeasurementSession.step, torch policy : {_percentiles(step_ns)}")
    print(f"ONNX policy alone (onnxruntime)       : {_percentiles(onnx_ns)}")
    print(f"torch policy alone (estimate + act)   : {_percentiles(torch_ns)}")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the end)")


if __name__ == "__main__":
    main()
