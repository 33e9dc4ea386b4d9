"""GRU-TD3 speed: a raw-PyTorch TD3 reference loop vs the RLlib algorithm, in the same process.

Both sides use the same nets (rllib_depoint.policies.nets), the same update maths (td3_math), the same
Adam, batch size and torch thread count, and the same env class the EnvRunner runs (DepointTeamEnv).
Runs alternate (raw, RLlib, raw, RLlib, ...) and the best of each side is kept, so a burst of load
from another process on the shared machine hurts neither side systematically.

Measured:
* gradient updates/s -- raw: one TD3 step per Python call on buffer rows; RLlib: ``TD3._run_updates``,
  i.e. ``learner_group.update`` with ``minibatches_per_update`` minibatches per call;
* end-to-end env steps/s -- raw: act + env.step + buffer add + one update per step; RLlib:
  ``Algorithm.train()`` (EnvRunner sampling, episode->row conversion, updates, weight sync);
* decision latency -- GRU + actor for all UAVs at batch 1 on one thread, vs one pattern match of the
  env's windowed matcher and one exhaustive (whole test area) match.

    .venv/bin/python benchmarks/bench_td3.py [--updates 400] [--steps 600] [--repeats 2] [--quick]
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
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


def raw_updates_per_s(raw: RawTD3, buf: FlatReplayBuffer, n: int) -> float:
    for _ in range(10):
        raw.update(buf.sample(raw.batch))
    t = time.perf_counter()
    for _ in range(n):
        raw.update(buf.sample(raw.batch))
    return n / (time.perf_counter() - t)


def raw_env_steps_per_s(raw: RawTD3, buf: FlatReplayBuffer, steps: int) -> float:
    env = DepointTeamEnv(load_scenario(SCENARIO), seed=1)
    obs, info = env.reset(seed=1)
    t = time.perf_counter()
    for _ in range(steps):
        a = raw.act(obs)
        nobs, r, term, trunc, ninfo = env.step(a)
        buf.add(_row(obs, a, r, nobs, term, info, ninfo))
        raw.update(buf.sample(raw.batch))
        obs, info = env.reset() if trunc else (nobs, ninfo)
    return steps / (time.perf_counter() - t)


def build_algo(use_gru: bool, steps: int):
    over = {"td3.warmup_steps": 1000}
    if not use_gru:
        over["estimator.kind"] = "none"
    cfg = make_algorithm_config(SCENARIO, POLICY, seed=0, env_steps_per_iteration=steps, **over)
    algo = cfg.build_algo()
    while algo._td3["env_steps"] < 1000:  # warm-up (random actions) + normalizer fit + GRU pretraining
        algo.train()
    return algo


def rllib_updates_per_s(algo, n: int) -> float:
    algo._run_updates(10)
    t = time.perf_counter()
    algo._run_updates(n)
    return n / (time.perf_counter() - t)


def rllib_env_steps_per_s(algo) -> float:
    before = algo._td3["env_steps"]
    t = time.perf_counter()
    algo.train()
    return (algo._td3["env_steps"] - before) / (time.perf_counter() - t)


def latency(algo, reps=2000):
    """Median decision latency (µs): GRU + actor for all UAVs at batch 1, vs pattern matching."""
    from rllib_depoint.env.scenario import build_scenario
    from rllib_depoint.physics.estimator import PatternMatcher

    torch.set_num_threads(1)
    policy = load_inference_policy(algo)
    vec = algo.env_runner.env
    while not hasattr(vec, "envs"):  # DictInfoToList -> SyncVectorEnv
        vec = vec.env
    benv = vec.envs[0].unwrapped.batched
    obs = np.asarray(benv._history, np.float32)
    for _ in range(50):
        policy.act(obs)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        policy.act(obs)
        ts.append(time.perf_counter() - t)
    sc = build_scenario(load_scenario(SCENARIO))
    pos, pw = benv.positions, benv.last_info["powers_db"]
    full = PatternMatcher(sc.pattern, search_halfwidth_deg=sc.cfg.geometry.area_halfwidth_deg,
                          search_range_deg=sc.cfg.geometry.area_halfwidth_deg)

    def timed(fn, n):
        fn()
        out = []
        for _ in range(n):
            t = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t)
        return statistics.median(out) * 1e6

    # the 2D dish, where an exhaustive search is what makes pattern matching slow
    from rllib_depoint.env import BatchedDepointEnv

    env2 = BatchedDepointEnv(load_scenario("env/parabolic_2d.yaml"), num_envs=1, seed=0)
    env2.reset(seed=0)
    sc2 = env2.scenario
    full2 = PatternMatcher(sc2.pattern, search_halfwidth_deg=sc2.cfg.geometry.area_halfwidth_deg,
                           search_range_deg=sc2.cfg.geometry.area_halfwidth_deg)
    pos2, pw2 = env2.positions, env2.last_info["powers_db"]
    return {
        "exhaustive_match_2d_us": timed(lambda: full2.estimate(pos2, pw2, np.zeros_like(env2.estimate)), 5),
        "candidates_exhaustive_2d": full2.n_candidates,
        "windowed_match_2d_us": timed(lambda: sc2.matcher.estimate(pos2, pw2, env2.estimate), 50),
        "candidates_windowed_2d": sc2.matcher.n_candidates,
        "policy_decision_us": statistics.median(ts) * 1e6,
        "windowed_match_us": timed(lambda: sc.matcher.estimate(pos, pw, benv.estimate), 500),
        "exhaustive_match_us": timed(lambda: full.estimate(pos, pw, np.zeros_like(benv.estimate)), 200),
        "candidates_windowed": sc.matcher.n_candidates, "candidates_exhaustive": full.n_candidates,
    }


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--updates", type=int, default=400)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--quick", action="store_true", help="tiny run for smoke tests")
    p.add_argument("--json", help="write the figures to this file")
    args = p.parse_args(argv)
    if args.quick:
        args.updates, args.steps, args.repeats = 30, 60, 1
    import ray

    torch.set_num_threads(1)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    results = {}
    try:
        for use_gru in (True, False):
            tag = "gru" if use_gru else "no_gru"
            algo = build_algo(use_gru, args.steps)
            lay = algo._layout
            raw = RawTD3(lay, use_gru)
            buf = _filled_buffer(lay, n=2000)
            ru, au, re_, ae = [], [], [], []
            for _ in range(args.repeats):  # alternate the two sides
                ru.append(raw_updates_per_s(raw, buf, args.updates))
                au.append(rllib_updates_per_s(algo, args.updates))
                re_.append(raw_env_steps_per_s(raw, buf, args.steps))
                ae.append(rllib_env_steps_per_s(algo))
            r = {"raw_updates_per_s": max(ru), "rllib_updates_per_s": max(au),
                 "raw_env_steps_per_s": max(re_), "rllib_env_steps_per_s": max(ae)}
            r["updates_ratio"] = r["rllib_updates_per_s"] / r["raw_updates_per_s"]
            r["env_steps_ratio"] = r["rllib_env_steps_per_s"] / r["raw_env_steps_per_s"]
            if use_gru:
                r.update(latency(algo, reps=200 if args.quick else 2000))
            algo.stop()
            results[tag] = r
            print(f"[{tag}] updates/s raw {r['raw_updates_per_s']:.1f}  rllib {r['rllib_updates_per_s']:.1f}  "
                  f"ratio {r['updates_ratio']:.3f} | env steps/s raw {r['raw_env_steps_per_s']:.1f}  "
                  f"rllib {r['rllib_env_steps_per_s']:.1f}  ratio {r['env_steps_ratio']:.3f}", flush=True)
        lat = results["gru"]
        print(f"decision latency (GRU + actor, {lay.n_uavs} UAVs, batch 1, 1 thread): {lat['policy_decision_us']:.0f} us; "
              f"windowed pattern match ({lat['candidates_windowed']} candidates): {lat['windowed_match_us']:.0f} us; "
              f"exhaustive match ({lat['candidates_exhaustive']} candidates): {lat['exhaustive_match_us']:.0f} us; "
              f"2D dish: windowed ({lat['candidates_windowed_2d']}) {lat['windowed_match_2d_us']:.0f} us, "
              f"exhaustive ({lat['candidates_exhaustive_2d']}) {lat['exhaustive_match_2d_us']:.0f} us")
    finally:
        ray.shutdown()
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return results


if __name__ == "__main__":
    main()
