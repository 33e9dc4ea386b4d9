"""Batch-1 decision latency of the ONNX export (onnxruntime) against the torch policy, in the same process.

A decision is what the flight computer does every step: the GRU's de-pointing estimate and the actions
of all UAVs from one observation block (1, H, F).  Both sides get the same numpy block and return numpy:

* torch: ``InferencePolicy.estimate_deg(obs)`` then ``act(obs)`` (which reuses the GRU pass): the path
  ``depoint evaluate`` runs, loaded with ``load_policy`` from the safe export;
* ONNX: ``InferenceSession.run`` on the file ``depoint export --onnx`` writes (one graph, both outputs).

Both on one thread (``torch.set_num_threads(1)``, onnxruntime intra/inter-op 1).  Rounds alternate
(torch, ONNX, torch, ONNX, ...); each round times ``--calls`` decisions per side and keeps their median;
the reported latencies are medians over rounds and the ratio is the median of the per-round ratios, so a
burst of load from another process on the shared machine does not favour one side.  Before timing, the
outputs are checked equal to 1e-5.

The default policy is the shipped network size (actor/critic 256-256, GRU 64) of the centralized
structure on ``env/parabolic_1d.yaml`` in the project setting, with random weights (latency does not depend
on the values); ``--source`` benchmarks a run folder, checkpoint or exported policy folder instead.

    .venv/bin/python benchmarks/bench_export.py [--structure centralized|ctde_joint|ctde_local]
        [--setting project|paper] [--scenario env/parabolic_1d.yaml] [--source RUN] [--rounds 41] [--calls 200]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import SETTINGS
from rllib_depoint.env.seeds import VALIDATION_SEED_START
from rllib_depoint.policies import make_algorithm_config
from rllib_depoint.policies.export import ActingModule, export_policy, load_policy
from rllib_depoint.policies.inference import InferencePolicy
from rllib_depoint.policies.onnx_export import export_onnx


def synthetic_policy(scenario: str, structure: str, setting: str, folder: Path) -> InferencePolicy:
    """The shipped network sizes with random weights, built from the module configs TD3 would use."""
    scen = load_scenario(scenario, **SETTINGS[setting])
    cfg = make_algorithm_config(scen, f"policies/{structure}.yaml", seed=0)
    if cfg.is_team_structure:
        specs = cfg.team_multi_rl_module_spec(inference_only=True).rl_module_specs
        confs = [specs[k].model_config for k in cfg.actor_module_ids()]
    else:
        confs = [cfg.get_default_rl_module_spec().model_config]
    torch.manual_seed(0)
    modules = [ActingModule(mc) for mc in confs]
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for m in modules:
            for name, t in m.state_dict().items():
                if t.is_floating_point():
                    r = torch.randn(t.shape, generator=g)
                    t.copy_(r.abs() + 0.3 if ("std" in name or "scale" in name) else r * 0.3)
    lay = modules[0].layout
    policy = InferencePolicy(modules, lay.n_uavs, lay.dims)
    policy.structure = structure
    return load_policy(export_policy(policy, folder / "policy", scenario=scen))  # through the safe format


def source_policy(source: str) -> InferencePolicy:
    from rllib_depoint.experiments.run_folder import resolve_run
    from rllib_depoint.policies.export import is_policy_folder

    if is_policy_folder(source):
        return load_policy(source)
    ckpt, _ = resolve_run(source)
    return load_policy(ckpt / "policy")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="env/parabolic_1d.yaml")
    ap.add_argument("--structure", default="centralized", choices=["centralized", "ctde_joint", "ctde_local"])
    ap.add_argument("--setting", default="project", choices=["project", "paper"])
    ap.add_argument("--source", default=None, help="run folder, checkpoint or exported policy folder")
    ap.add_argument("--rounds", type=int, default=41)
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        policy = source_policy(args.source) if args.source else synthetic_policy(
            args.scenario, args.structure, args.setting, tmp)
        torch.set_num_threads(1)
        path = export_onnx(policy, tmp / "policy.onnx")
        so = ort.SessionOptions()
        so.intra_op_num_threads, so.inter_op_num_threads = 1, 1
        sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])

        env = BatchedDepointEnv(load_scenario(policy.meta["scenario"]), num_envs=1, seed=VALIDATION_SEED_START)
        obs = env.reset()
        for _ in range(10):
            obs, *_ = env.step(policy.act(obs))
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        has_est = policy.has_estimator

        def torch_decision():
            est = policy.estimate_deg(obs) if has_est else None
            return policy.act(obs), est

        def onnx_decision():
            return sess.run(None, {"obs": obs})

        a_t, e_t = torch_decision()
        out = onnx_decision()
        max_diff = float(np.abs(out[0] - a_t.reshape(1, -1)).max())
        if has_est:
            max_diff = max(max_diff, float(np.abs(out[1] - e_t).max()))
        assert max_diff <= 1e-5, f"ONNX and torch disagree by {max_diff}"

        for _ in range(300):  # warm-up both
            torch_decision()
            onnx_decision()
        t_med, o_med, ratios = [], [], []
        for _ in range(args.rounds):
            per = {}
            for side, fn in (("torch", torch_decision), ("onnx", onnx_decision)):
                ts = []
                for _ in range(args.calls):
                    t0 = time.perf_counter()
                    fn()
                    ts.append(time.perf_counter() - t0)
                per[side] = statistics.median(ts)
            t_med.append(per["torch"])
            o_med.append(per["onnx"])
            ratios.append(per["torch"] / per["onnx"])
    meta = policy.meta
    res = {
        "policy": args.source or f"{args.scenario} {args.structure} ({args.setting} setting), shipped sizes",
        "structure": meta["structure"], "hidden": meta["modules"][0]["hidden"],
        "gru_hidden": meta["estimator"].get("hidden") if has_est else None,
        "block": [meta["layout"]["horizon"], meta["layout"]["n_features"]],
        "torch_us": round(statistics.median(t_med) * 1e6, 1), "onnx_us": round(statistics.median(o_med) * 1e6, 1),
        "torch_over_onnx": round(statistics.median(ratios), 2),
        "ratio_p10_p90": [round(float(np.percentile(ratios, 10)), 2), round(float(np.percentile(ratios, 90)), 2)],
        "max_abs_diff": max_diff, "rounds": args.rounds, "calls_per_round": args.calls,
        "torch": torch.__version__, "onnxruntime": ort.__version__, "python": platform.python_version(),
    }
    print(json.dumps(res, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
