"""Throughput of the batched simulation core against a straightforward per-env reference (issue 2).

For each scenario (1D parabolic with 2 UAVs, 2D parabolic with 3 UAVs, 1D ULA with 2 UAVs):

* env steps/s of ``BatchedDepointEnv(num_envs=E)`` against a Python loop over single-env
  ``BatchedDepointEnv(num_envs=1)`` instances;
* estimator calls/s (one call = one env's de-pointing estimate) of the batched ``PatternMatcher.estimate``
  against ``exhaustive_match`` (one env, one candidate at a time).

Both are computed in the same run on the same inputs, and the results are asserted identical: each
per-env reference instance runs the episode seed of one batched env, so it draws exactly the same random
numbers (the env's per-episode streams), takes the same actions, and every observation, reward and info
array must be equal bit for bit; the estimator outputs must be equal on identical inputs.

Run: ``.venv/bin/python benchmarks/bench_env.py`` (``--quick`` for a short smoke run).  Single-threaded
BLAS (set below) so that figures do not depend on how many cores happen to be free.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rllib_depoint.env import BatchedDepointEnv, load_scenario  # noqa: E402
from rllib_depoint.physics.estimator import exhaustive_match  # noqa: E402

SCENARIOS = [
    # label, yaml, n_uavs, batched num_envs
    ("1D parabolic, 2 UAVs", "parabolic_1d", 2, 1000),
    ("2D parabolic, 3 UAVs", "parabolic_2d", 3, 250),
    ("1D ULA, 2 UAVs", "ula_1d", 2, 1000),
]


# ----------------------------------------------------------------------------------------- env bench
def bench_env(yaml_name: str, n_uavs: int, num_envs: int, n_steps: int, ref_envs: int, seed: int = 0):
    cfg = load_scenario(REPO / "env" / f"{yaml_name}.yaml", n_uavs=n_uavs)
    d = cfg.geometry.dims
    actions = np.random.default_rng(seed + 1).uniform(-1.0, 1.0, (n_steps, num_envs, n_uavs, d))

    # batched: episode i has episode seed i (its own random streams, see BatchedDepointEnv)
    env = BatchedDepointEnv(cfg, num_envs=num_envs)
    env.reset(episode_seeds=seed + np.arange(num_envs))
    batched_steps = []
    t0 = time.perf_counter()
    for t in range(n_steps):
        batched_steps.append(env.step(actions[t]))
    t_batched = time.perf_counter() - t0
    # copy the last batch's estimator inputs for the estimator bench
    last = batched_steps[-1][3]
    est_inputs = (last["positions_deg"], last["powers_db"], last["positions_deg"].mean(axis=1))

    # per-env reference: one single-env instance per episode with the same episode seed draws exactly the
    # same random numbers; timed, and every result compared
    refs = []
    for i in range(ref_envs):
        r = BatchedDepointEnv(cfg, num_envs=1)
        r.reset(episode_seeds=[seed + i])
        refs.append(r)
    ref_out = [[None] * n_steps for _ in range(ref_envs)]
    t0 = time.perf_counter()
    for i, r in enumerate(refs):
        for t in range(n_steps):
            ref_out[i][t] = r.step(actions[t, i:i + 1])
    t_ref = time.perf_counter() - t0
    for i in range(ref_envs):
        for t in range(n_steps):
            obs_b, rew_b, tr_b, info_b = batched_steps[t]
            obs_r, rew_r, tr_r, info_r = ref_out[i][t]
            assert np.array_equal(obs_b[i:i + 1], obs_r), (yaml_name, i, t, "obs")
            assert np.array_equal(rew_b[i:i + 1], rew_r), (yaml_name, i, t, "reward")
            assert np.array_equal(tr_b[i:i + 1], tr_r), (yaml_name, i, t, "truncated")
            for key in info_b:
                assert np.array_equal(info_b[key][i:i + 1], info_r[key]), (yaml_name, i, t, key)

    # where a batched step's time goes: the estimator on the same inputs, alone
    matcher = env.scenario.matcher
    t0 = time.perf_counter()
    reps = max(1, n_steps // 4)
    for _ in range(reps):
        matcher.estimate(*est_inputs)
    t_est_share = (time.perf_counter() - t0) / reps / (t_batched / n_steps)

    batched_rate = num_envs * n_steps / t_batched
    ref_rate = ref_envs * n_steps / t_ref
    return {
        "num_envs": num_envs, "steps": n_steps, "ref_envs": ref_envs,
        "batched_env_steps_s": batched_rate,
        "ref_env_steps_s": ref_rate,
        "ratio": batched_rate / ref_rate,
        "estimator_share_of_batched_step": t_est_share,
        "n_candidates": matcher.n_candidates,
        "checked_env_steps": ref_envs * n_steps,
    }, env, est_inputs


# ----------------------------------------------------------------------------------- estimator bench
def bench_estimator(env: BatchedDepointEnv, inputs, ref_envs: int, min_time_s: float = 1.0):
    matcher = env.scenario.matcher
    pos, pw, prior = inputs
    e = pos.shape[0]
    est = matcher.estimate(pos, pw, prior)
    reps, t0 = 0, time.perf_counter()
    while True:
        matcher.estimate(pos, pw, prior)
        reps += 1
        if time.perf_counter() - t0 > min_time_s:
            break
    batched_rate = e * reps / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    ref = np.stack([exhaustive_match(matcher, pos[i], pw[i], prior[i]) for i in range(ref_envs)])
    ref_rate = ref_envs / (time.perf_counter() - t0)
    assert np.array_equal(est[:ref_envs], ref), "batched estimate differs from the exhaustive search"
    # a single-env call of the batched matcher, for scale
    t0 = time.perf_counter()
    for i in range(ref_envs):
        matcher.estimate(pos[i:i + 1], pw[i:i + 1], prior[i:i + 1])
    single_rate = ref_envs / (time.perf_counter() - t0)
    return {"batched_calls_s": batched_rate, "exhaustive_calls_s": ref_rate, "ratio": batched_rate / ref_rate,
            "single_env_batched_calls_s": single_rate, "checked_calls": ref_envs}


# ------------------------------------------------------------------------- fast vs grid matcher (issue 14)
#: the 2D scenarios of Table I: label, yaml, n_uavs, scenario overrides
MATCHER_SCENARIOS = [
    ("2D parabolic, 2 UAVs", "parabolic_2d", 2, {}),
    ("2D parabolic, 3 UAVs", "parabolic_2d", 3, {}),
    ("2D parabolic, 4 UAVs", "parabolic_2d", 4, {}),
    ("2D parabolic, 2 UAVs, calibrated level", "parabolic_2d", 2, {"estimator.gain_offset": "calibrated"}),
    ("2D URA, 3 UAVs", "ura_2d", 3, {}),
]


def _cpu() -> float:
    return time.process_time()


class _TimedMatcher:
    """Counts the CPU seconds an env spends in its matcher (the scenario's matcher, shadowed on the
    instance for the duration of a run and restored afterwards)."""

    def __init__(self, matcher):
        self.matcher, self.seconds, self._inner = matcher, 0.0, matcher.estimate

    def __enter__(self):
        def estimate(*args):
            t0 = _cpu()
            out = self._inner(*args)
            self.seconds += _cpu() - t0
            return out

        self.matcher.estimate = estimate
        return self

    def __exit__(self, *exc):
        del self.matcher.estimate


def bench_matchers(yaml_name: str, n_uavs: int, overrides: dict, num_envs: int, n_steps: int,
                   controller: str = "random", seed: int = 0):
    """The fast matcher against the full-window grid search in one run on the same inputs: two envs of
    the same scenario (``estimator.matcher`` fast / grid) with the same episode seeds step in lockstep,
    alternating, with the same actions (uniform random from random starts, the env benchmark's episodes;
    or each its own follow controller on the CRB formation, the evaluation's episodes, whose actions are
    the same as long as the estimates are). Returns the matcher and env timings of both (CPU time of this
    process: on the shared box, other jobs' preemptions would otherwise dominate the scatter) and the
    share of (env, step) estimates that are identical."""
    from rllib_depoint.evaluation.controllers import FollowController
    from rllib_depoint.evaluation.seeds import TEST

    cfgs = {kind: load_scenario(REPO / "env" / f"{yaml_name}.yaml", n_uavs=n_uavs,
                                **{**overrides, "estimator.matcher": kind}) for kind in ("fast", "grid")}
    envs = {kind: BatchedDepointEnv(cfg, num_envs=num_envs) for kind, cfg in cfgs.items()}
    seeds = TEST.seeds(num_envs, offset=seed)
    ctrl = {k: FollowController(e) for k, e in envs.items()} if controller == "follow" else None
    obs = {}
    for k, e in envs.items():
        obs[k] = e.reset(episode_seeds=seeds, positions_deg=ctrl[k].initial_positions_deg(e) if ctrl else None)
        if ctrl:
            ctrl[k].reset(e)
    actions = np.random.default_rng(seed + 1).uniform(-1.0, 1.0, (n_steps, num_envs, n_uavs, 2))
    env_s = {k: 0.0 for k in envs}
    same = total = 0
    timers = {k: _TimedMatcher(e.scenario.matcher) for k, e in envs.items()}
    with timers["fast"], timers["grid"]:
        for t in range(n_steps):
            est = {}
            for k, e in envs.items():  # alternating: a load change on the shared box hits both sides
                a = ctrl[k].act(obs[k], e) if ctrl else actions[t]
                t0 = _cpu()
                obs[k], _, _, info = e.step(a)
                env_s[k] += _cpu() - t0
                est[k] = info["estimate_deg"]
            same += int(np.all(est["fast"] == est["grid"], axis=1).sum())
            total += num_envs
    steps = num_envs * n_steps
    return {"matcher_speedup": timers["grid"].seconds / timers["fast"].seconds,
            "env_speedup": env_s["grid"] / env_s["fast"],
            "fast_env_steps_s": steps / env_s["fast"], "grid_env_steps_s": steps / env_s["grid"],
            "fast_matcher_us": 1e6 * timers["fast"].seconds / steps,
            "grid_matcher_us": 1e6 * timers["grid"].seconds / steps,
            "identical_share": same / total, "env_steps": steps, "num_envs": num_envs}


def print_matcher_section(quick: bool) -> list[dict]:
    """For every 2D scenario, the fast matcher's speed-up over the full-window grid search on the env
    benchmark's episodes (random actions, E = 250) and on the evaluation's (follow controller, E = 100,
    the evaluation batch)."""
    runs = [("random", 250, 40), ("follow", 100, 100)]
    if quick:
        runs = [("random", 50, 8), ("follow", 50, 10)]
    print("\nfast 2D matcher vs full-window grid search (estimator.matcher fast / grid, same run, same inputs; "
          "CPU time of this process)")
    out = []
    for controller, e, steps in runs:
        print(f"\n{controller} episodes: E = {e}, {steps} steps, from {'random starts' if controller == 'random' else 'the CRB formation'}")
        for label, yaml_name, n, overrides in MATCHER_SCENARIOS:
            res = bench_matchers(yaml_name, n, overrides, e, steps, controller)
            out.append({"scenario": label, "controller": controller, **res})
            print(f"{label}: matcher speed-up vs full-window grid search: {res['matcher_speedup']:.1f}x  "
                  f"(matcher {res['grid_matcher_us']:.0f} -> {res['fast_matcher_us']:.0f} us per env-step; "
                  f"env-steps/s grid {res['grid_env_steps_s']:,.0f}, fast {res['fast_env_steps_s']:,.0f}, "
                  f"{res['env_speedup']:.1f}x; identical estimates {100 * res['identical_share']:.2f}% "
                  f"of {res['env_steps']} env-steps)")
    dish3 = [r["matcher_speedup"] for r in out if r["scenario"] == "2D parabolic, 3 UAVs"]
    print("\ngoal >= 10x matcher speed-up, 2D dish with 3 UAVs:", "met" if min(dish3) >= 10.0 else "MISSED",
          f"({', '.join(f'{x:.1f}x' for x in dish3)})")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=100, help="env steps per batch (default 100)")
    ap.add_argument("--ref-envs", type=int, default=20, help="envs run by the per-env reference (default 20)")
    ap.add_argument("--quick", action="store_true", help="a short smoke run (20 steps, 100 envs, 5 ref envs)")
    ap.add_argument("--matchers-only", action="store_true", help="only the fast vs grid matcher section")
    args = ap.parse_args(argv)
    steps, ref_envs = (20, 5) if args.quick else (args.steps, args.ref_envs)
    if args.matchers_only:
        print_matcher_section(args.quick)
        return 0

    print(f"rllib-depoint simulation-core benchmark  (python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs visible, BLAS threads {os.environ['OMP_NUM_THREADS']})")
    print(f"env: {steps} steps per run; per-env reference over {ref_envs} envs, same draws and actions, "
          "results asserted identical\n")
    header = (f"{'scenario':<22} {'E':>5} {'cand':>5} {'batched env-steps/s':>20} {'per-env ref':>12} "
              f"{'ratio':>7} {'est share':>9}")
    print(header)
    print("-" * len(header))
    rows = []
    for label, yaml_name, n, e in SCENARIOS:
        e = min(e, 100) if args.quick else e
        res, env, inputs = bench_env(yaml_name, n, e, steps, ref_envs)
        est = bench_estimator(env, inputs, ref_envs, min_time_s=0.3 if args.quick else 1.0)
        rows.append((label, res, est))
        print(f"{label:<22} {e:>5} {res['n_candidates']:>5} {res['batched_env_steps_s']:>20,.0f} "
              f"{res['ref_env_steps_s']:>12,.0f} {res['ratio']:>6.1f}x {res['estimator_share_of_batched_step']:>8.0%}")
    print()
    header = f"{'estimator':<22} {'batched calls/s':>16} {'exhaustive calls/s':>19} {'ratio':>8} {'1-env call/s':>13}"
    print(header)
    print("-" * len(header))
    for label, _, est in rows:
        print(f"{label:<22} {est['batched_calls_s']:>16,.0f} {est['exhaustive_calls_s']:>19,.1f} "
              f"{est['ratio']:>7.0f}x {est['single_env_batched_calls_s']:>13,.0f}")
    print()
    for label, res, est in rows:
        print(f"{label}: {res['checked_env_steps']} env-steps and {est['checked_calls']} estimates checked identical")
    missed = [label for label, res, _ in rows if res["ratio"] < 20.0]
    print("\ngoal >= 20x per-env reference (env steps):", "met" if not missed else f"MISSED for {', '.join(missed)}")
    print_matcher_section(args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
