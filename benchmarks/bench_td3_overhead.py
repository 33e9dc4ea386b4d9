"""GRU-TD3 speed: a raw-PyTorch TD3 reference loop vs the RLlib algorithm, in the same process (RLlib's overhead;
benchmarks/bench_td3.py measures the update against the arithmetic limit and the end-to-end settings).

Both sides use the same nets (rllib_depoint.policies.nets), the same update maths (td3_math), the same
Adam, batch size and torch thread count, and the same env class the EnvRunner runs (DepointTeamEnv).

The two sides alternate in ``--rounds`` interleaved rounds (raw then RLlib, RLlib then raw, ...); every
round times both sides back to back, so a burst of load from another process on the shared machine hits
the round's two sides alike.  Each round gives one RLlib/raw ratio; the figures are the **median over
rounds** with the spread of the per-round values (p10-p90 and the interquartile range), measured in wall
time (``perf_counter``) and in CPU time (``process_time``: every thread of this process, Ray's included;
``thread_time``: the main thread, where both sides run with a local EnvRunner and a local Learner).  CPU
time leaves out the time the process waits for a core, so it moves far less with the machine's load than
wall time does.

Measured:
* gradient updates/s -- raw: one TD3 step per Python call on buffer rows; RLlib: ``TD3._run_updates``,
  i.e. ``learner_group.update`` with ``minibatches_per_update`` minibatches per call;
* end-to-end env steps/s -- raw: act + env.step + buffer add + one update per step; RLlib:
  ``Algorithm.train()`` (EnvRunner sampling, episode->row conversion, updates, weight sync);
* decision latency -- GRU + actor for all UAVs at batch 1 on one thread, alternating in rounds with one
  pattern match of the env's windowed matcher and one exhaustive (whole test area) match.

    .venv/bin/python benchmarks/bench_td3_overhead.py [--rounds 12] [--updates 100] [--steps 200] [--quick] [--json F]
"""

from __future__ import annotations

import argparse
import copy
import functools
import json
import os
import platform
import time

import numpy as np
import torch

from rllib_depoint.env import DepointTeamEnv, load_scenario
from rllib_depoint.policies import load_inference_policy, make_algorithm_config, td3_math
from rllib_depoint.policies.buffer import FlatReplayBuffer
from rllib_depoint.policies.nets import Actors, GRUEstimator, ObsLayout, StateFeaturizer, TwinQ, make_adam

SCENARIO = "env/parabolic_1d.yaml"
POLICY = "policies/centralized.yaml"


class RawTD3:
    """Reference: the same TD3 + GRU-featurizer maths as TD3TorchLearner, as a plain PyTorch loop."""

    def __init__(self, lay: ObsLayout, use_gru: bool, hidden=(256, 256), batch=256, seed=0):
        torch.manual_seed(seed)
        self.lay, self.batch = lay, batch
        self.est = GRUEstimator(lay, 64) if use_gru else None
        self.feat = StateFeaturizer(lay, use_gru=use_gru, use_rate=use_gru)
        sd = self.feat.state_dim
        self.actor = Actors(sd, [list(range(sd))], [lay.n_pos], list(hidden))
        self.critic = TwinQ(sd, lay.n_pos, list(hidden))
        self.t_actor, self.t_critic = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        for m in (self.t_actor, self.t_critic):
            m.requires_grad_(False)
        self.a_opt, self.c_opt = make_adam(self.actor.parameters(), 3e-4), make_adam(self.critic.parameters(), 3e-4)
        self.ap, self.tap = list(self.actor.parameters()), list(self.t_actor.parameters())
        self.cp, self.tcp = list(self.critic.parameters()), list(self.t_critic.parameters())
        self.n = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(obs, dtype=torch.float32)[None]
        e = self.est(o) if self.est is not None else None
        a = self.actor(self.feat(o, e))
        return (a + torch.randn_like(a) * 0.1).clamp(-1, 1)[0].numpy()

    def update(self, rows: dict) -> None:
        b = self.batch
        obs, nobs = torch.as_tensor(rows["obs"]), torch.as_tensor(rows["new_obs"])
        act, rew, term = torch.as_tensor(rows["actions"]), torch.as_tensor(rows["rewards"]), torch.as_tensor(rows["terminateds"])
        with torch.no_grad():
            both = torch.cat([obs, nobs], 0)
            st = self.feat(both, self.est(both) if self.est is not None else None)
            s, s2 = st[:b], st[b:]
            a2 = td3_math.smoothed_target_action(self.t_actor(s2), 0.2, 0.5)
            y = td3_math.clipped_double_q_target(rew, *self.t_critic(s2, a2), 0.99, term)
        lc = td3_math.critic_loss(*self.critic(s, act), y)
        self.c_opt.zero_grad(set_to_none=True)
        lc.backward()
        self.c_opt.step()
        self.n += 1
        if td3_math.is_policy_update_step(self.n, 2):
            la = -self.critic.q1_only(s, self.actor(s)).mean()
            self.a_opt.zero_grad(set_to_none=True)
            la.backward()
            self.a_opt.step()
            td3_math.polyak_update(self.ap, self.tap, 0.005)
            td3_math.polyak_update(self.cp, self.tcp, 0.005)


def _filled_buffer(lay: ObsLayout, n=5000, seed=0) -> FlatReplayBuffer:
    env = DepointTeamEnv(load_scenario(SCENARIO), seed=seed)
    buf = FlatReplayBuffer(100_000, _columns(lay), seed=seed)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        a = rng.uniform(-1, 1, lay.n_pos).astype(np.float32)
        nobs, r, term, trunc, ninfo = env.step(a)
        buf.add(_row(obs, a, r, nobs, term, info, ninfo))
        obs, info = (env.reset()[0], env.reset()[1]) if trunc else (nobs, ninfo)
    return buf


def _columns(lay):
    return {"obs": (lay.horizon, lay.n_features), "new_obs": (lay.horizon, lay.n_features), "actions": (lay.n_pos,),
            "rewards": (), "terminateds": (), "depointing_deg": (lay.dims,), "next_depointing_deg": (lay.dims,)}


def _row(obs, a, r, nobs, term, info, ninfo):
    return {"obs": obs[None], "new_obs": nobs[None], "actions": a[None], "rewards": np.array([r]),
            "terminateds": np.array([float(term)]), "depointing_deg": info["depointing_deg"][None],
            "next_depointing_deg": ninfo["depointing_deg"][None]}


def spread(values) -> dict:
    """Median and spread (p10, p90, quartiles) of per-round values."""
    v = np.asarray(values, float)
    p10, q25, med, q75, p90 = np.percentile(v, [10, 25, 50, 75, 90])
    return {"median": float(med), "p10": float(p10), "p90": float(p90), "q25": float(q25), "q75": float(q75),
            "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


def timed(fn) -> dict:
    """Run ``fn`` (returns the units it did) and return its rates per wall, process-CPU and thread-CPU second."""
    w, c, t = time.perf_counter(), time.process_time(), time.thread_time()
    units = fn()
    w, c, t = time.perf_counter() - w, time.process_time() - c, time.thread_time() - t
    return {"units": units, "wall_s": w, "cpu_s": c, "thread_s": t,
            "per_wall_s": units / w, "per_cpu_s": units / max(c, 1e-9), "per_thread_s": units / max(t, 1e-9)}


def raw_updates(raw: RawTD3, buf: FlatReplayBuffer, n: int) -> int:
    for _ in range(n):
        raw.update(buf.sample(raw.batch))
    return n


class RawLoop:
    """The raw side's end-to-end loop; its env keeps running across rounds like the EnvRunner's."""

    def __init__(self, raw: RawTD3, buf: FlatReplayBuffer):
        self.raw, self.buf = raw, buf
        self.env = DepointTeamEnv(load_scenario(SCENARIO), seed=1)
        self.obs, self.info = self.env.reset(seed=1)

    def steps(self, n: int) -> int:
        raw, buf, env = self.raw, self.buf, self.env
        obs, info = self.obs, self.info
        for _ in range(n):
            a = raw.act(obs)
            nobs, r, term, trunc, ninfo = env.step(a)
            buf.add(_row(obs, a, r, nobs, term, info, ninfo))
            raw.update(buf.sample(raw.batch))
            obs, info = env.reset() if trunc else (nobs, ninfo)
        self.obs, self.info = obs, info
        return n


def build_algo(use_gru: bool, steps: int):
    over = {"td3.warmup_steps": 1000}
    if not use_gru:
        over["estimator.kind"] = "none"
    cfg = make_algorithm_config(SCENARIO, POLICY, seed=0, env_steps_per_iteration=steps, **over)
    algo = cfg.build_algo()
    while algo._td3["env_steps"] < 1000:  # warm-up (random actions) + normalizer fit + GRU pretraining
        algo.train()
    return algo


def rllib_updates(algo, n: int) -> int:
    algo._run_updates(n)
    return n


def rllib_env_steps(algo) -> int:
    before = algo._td3["env_steps"]
    algo.train()
    return algo._td3["env_steps"] - before


def interleaved(sides: dict, rounds: int) -> dict:
    """``sides``: name -> zero-argument function returning units.  Every round runs each side once, the
    order alternating between rounds; returns per side the per-round ``timed`` records."""
    names = list(sides)
    out = {n: [] for n in names}
    for r in range(rounds):
        for n in (names if r % 2 == 0 else names[::-1]):
            out[n].append(timed(sides[n]))
    return out


def summarise(records: dict, a: str, b: str) -> dict:
    """Rates of both sides and the per-round ratios ``a / b`` (wall, process CPU, thread CPU)."""
    res = {}
    for clock in ("wall", "cpu", "thread"):
        key = f"per_{clock}_s"
        res[f"{a}_{clock}"] = spread([x[key] for x in records[a]])
        res[f"{b}_{clock}"] = spread([x[key] for x in records[b]])
        res[f"ratio_{clock}"] = spread([x[key] / y[key] for x, y in zip(records[a], records[b])])
    return res


def latency(algo, rounds: int, reps: int):
    """Decision latency (µs per call) of GRU + actor for all UAVs at batch 1, alternating in rounds with
    the env's windowed pattern match and an exhaustive match; per-round means, wall and thread CPU."""
    from rllib_depoint.env.scenario import build_scenario
    from rllib_depoint.physics.estimator import PatternMatcher

    torch.set_num_threads(1)
    policy = load_inference_policy(algo)
    vec = algo.env_runner.env
    while not hasattr(vec, "envs"):  # DictInfoToList -> SyncVectorEnv
        vec = vec.env
    benv = vec.envs[0].unwrapped.batched
    obs = np.asarray(benv._history, np.float32)
    sc = build_scenario(load_scenario(SCENARIO))
    pos, pw = benv.positions, benv.last_info["powers_db"]
    full = PatternMatcher(sc.pattern, search_halfwidth_deg=sc.cfg.geometry.area_halfwidth_deg,
                          search_range_deg=sc.cfg.geometry.area_halfwidth_deg)
    # the 2D dish, where an exhaustive search is what makes pattern matching slow
    from rllib_depoint.env import BatchedDepointEnv

    env2 = BatchedDepointEnv(load_scenario("env/parabolic_2d.yaml"), num_envs=1, seed=0)
    env2.reset(seed=0)
    sc2 = env2.scenario
    full2 = PatternMatcher(sc2.pattern, search_halfwidth_deg=sc2.cfg.geometry.area_halfwidth_deg,
                           search_range_deg=sc2.cfg.geometry.area_halfwidth_deg)
    pos2, pw2 = env2.positions, env2.last_info["powers_db"]

    def block(fn, n):
        def run():
            for _ in range(n):
                fn()
            return n
        return run

    calls = {
        "policy_decision": block(lambda: policy.act(obs), reps),
        "windowed_match": block(lambda: sc.matcher.estimate(pos, pw, benv.estimate), reps),
        "exhaustive_match": block(lambda: full.estimate(pos, pw, np.zeros_like(benv.estimate)), max(1, reps // 2)),
        "windowed_match_2d": block(lambda: sc2.matcher.estimate(pos2, pw2, env2.estimate), max(1, reps // 10)),
        "exhaustive_match_2d": block(lambda: full2.estimate(pos2, pw2, np.zeros_like(env2.estimate)), 2),
    }
    for fn in calls.values():  # warm caches
        fn()
    rec = interleaved(calls, rounds)
    out = {"candidates_windowed": sc.matcher.n_candidates, "candidates_exhaustive": full.n_candidates,
           "candidates_windowed_2d": sc2.matcher.n_candidates, "candidates_exhaustive_2d": full2.n_candidates}
    for name, rs in rec.items():
        out[f"{name}_us"] = spread([1e6 * x["wall_s"] / x["units"] for x in rs])
        out[f"{name}_cpu_us"] = spread([1e6 * x["thread_s"] / x["units"] for x in rs])
    out["decision_over_windowed_match"] = spread(
        [p["wall_s"] / p["units"] / (m["wall_s"] / m["units"]) for p, m in zip(rec["policy_decision"],
                                                                               rec["windowed_match"])])
    return out


def _fmt(s: dict, digits: int = 2) -> str:
    return (f"{s['median']:.{digits}f} (p10-p90 {s['p10']:.{digits}f}-{s['p90']:.{digits}f}, "
            f"IQR {s['q25']:.{digits}f}-{s['q75']:.{digits}f})")


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=12, help="interleaved rounds per measurement (default 12)")
    p.add_argument("--updates", type=int, default=100, help="TD3 updates per side and round (default 100)")
    p.add_argument("--steps", type=int, default=200,
                   help="env steps per side and round, a multiple of 50 (default 200: one train() of 200 steps)")
    p.add_argument("--decisions", type=int, default=200, help="policy decisions per round (default 200)")
    p.add_argument("--quick", action="store_true", help="tiny run for smoke tests")
    p.add_argument("--json", help="write the figures (and every round) to this file")
    args = p.parse_args(argv)
    if args.quick:
        args.rounds, args.updates, args.steps, args.decisions = 3, 20, 50, 20
    import ray

    torch.set_num_threads(1)
    load0 = os.getloadavg()
    print(f"bench_td3_overhead: {args.rounds} interleaved rounds; {args.updates} updates and {args.steps} env steps per side "
          f"and round; python {platform.python_version()}, torch {torch.__version__}, {os.cpu_count()} CPUs, "
          f"load average {load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f} (1 / 5 / 15 min)", flush=True)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    results = {"args": vars(args), "load_start": load0}
    try:
        for use_gru in (True, False):
            tag = "gru" if use_gru else "no_gru"
            algo = build_algo(use_gru, args.steps)
            lay = algo._layout
            raw = RawTD3(lay, use_gru)
            buf = _filled_buffer(lay, n=2000)
            loop = RawLoop(raw, buf)
            # one untimed round of each (allocator, caches), then the interleaved rounds
            raw_updates(raw, buf, 10), rllib_updates(algo, 10), loop.steps(50), rllib_env_steps(algo)
            upd = interleaved({"rllib": functools.partial(rllib_updates, algo, args.updates),
                               "raw": functools.partial(raw_updates, raw, buf, args.updates)}, args.rounds)
            e2e = interleaved({"rllib": functools.partial(rllib_env_steps, algo),
                               "raw": functools.partial(loop.steps, args.steps)}, args.rounds)
            r = {"updates": summarise(upd, "rllib", "raw"), "env_steps": summarise(e2e, "rllib", "raw"),
                 "rounds": {"updates": upd, "env_steps": e2e}}
            if use_gru:
                r["latency"] = latency(algo, args.rounds, args.decisions)
            algo.stop()
            results[tag] = r
            for what, unit in (("updates", "updates/s"), ("env_steps", "env steps/s")):
                m = r[what]
                print(f"[{tag}] {unit} (median of {args.rounds} rounds): raw {m['raw_wall']['median']:.1f} wall, "
                      f"{m['raw_cpu']['median']:.1f} per CPU-s; rllib {m['rllib_wall']['median']:.1f} wall, "
                      f"{m['rllib_cpu']['median']:.1f} per CPU-s", flush=True)
                print(f"[{tag}]   RLlib/raw {what} ratio: wall {_fmt(m['ratio_wall'])}; CPU {_fmt(m['ratio_cpu'])}; "
                      f"main-thread CPU {_fmt(m['ratio_thread'])}", flush=True)
        lat = results["gru"]["latency"]
        print(f"decision latency (GRU + actor, {lay.n_uavs} UAVs, batch 1, 1 thread), median of {args.rounds} rounds: "
              f"{_fmt(lat['policy_decision_us'], 0)} us wall, {_fmt(lat['policy_decision_cpu_us'], 0)} us CPU", flush=True)
        print(f"  windowed pattern match ({lat['candidates_windowed']} candidates): {lat['windowed_match_us']['median']:.0f} us "
              f"wall, {lat['windowed_match_cpu_us']['median']:.0f} us CPU; exhaustive match "
              f"({lat['candidates_exhaustive']} candidates): {lat['exhaustive_match_us']['median']:.0f} us wall, "
              f"{lat['exhaustive_match_cpu_us']['median']:.0f} us CPU; decision / windowed match "
              f"{_fmt(lat['decision_over_windowed_match'])}", flush=True)
        print(f"  2D dish: windowed ({lat['candidates_windowed_2d']}) {lat['windowed_match_2d_us']['median']:.0f} us, "
              f"exhaustive ({lat['candidates_exhaustive_2d']}) {lat['exhaustive_match_2d_us']['median']:.0f} us wall "
              f"({lat['windowed_match_2d_cpu_us']['median']:.0f} / {lat['exhaustive_match_2d_cpu_us']['median']:.0f} us CPU)")
    finally:
        ray.shutdown()
    results["load_end"] = os.getloadavg()
    print(f"load average at the end: {results['load_end'][0]:.1f} / {results['load_end'][1]:.1f} / "
          f"{results['load_end'][2]:.1f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    return results


if __name__ == "__main__":
    main()
