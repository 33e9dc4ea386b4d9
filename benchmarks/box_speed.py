"""How fast is this box today? Two figures to quote beside any wall time of the suite or a training, so that
timings from different days can be compared (these machines are shared and their speed varies ~2x):

    python benchmarks/box_speed.py
    # python loop: 5M additions in 1.19 s; sgemm 256x256, 1 thread: 30.0 GFLOP/s

The Python loop stands for the interpreter-bound part of the suite (env stepping, RLlib's bookkeeping), the
sgemm for the arithmetic-bound part (TD3 and GRU updates). Each is the best of 3 repeats.
"""

from __future__ import annotations

import time


def python_loop_s(n: int = 5_000_000) -> float:
    best = float("inf")
    for _ in range(3):
        t, s = time.perf_counter(), 0
        for i in range(n):
            s += i
        best = min(best, time.perf_counter() - t)
    return best


def sgemm_gflops(size: int = 256, reps: int = 2000) -> float:
    import torch

    torch.set_num_threads(1)
    a, b = torch.randn(size, size), torch.randn(size, size)
    for _ in range(50):
        a @ b
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(reps):
            a @ b
        best = min(best, time.perf_counter() - t)
    return 2.0 * size ** 3 * reps / best / 1e9


if __name__ == "__main__":
    print(f"python loop: 5M additions in {python_loop_s():.2f} s; sgemm 256x256, 1 thread: {sgemm_gflops():.1f} GFLOP/s")
