"""Throughput of the batched simulation core against a straightforward per-env reference (issue 2).

For each scenario (1D parabolic with 2 UAVs, 2D parabolic with 3 UAVs, 1D ULA with 2 UAVs):

* env steps/s of ``BatchedDepointEnv(num_envs=E)`` against a Python loop over single-env
  ``BatchedDepointEnv(num_envs=1)`` instances, in interleaved rounds (batched, reference, reference,
  batched, ...; each round steps both sides from the same reset) so that the shared machine's load hits
  both sides alike: the ratio is the median of the per-round ratios, with its p10-p90 spread, in wall and
  in CPU time (``process_time``, which leaves out the time the process waits for a core);
* estimator calls/s (one call = one env's de-pointing estimate) of the batched ``PatternMatcher.estimate``
  against ``exhaustive_match`` (one env, one candidate at a time), in interleaved rounds too.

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
import json  # noqa: E402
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
def spread(values) -> dict:
    """Median and spread (p10, p90, quartiles) of per-round values."""
    v = np.asarray(values, float)
    p10, q25, med, q75, p90 = np.percentile(v, [10, 25, 50, 75, 90])
    return {"median": float(med), "p10": float(p10), "p90": float(p90), "q25": float(q25), "q75": float(q75),
            "n": int(v.size)}


def bench_env(yaml_name: str, n_uavs: int, num_envs: int, n_steps: int, ref_envs: int, rounds: int,
              check_steps: int, seed: int = 0):
    """Batched env against the per-env reference: one check round (every result compared, bit for bit, over
    ``check_steps`` steps), then ``rounds`` interleaved timed rounds of ``n_steps`` steps per side from the
    same reset (batched then reference, reference then batched, ...), each timed in wall and CPU time."""
    cfg = load_scenario(REPO / "env" / f"{yaml_name}.yaml", n_uavs=n_uavs)
    d = cfg.geometry.dims
    actions = np.random.default_rng(seed + 1).uniform(-1.0, 1.0, (max(n_steps, check_steps), num_envs, n_uavs, d))

    # batched: episode i has episode seed i (its own random streams, see BatchedDepointEnv); the per-env
    # reference: one single-env instance per episode with the same episode seed draws exactly the same
    # random numbers
    env = BatchedDepointEnv(cfg, num_envs=num_envs)
    refs = [BatchedDepointEnv(cfg, num_envs=1) for _ in range(ref_envs)]

    def run_batched(steps: int, keep: bool = False):
        env.reset(episode_seeds=seed + np.arange(num_envs))
        out = [None] * steps
        w, c = time.perf_counter(), time.process_time()
        for t in range(steps):
            res = env.step(actions[t])
            if keep:
                out[t] = res
        return time.perf_counter() - w, time.process_time() - c, out

    def run_ref(steps: int, keep: bool = False):
        for i, r in enumerate(refs):
            r.reset(episode_seeds=[seed + i])
        out = [[None] * steps for _ in range(ref_envs)]
        w, c = time.perf_counter(), time.process_time()
        for i, r in enumerate(refs):
            for t in range(steps):
                res = r.step(actions[t, i:i + 1])
                if keep:
                    out[i][t] = res
        return time.perf_counter() - w, time.process_time() - c, out

    # check round: every observation, reward and info array of the reference equals the batched env's
    *_, batched_steps = run_batched(check_steps, keep=True)
    *_, ref_out = run_ref(check_steps, keep=True)
    for i in range(ref_envs):
        for t in range(check_steps):
            obs_b, rew_b, tr_b, info_b = batched_steps[t]
            obs_r, rew_r, tr_r, info_r = ref_out[i][t]
            assert np.array_equal(obs_b[i:i + 1], obs_r), (yaml_name, i, t, "obs")
            assert np.array_equal(rew_b[i:i + 1], rew_r), (yaml_name, i, t, "reward")
            assert np.array_equal(tr_b[i:i + 1], tr_r), (yaml_name, i, t, "truncated")
            for key in info_b:
                assert np.array_equal(info_b[key][i:i + 1], info_r[key]), (yaml_name, i, t, key)
    # the last batch's estimator inputs, for the estimator bench
    last = batched_steps[-1][3]
    est_inputs = (last["positions_deg"], last["powers_db"], last["positions_deg"].mean(axis=1))
    del batched_steps, ref_out

    # interleaved timed rounds
    rec = {"batched": [], "ref": []}
    for r in range(rounds):
        for side in (("batched", "ref") if r % 2 == 0 else ("ref", "batched")):
            w, c, _ = run_batched(n_steps) if side == "batched" else run_ref(n_steps)
            n = (num_envs if side == "batched" else ref_envs) * n_steps
            rec[side].append((n / w, n / max(c, 1e-9)))
    res = {"num_envs": num_envs, "steps_per_round": n_steps, "rounds": rounds, "ref_envs": ref_envs,
           "n_candidates": env.scenario.matcher.n_candidates, "checked_env_steps": ref_envs * check_steps}
    for k, clock in enumerate(("wall", "cpu")):
        res[f"batched_env_steps_s_{clock}"] = spread([x[k] for x in rec["batched"]])
        res[f"ref_env_steps_s_{clock}"] = spread([x[k] for x in rec["ref"]])
        res[f"ratio_{clock}"] = spread([b[k] / f[k] for b, f in zip(rec["batched"], rec["ref"])])
    res["per_round"] = rec

    # where a batched step's time goes: the estimator on the same inputs, alone (CPU time, median step)
    matcher = env.scenario.matcher
    reps = max(1, n_steps // 4)
    c = time.process_time()
    for _ in range(reps):
        matcher.estimate(*est_inputs)
    per_call = (time.process_time() - c) / reps
    res["estimator_share_of_batched_step"] = per_call / (num_envs / res["batched_env_steps_s_cpu"]["median"])
    return res, env, est_inputs


# ----------------------------------------------------------------------------------- estimator bench
def bench_estimator(env: BatchedDepointEnv, inputs, ref_envs: int, rounds: int, min_time_s: float = 0.05):
    """Batched ``PatternMatcher.estimate`` (all E envs per call) against ``exhaustive_match`` (one env, one
    candidate at a time) on the same inputs, outputs asserted identical for ``ref_envs`` envs; then
    interleaved timed rounds (batched, exhaustive, exhaustive, batched, ...): per round one block of
    batched calls of at least ``min_time_s`` and a few exhaustive calls (rotating over the checked envs).
    Rates in calls/s (one call = one env's estimate): medians over rounds, wall and CPU time."""
    matcher = env.scenario.matcher
    pos, pw, prior = inputs
    e = pos.shape[0]
    est = matcher.estimate(pos, pw, prior)
    ref = np.stack([exhaustive_match(matcher, pos[i], pw[i], prior[i]) for i in range(ref_envs)])
    assert np.array_equal(est[:ref_envs], ref), "batched estimate differs from the exhaustive search"
    # calls per round: a batched block of >= min_time_s, a few exhaustive calls of about the same length
    t0 = time.process_time()
    matcher.estimate(pos, pw, prior)
    reps = max(1, int(min_time_s / max(time.process_time() - t0, 1e-6)))
    t0 = time.process_time()
    exhaustive_match(matcher, pos[0], pw[0], prior[0])
    n_ex = int(np.clip(min_time_s / max(time.process_time() - t0, 1e-6), 1, ref_envs))
    state = {"next": 0}

    def batched():
        for _ in range(reps):
            matcher.estimate(pos, pw, prior)
        return e * reps

    def exhaustive():
        for _ in range(n_ex):
            i = state["next"] % ref_envs
            state["next"] += 1
            exhaustive_match(matcher, pos[i], pw[i], prior[i])
        return n_ex

    rec = {"batched": [], "exhaustive": []}
    for r in range(rounds):
        for side in (("batched", "exhaustive") if r % 2 == 0 else ("exhaustive", "batched")):
            w, c = time.perf_counter(), time.process_time()
            n = batched() if side == "batched" else exhaustive()
            rec[side].append((n / (time.perf_counter() - w), n / max(time.process_time() - c, 1e-9)))
    # a single-env call of the batched matcher, for scale
    t0 = time.process_time()
    for i in range(ref_envs):
        matcher.estimate(pos[i:i + 1], pw[i:i + 1], prior[i:i + 1])
    single_rate = ref_envs / max(time.process_time() - t0, 1e-9)
    out = {"single_env_batched_calls_s_cpu": single_rate, "checked_calls": ref_envs, "rounds": rounds,
           "batched_calls_per_round": e * reps, "exhaustive_calls_per_round": n_ex, "per_round": rec}
    for k, clock in enumerate(("wall", "cpu")):
        out[f"batched_calls_s_{clock}"] = spread([x[k] for x in rec["batched"]])
        out[f"exhaustive_calls_s_{clock}"] = spread([x[k] for x in rec["exhaustive"]])
        out[f"ratio_{clock}"] = spread([b[k] / x[k] for b, x in zip(rec["batched"], rec["exhaustive"])])
    return out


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
    # untimed warm-up: the fast matcher's compiled dish kernels are built (or loaded from numba's cache)
    # once per process, which is not the per-step cost being compared
    bench_matchers("parabolic_2d", 3, {}, 16, 2, "follow")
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


def _fmt(s: dict, digits: int = 1) -> str:
    return f"{s['median']:.{digits}f}x (p10-p90 {s['p10']:.{digits}f}-{s['p90']:.{digits}f})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20, help="env steps per side and timed round (default 20)")
    ap.add_argument("--rounds", type=int, default=15, help="interleaved timed rounds (default 15)")
    ap.add_argument("--check-steps", type=int, default=100,
                    help="steps of the check round, every result compared (default 100)")
    ap.add_argument("--ref-envs", type=int, default=20, help="envs run by the per-env reference (default 20)")
    ap.add_argument("--quick", action="store_true", help="a short smoke run (100 envs, 5 ref envs, 3 rounds)")
    ap.add_argument("--matchers-only", action="store_true", help="only the fast vs grid matcher section")
    ap.add_argument("--json", help="write the env and estimator figures (every round included) to this file")
    args = ap.parse_args(argv)
    steps, ref_envs, rounds, check = ((10, 5, 3, 20) if args.quick
                                      else (args.steps, args.ref_envs, args.rounds, args.check_steps))
    if args.matchers_only:
        print_matcher_section(args.quick)
        return 0

    load0 = os.getloadavg()
    print(f"rllib-depoint simulation-core benchmark  (python {platform.python_version()}, numpy {np.__version__}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs visible, BLAS threads {os.environ['OMP_NUM_THREADS']}; "
          f"load average {load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f})")
    print(f"env: {rounds} interleaved rounds of {steps} steps per side (batched, reference, reference, batched, "
          f"...) from the same reset; per-env reference over {ref_envs} envs, same draws and actions, a check "
          f"round of {check} steps asserted identical; env-steps/s and ratio: median over rounds (p10-p90), wall "
          "and CPU time\n")
    header = (f"{'scenario':<22} {'E':>5} {'cand':>5} {'batched env-steps/s':>20} {'per-env ref':>12} "
              f"{'ratio wall (p10-p90)':>22} {'ratio CPU (p10-p90)':>22} {'est share':>9}")
    print(header)
    print("-" * len(header))
    rows = []
    for label, yaml_name, n, e in SCENARIOS:
        e = min(e, 100) if args.quick else e
        res, env, inputs = bench_env(yaml_name, n, e, steps, ref_envs, rounds, check)
        est = bench_estimator(env, inputs, ref_envs, rounds, min_time_s=0.02 if args.quick else 0.05)
        rows.append((label, res, est))
        print(f"{label:<22} {e:>5} {res['n_candidates']:>5} {res['batched_env_steps_s_wall']['median']:>20,.0f} "
              f"{res['ref_env_steps_s_wall']['median']:>12,.0f} {_fmt(res['ratio_wall']):>22} "
              f"{_fmt(res['ratio_cpu']):>22} {res['estimator_share_of_batched_step']:>8.0%}", flush=True)
    print()
    print(f"estimator: {rounds} interleaved rounds (batched, exhaustive, exhaustive, batched, ...); calls/s (one "
          "call = one env's estimate) and ratio: median over rounds (p10-p90)")
    header = (f"{'estimator':<22} {'batched calls/s':>16} {'exhaustive calls/s':>19} {'ratio wall (p10-p90)':>22} "
              f"{'ratio CPU (p10-p90)':>22} {'1-env call/s':>13}")
    print(header)
    print("-" * len(header))
    for label, _, est in rows:
        print(f"{label:<22} {est['batched_calls_s_wall']['median']:>16,.0f} "
              f"{est['exhaustive_calls_s_wall']['median']:>19,.1f} {_fmt(est['ratio_wall'], 0):>22} "
              f"{_fmt(est['ratio_cpu'], 0):>22} {est['single_env_batched_calls_s_cpu']:>13,.0f}")
    print()
    for label, res, est in rows:
        print(f"{label}: {res['checked_env_steps']} env-steps and {est['checked_calls']} estimates checked identical")
    missed = [label for label, res, _ in rows if res["ratio_wall"]["median"] < 20.0]
    print("\ngoal >= 20x per-env reference (env steps, median wall ratio):",
          "met" if not missed else f"MISSED for {', '.join(missed)}")
    load1 = os.getloadavg()
    print(f"load average after the env section: {load1[0]:.1f} / {load1[1]:.1f} / {load1[2]:.1f}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"load_start": load0, "load_end": load1,
                       "env": {label: res for label, res, _ in rows},
                       "estimator": {label: est for label, _, est in rows}}, fh, indent=1)
    print_matcher_section(args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
