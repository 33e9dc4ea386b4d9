"""GRU-TD3 throughput against references measured in the same process (issue 20).

Prints, per net size (256-256 and 64-64; batch 256, centralized, GRU 64; the 1D dish with 2 UAVs as its
YAML is written, or ``--env``/``--n-uavs``/``--setting``: e.g. the 2D 3-UAV dish as Table I trains it,
``--env parabolic_2d --n-uavs 3 --setting project``):

* ``update vs arithmetic limit: N.Nx`` -- the time of one TD3 update as training runs it
  (``TD3._run_updates``: buffer draw, ``learner_group.update``, the Learner's update; without the Ŝ cache of
  ``policies/state_cache.py``, so that the GRU's forward pass counted below is done) over its FLOPs
  (counted analytically: every matrix product of the GRU featurization of both blocks, the target actor
  and target critics, the critic step, every ``policy_delay``-th actor step, forward and backward; the
  element-wise work, Adam and Polyak are left out) at this core's sgemm rate (``torch.mm`` of 256 x 256
  by 256 x 256, timed in every round right beside the update);
* ``updates/s vs raw TD3 (same nets): N.Nx`` -- against a minimal PyTorch TD3 update written the way
  Fujimoto's reference code is (two separate critic MLPs, ``torch.optim.Adam`` defaults, the actor loss
  through Q1 with the critic's weight gradients computed and discarded, Polyak in a Python loop over
  ``param.data``), with the same GRU featurization, the same nets and weights and the same buffer rows;
* ``end-to-end env steps/s vs the previous default: N.Nx`` -- ``Algorithm.train()`` of each setting
  against the previous default (256-256, one update per env step, one env, two separate critics, eager:
  ``TD3Config.batched_critics=False``), both built in this process;
* with ``--compile``: the raw update with ``torch.compile``'d nets, its compile time and speed.

Every measurement runs in interleaved rounds (the order of the sides alternates), each side timed in wall
and process-CPU time; figures are medians over rounds with the p10-p90 spread of the per-round values.
torch runs on **1 thread** (``torch.set_num_threads(1)``, as training does by default); the replay buffers
hold at most 100k rows (up to 9 algorithms live in the process at once).

    .venv/bin/python benchmarks/bench_td3.py [--rounds 7] [--updates 40] [--steps 1000] [--quick] [--json F]
        [--env NAME --n-uavs N --setting project] [--skip-update --settings 2 5]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import time

import numpy as np
import torch

from rllib_depoint.policies import make_algorithm_config
from rllib_depoint.policies.nets import mlp

SCENARIO = "env/parabolic_1d.yaml"
POLICY = "policies/centralized.yaml"
SIZES = ([256, 256], [64, 64])


# ------------------------------------------------------------------------------------------ references
class RawTD3:
    """A minimal TD3 update in the style of Fujimoto's reference implementation (TD3.py), with the
    project's GRU featurization in front (a copy of the trained algorithm's GRU and normalizer)."""

    def __init__(self, team, hidden, batch: int, compile_nets: bool = False):
        self.est = copy.deepcopy(team.estimator)
        self.feat = copy.deepcopy(team.featurizer)
        sd, ad = team.featurizer.state_dim, sum(a.nets[0][-2].out_features for a in team.actors)
        self.actor = mlp(sd, hidden, ad, torch.nn.Tanh())
        self.q1, self.q2 = mlp(sd + ad, hidden, 1), mlp(sd + ad, hidden, 1)
        self.actor_t, self.q1_t, self.q2_t = (copy.deepcopy(m) for m in (self.actor, self.q1, self.q2))
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.critic_opt = torch.optim.Adam(list(self.q1.parameters()) + list(self.q2.parameters()), lr=3e-4)
        self.batch, self.it = batch, 0
        self.f_actor, self.f_q1, self.f_q2, self.f_est = self.actor, self.q1, self.q2, self.est
        if compile_nets:
            self.f_actor, self.f_q1, self.f_q2, self.f_est = (
                torch.compile(m) for m in (self.actor, self.q1, self.q2, self.est))

    def update(self, rows) -> None:
        obs, nobs = torch.as_tensor(rows["obs"]), torch.as_tensor(rows["new_obs"])
        act, rew = torch.as_tensor(rows["actions"]), torch.as_tensor(rows["rewards"])
        not_done = 1.0 - torch.as_tensor(rows["terminateds"])
        self.it += 1
        with torch.no_grad():
            both = torch.cat([obs, nobs], 0)
            st = self.feat(both, self.f_est(both))
            s, s2 = st[: self.batch], st[self.batch:]
            noise = (torch.randn_like(act) * 0.2).clamp(-0.5, 0.5)
            a2 = (self.actor_t(s2) + noise).clamp(-1.0, 1.0)
            sa2 = torch.cat([s2, a2], 1)
            y = rew + not_done * 0.99 * torch.min(self.q1_t(sa2), self.q2_t(sa2)).squeeze(-1)
        sa = torch.cat([s, act], 1)
        loss = torch.nn.functional.mse_loss(self.f_q1(sa).squeeze(-1), y) + \
            torch.nn.functional.mse_loss(self.f_q2(sa).squeeze(-1), y)
        self.critic_opt.zero_grad()
        loss.backward()
        self.critic_opt.step()
        if self.it % 2 == 0:
            actor_loss = -self.f_q1(torch.cat([s, self.f_actor(s)], 1)).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            for net, tgt in ((self.q1, self.q1_t), (self.q2, self.q2_t), (self.actor, self.actor_t)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.data.copy_(0.005 * p.data + 0.995 * tp.data)


def update_flops(algo) -> float:
    """Matrix-product FLOPs of one TD3 update (see the module docstring), from the algorithm's own nets."""
    team = algo.learner_group._learner._team
    b, delay = int(algo.config.train_batch_size_per_learner), int(algo.config.policy_delay)

    def mlp_dims(net):
        return [(m.in_features, m.out_features) for m in net if isinstance(m, torch.nn.Linear)]

    def fwd(dims, rows):
        return sum(2.0 * rows * i * o for i, o in dims)

    def bwd(dims, rows, input_grad):  # dW of every layer; dX of every layer but the first unless needed
        return fwd(dims, rows) + fwd(dims[1:], rows) + (fwd(dims[:1], rows) if input_grad else 0.0)

    actor = [d for a in team.actors for d in mlp_dims(a.nets[0])]
    w = team.critic.weights if hasattr(team.critic, "weights") else None
    critic = [(int(x.shape[2]), int(x.shape[1])) for x in w] if w is not None else mlp_dims(team.critic.q1)
    flops = 0.0
    if team.estimator is not None:
        g = team.estimator.gru
        h, rows = algo._layout.horizon, 2 * b
        flops += rows * h * (2.0 * 3 * g.hidden_size * (g.input_size + g.hidden_size) + 2.0 * g.hidden_size *
                             team.estimator.head.out_features)
    flops += fwd(actor, b) + 2 * fwd(critic, b)                        # target actor, both target critics
    flops += 2 * (fwd(critic, b) + bwd(critic, b, input_grad=False))   # critic step, both critics
    # actor step: actor forward, Q1 forward, Q1 backward to the action (no weight gradient), actor backward
    flops += (fwd(actor, b) + fwd(critic, b) + (fwd(critic, b)) + bwd(actor, b, input_grad=False)) / delay
    return flops


def sgemm_seconds(n_calls: int = 100) -> float:
    """Seconds per FLOP of a 256 x 256 by 256 x 256 sgemm on this thread (one block of calls)."""
    x, y = torch.randn(256, 256), torch.randn(256, 256)
    t = time.perf_counter()
    for _ in range(n_calls):
        torch.mm(x, y)
    return (time.perf_counter() - t) / (n_calls * 2.0 * 256 ** 3)


# ------------------------------------------------------------------------------------------ timing
def spread(values) -> dict:
    v = np.asarray(values, float)
    p10, med, p90 = np.percentile(v, [10, 50, 90])
    return {"median": float(med), "p10": float(p10), "p90": float(p90), "n": int(v.size)}


def timed(fn) -> dict:
    w, c = time.perf_counter(), time.process_time()
    units = fn()
    return {"units": units, "wall_s": time.perf_counter() - w, "cpu_s": time.process_time() - c}


def interleaved(sides: dict, rounds: int) -> dict:
    names, out = list(sides), {n: [] for n in sides}
    for r in range(rounds):
        for n in (names if r % 2 == 0 else names[::-1]):
            out[n].append(timed(sides[n]))
    return out


def rate(rec, clock="wall"):
    return [x["units"] / max(x[f"{clock}_s"], 1e-12) for x in rec]


def _fmt(s: dict, d: int = 2) -> str:
    return f"{s['median']:.{d}f} (p10-p90 {s['p10']:.{d}f}-{s['p90']:.{d}f})"


# ------------------------------------------------------------------------------------------ algorithms
def build(hidden, steps: int, warmup: int, upe: float | None = 1.0, envs: int | None = 1,
          batched: bool | None = None, gru: int | None = None, scenario=SCENARIO, vectorize: str | None = None,
          cache: bool = True):
    """An algorithm past its warm-up; ``hidden``/``upe``/``envs``/``gru`` None: the policy YAML's own;
    ``vectorize``: RLlib's ``gym_env_vectorize_mode`` for the team env (None: the project's); ``cache``: the
    update's Ŝ cache (``TD3Config.cache_estimated_states``)."""
    pinned = {"td3.hidden": None if hidden is None else list(hidden), "td3.updates_per_env_step": upe,
              "env_runners.num_envs_per_env_runner": envs, "estimator.hidden": gru}
    cfg = make_algorithm_config(scenario, POLICY, seed=0, env_steps_per_iteration=steps,
                                **{k: v for k, v in pinned.items() if v is not None},
                                **{"td3.warmup_steps": warmup, "td3.buffer_capacity": 100_000})
    cfg.training(batched_critics=batched, cache_estimated_states=cache)
    if vectorize is not None:  # the code before 2026-12-25 pm: gymnasium's sync loop, S-hat for every draw
        cfg.env_runners(gym_env_vectorize_mode=vectorize)
        cfg.training(cache_estimated_states=False)
    algo = cfg.build_algo()
    while algo._td3["env_steps"] < warmup + steps:  # warm-up, normalizer fit, GRU pre-training, one round
        algo.train()
    return algo


def env_steps(algo) -> int:
    before = algo._td3["env_steps"]
    algo.train()
    return algo._td3["env_steps"] - before


def updates(algo, n: int) -> int:
    algo._run_updates(n)
    return n


def raw_updates(raw: RawTD3, algo, n: int) -> int:
    for _ in range(n):
        raw.update(algo._buffer.sample(raw.batch))
    return n


def bench_update(hidden, args) -> dict:
    # without the Ŝ cache: in this loop the iteration never ends, so the cache would serve every row and the
    # GRU's FLOPs counted in update_flops would not be done (its end-to-end effect is in bench_end_to_end)
    algo = build(hidden, 200, 1000, scenario=args.scenario, cache=False)
    team = algo.learner_group._learner._team
    raw = RawTD3(team, hidden, int(algo.config.train_batch_size_per_learner))
    flops = update_flops(algo)
    sides = {"update": lambda: updates(algo, args.updates), "raw": lambda: raw_updates(raw, algo, args.updates),
             "sgemm": lambda: 1.0 / sgemm_seconds()}
    rec = interleaved(sides, args.rounds)
    limit = [(u["wall_s"] / u["units"]) / (flops / g["units"]) for u, g in zip(rec["update"], rec["sgemm"])]
    # the same in CPU time (the update's over the sgemm block's), less exposed to waits for a core
    limit_cpu = [(u["cpu_s"] / u["units"]) / (flops * g["cpu_s"] / (g["units"] * g["wall_s"]))
                 for u, g in zip(rec["update"], rec["sgemm"])]
    out = {"hidden": hidden, "mflop_per_update": flops / 1e6, "rounds": rec,
           "sgemm_gflops": spread([g["units"] / 1e9 for g in rec["sgemm"]]),
           "update_ms": spread([1e3 * u["wall_s"] / u["units"] for u in rec["update"]]),
           "raw_ms": spread([1e3 * u["wall_s"] / u["units"] for u in rec["raw"]]),
           "vs_limit": spread(limit), "vs_limit_cpu": spread(limit_cpu),
           "vs_raw": spread([a / b for a, b in zip(rate(rec["update"]), rate(rec["raw"]))]),
           "vs_raw_cpu": spread([a / b for a, b in zip(rate(rec["update"], "cpu"), rate(rec["raw"], "cpu"))])}
    if args.compile and hidden == SIZES[-1]:  # the small nets, where per-op overhead could matter
        try:
            t = time.perf_counter()
            comp = RawTD3(team, hidden, raw.batch, compile_nets=True)
            raw_updates(comp, algo, 3)  # compiles forward and backward graphs
            out["compile_s"] = time.perf_counter() - t
            crec = interleaved({"eager": lambda: raw_updates(raw, algo, args.updates),
                                "compiled": lambda: raw_updates(comp, algo, args.updates)}, args.rounds)
            out["compiled_over_eager"] = spread([a / b for a, b in zip(rate(crec["compiled"]), rate(crec["eager"]))])
        except Exception as exc:  # noqa: BLE001 - a compiler that fails here is a result too
            out["compile_error"] = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            print(f"torch.compile failed: {out['compile_error']}", flush=True)
    algo.stop()
    return out


#: name -> (hidden, updates per env step, envs per EnvRunner, batched critics (None: by width), GRU hidden, RLlib's
#: vectorisation of the team env); hidden, updates, envs and GRU None: the shipped policy YAML's
#: (policies/centralized.yaml); vectorisation None: the project's (env/vector.py, with Ŝ cached per buffer row,
#: state_cache.py), "sync": gymnasium's loop over one-env copies and Ŝ for every draw (the code before 2026-12-25 pm)
SETTINGS = {
    "previous default (256-256, 1.0, 1 env, GRU 64, separate critics)": ([256, 256], 1.0, 1, False, 64, "sync"),
    "256-256, 1.0, 1 env, GRU 64, batched critics": ([256, 256], 1.0, 1, True, 64, None),
    "shipped default (policies/centralized.yaml)": (None, None, None, None, None, None),
    "64-64, 1.0, 1 env, GRU 64": ([64, 64], 1.0, 1, None, 64, None),
    "64-64, 0.25, 1 env, GRU 64": ([64, 64], 0.25, 1, None, 64, None),
    "64-64, 0.25, 4 envs, GRU 64": ([64, 64], 0.25, 4, None, 64, None),
    "256-256, 0.25, 4 envs, GRU 64": ([256, 256], 0.25, 4, None, 64, None),
    "shipped default, before 2026-12-25 pm (sync vector env, no S-hat cache)": (None, None, None, None, None, "sync"),
}


def bench_end_to_end(args) -> dict:
    names = args.settings or list(SETTINGS)
    algos = {name: build(h, args.steps, 1000, upe, envs, bat, gru, args.scenario, mode)
             for name, (h, upe, envs, bat, gru, mode) in SETTINGS.items() if name in names}
    rec = interleaved({n: (lambda a=a: env_steps(a)) for n, a in algos.items()}, args.rounds)
    prev = next(iter(SETTINGS))
    out = {"rounds": rec}
    for name in algos:
        out[name] = {"steps_per_s": spread(rate(rec[name])), "steps_per_cpu_s": spread(rate(rec[name], "cpu")),
                     "vs_previous": spread([a / b for a, b in zip(rate(rec[name]), rate(rec[prev]))]),
                     "vs_previous_cpu": spread([a / b for a, b in zip(rate(rec[name], "cpu"),
                                                                      rate(rec[prev], "cpu"))])}
    for a in algos.values():
        a.stop()
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=7, help="interleaved rounds per measurement (default 7)")
    p.add_argument("--updates", type=int, default=40, help="TD3 updates per side and round (default 40)")
    p.add_argument("--steps", type=int, default=1000,
                   help="env steps per setting and round, a multiple of 200 (default 1000: one episode)")
    p.add_argument("--compile", action="store_true", help="also time the raw update with torch.compile'd nets")
    p.add_argument("--skip-end-to-end", action="store_true", help="only the update figures")
    p.add_argument("--skip-update", action="store_true", help="only the end-to-end figures")
    p.add_argument("--quick", action="store_true", help="tiny run for smoke tests")
    p.add_argument("--json", help="write the figures (and every round) to this file")
    p.add_argument("--env", default=SCENARIO, help=f"scenario YAML or shipped name (default {SCENARIO}, as written)")
    p.add_argument("--n-uavs", type=int, default=None, help="override geometry.n_uavs")
    p.add_argument("--setting", default="none", help="measurement-system setting over --env (default none: the "
                                                     "YAML as written; project: as the Table I rows train)")
    p.add_argument("--settings", type=int, nargs="+", default=None,
                   help="end to end: only these SETTINGS, by index (0: the previous default, always kept; "
                        f"default all: {'; '.join(f'{i} {n}' for i, n in enumerate(SETTINGS))})")
    args = p.parse_args(argv)
    from rllib_depoint.experiments.scenario_input import load_checked_scenario
    from rllib_depoint.resources import resolve

    env = args.env if os.path.isfile(args.env) else str(resolve(args.env, "scenario"))
    args.scenario = load_checked_scenario(env, args.setting, args.n_uavs)
    if args.settings is not None:
        names = list(SETTINGS)
        args.settings = [names[0]] + [names[i] for i in args.settings if i != 0]
    if args.quick:
        args.rounds, args.updates, args.steps = 3, 10, 200
    import ray

    torch.set_num_threads(1)
    load0 = os.getloadavg()
    print(f"bench_td3: {args.rounds} interleaved rounds, torch {torch.__version__} on 1 thread "
          f"(torch.set_num_threads(1)), python {platform.python_version()}, {os.cpu_count()} CPUs, load average "
          f"{load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f} (1 / 5 / 15 min)", flush=True)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    res = {"args": {k: v for k, v in vars(args).items() if k != "scenario"}, "load_start": load0}
    try:
        for hidden in () if args.skip_update else SIZES:
            r = bench_update(hidden, args)
            tag = "-".join(map(str, hidden))
            res[f"update_{tag}"] = r
            print(f"[{tag}] update {_fmt(r['update_ms'])} ms for {r['mflop_per_update']:.0f} MFLOP; sgemm "
                  f"{_fmt(r['sgemm_gflops'], 1)} GFLOP/s; raw TD3 {_fmt(r['raw_ms'])} ms", flush=True)
            print(f"[{tag}] update vs arithmetic limit: {r['vs_limit']['median']:.1f}x "
                  f"(p10-p90 {r['vs_limit']['p10']:.1f}-{r['vs_limit']['p90']:.1f}; CPU {_fmt(r['vs_limit_cpu'], 1)})",
                  flush=True)
            print(f"[{tag}] updates/s vs raw TD3 (same nets): {r['vs_raw']['median']:.1f}x "
                  f"(p10-p90 {r['vs_raw']['p10']:.2f}-{r['vs_raw']['p90']:.2f}; CPU {_fmt(r['vs_raw_cpu'])})",
                  flush=True)
            if "compile_s" in r:
                print(f"[{tag}] torch.compile'd raw update / eager: {_fmt(r['compiled_over_eager'])} updates/s; "
                      f"compile {r['compile_s']:.0f} s", flush=True)
        if not args.skip_end_to_end:
            e = bench_end_to_end(args)
            res["end_to_end"] = e
            for name in (n for n in SETTINGS if n in e):
                m = e[name]
                print(f"[{name}] env steps/s {_fmt(m['steps_per_s'], 0)}; end-to-end env steps/s vs the previous "
                      f"default: {m['vs_previous']['median']:.1f}x (p10-p90 {m['vs_previous']['p10']:.2f}-"
                      f"{m['vs_previous']['p90']:.2f}; CPU {_fmt(m['vs_previous_cpu'])})", flush=True)
    finally:
        ray.shutdown()
    res["load_end"] = os.getloadavg()
    print("load average at the end: " + " / ".join(f"{x:.1f}" for x in res["load_end"]))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1, default=str)
    return res


if __name__ == "__main__":
    main()
