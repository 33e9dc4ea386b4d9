"""The actor's gate: a learned residual formation acts only as far as it measures better.

The project setting's actor outputs a residual on a classical base formation (``action.base: crb``: the
CRB-optimal formation around the Kalman tracker's prediction).  With a zero residual the policy flies the
Kalman controller's formation, the strongest classical measurement; a residual that TD3 learned from the
reward can still make the measurement worse than that (Table I round 4: 1.02-1.16x the Kalman controller on
8 of 9 rows).  The GRU already has a gate (it replaces the acting estimator only where it measures held-out
episodes better); this is the same rule for the formation: after training, the residual is scaled by each
candidate of ``residual_gate.scales`` on the same **validation** episodes, and the scale whose episodes the
policy measures best (its GRU measurement, or the Kalman filter on its match without a GRU) is kept.

The choice is written to ``<run>/residual_gate.json`` with the checkpoint it was made for, and applied by
every loader of a run's policy (``load_run_policy``: evaluate, export, register).  Test episodes are never
touched.  A run trained on for longer has another checkpoint, so its gate is chosen again.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from ..evaluation import seeds

GATE_FILE = "residual_gate.json"


def applies(scenario) -> bool:
    """Whether a scenario's actions are a residual on a base formation (the only case with a gate)."""
    return scenario.action.mode == "offset" and scenario.action.base != "none"


def select_scale(policy, scenario, scales, episodes: int, num_envs: int = 100) -> dict:
    """Score every candidate scale on validation episodes; returns the gate record (``scale`` the winner)."""
    from ..env import BatchedDepointEnv
    from ..evaluation.rollout import run_episodes
    from .evaluate import PolicyController  # random starts, as the policy trained and the test episodes start

    first = int(seeds.VALIDATION.seeds(episodes)[0])
    env = BatchedDepointEnv(scenario, num_envs=min(num_envs, episodes), seed=first)
    rows = []
    trained = policy.residual_scale
    try:
        for s in sorted({float(x) for x in scales}):
            policy.residual_scale = s
            # without a GRU the policy's measurement is the Kalman filter on its match (Table I's 'ours')
            stats = run_episodes(env, PolicyController(policy), episodes, seed=first, with_crb=False,
                                 with_kalman=not policy.has_estimator)
            score = stats.own_rmse_deg if stats.own_rmse_deg is not None else stats.kalman_rmse_deg
            rows.append({"scale": s, "rmse_deg": float(np.mean(score)), "match_rmse_deg": float(np.mean(stats.rmse_deg))})
    finally:
        policy.residual_scale = trained
    best = min(rows, key=lambda r: (r["rmse_deg"], -r["scale"]))  # ties: the larger residual, the actor as trained
    return {"scale": best["scale"], "split": "validation", "first_episode_seed": first, "episodes": episodes,
            "score": "gru" if policy.has_estimator else "kalman_on_match", "candidates": rows}


def choose_gate(run: Path, checkpoint: Path, settings=None, quiet: bool = False) -> dict | None:
    """Choose and write ``<run>/residual_gate.json`` for ``checkpoint``; None where no gate applies."""
    from ..env import load_scenario
    from ..policies import load_policy_config
    from .train import read_run_config

    run, checkpoint = Path(run), Path(checkpoint)
    saved = read_run_config(run / "config.json")
    scenario = load_scenario(saved["scenario"])
    settings = settings or load_policy_config(saved["policy"]).residual_gate
    if not settings.enabled or not applies(scenario):
        return None
    policy = _load_checkpoint_policy(checkpoint)
    record = {**select_scale(policy, scenario, settings.scales, settings.episodes), "checkpoint": checkpoint.name}
    tmp = run / (GATE_FILE + ".tmp")
    tmp.write_text(json.dumps(record, indent=2))
    os.replace(tmp, run / GATE_FILE)  # never a half-written gate
    if not quiet:
        cands = ", ".join(f"{r['scale']:g}: {r['rmse_deg']:.4f}" for r in record["candidates"])
        print(f"residual gate: scale {record['scale']:g} on {record['episodes']} validation episodes "
              f"({record['score']} RMSE deg by scale: {cands})", flush=True)
    return record


def gate_chosen_for(run: Path, checkpoint: Path) -> bool:
    """Whether ``<run>/residual_gate.json`` was chosen for ``checkpoint`` (a resumed run that trained on
    has a newer checkpoint, so it is chosen again)."""
    try:
        return json.loads((Path(run) / GATE_FILE).read_text()).get("checkpoint") == Path(checkpoint).name
    except (OSError, ValueError, AttributeError):
        return False


def read_gate(run: Path, checkpoint: Path) -> float:
    """The residual scale chosen for ``checkpoint`` of ``run`` (1.0: none chosen, or for another checkpoint)."""
    path = Path(run) / GATE_FILE
    if not path.is_file():
        return 1.0
    try:
        record = json.loads(path.read_text())
        scale, ckpt = record["scale"], record["checkpoint"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UserInputError(f"{path}: unreadable residual gate ({exc}); delete it and choose it again with "
                             f"depoint gate {run}") from None
    from ..policies.inference import checked_residual_scale

    scale = checked_residual_scale(scale, path, "scale")
    return scale if ckpt == Path(checkpoint).name else 1.0


def _load_checkpoint_policy(checkpoint: Path):
    from ..policies import load_inference_policy
    from ..policies.export import is_policy_folder, load_policy

    checkpoint = Path(checkpoint)
    # the checkpoint's safe export (safetensors + JSON) where it has one; older checkpoints unpickle
    return load_policy(checkpoint / "policy") if is_policy_folder(checkpoint / "policy") else load_inference_policy(checkpoint)


def load_run_policy(checkpoint: Path, run: Path):
    """A run's policy as it measures: the checkpoint's actor with the run's residual gate applied."""
    policy = _load_checkpoint_policy(checkpoint)
    policy.residual_scale = read_gate(run, checkpoint)
    return policy


def cmd_gate(args) -> int:
    """``depoint gate RUN``: choose (again) the residual scale of a trained run on validation episodes."""
    from ..config_utils import validate
    from ..policies import load_policy_config
    from ..policies.config import ResidualGateSettings
    from .evaluate import resolve_run
    from .train import read_run_config

    ckpt, run = resolve_run(args.run)
    settings = load_policy_config(read_run_config(run / "config.json")["policy"]).residual_gate
    changes = {k: v for k, v in (("episodes", args.episodes), ("scales", args.scales)) if v is not None}
    settings = validate(ResidualGateSettings, {**settings.model_dump(), **changes, "enabled": True},
                        "depoint gate")
    if choose_gate(run, ckpt, settings) is None:
        raise UserInputError(f"{args.run}: its scenario has no residual formation to gate (needs action.mode "
                             f"offset with a base formation, e.g. --setting project)")
    return 0


def add_gate_parser(sub) -> None:
    from ..argtypes import positive_int

    g = sub.add_parser("gate", help="choose a trained run's residual-formation scale on validation episodes "
                                    "(train does it at the end; this redoes it, e.g. with other candidates)")
    g.add_argument("run", help="run folder (runs/<name>) or a checkpoint inside one")
    g.add_argument("--episodes", type=positive_int, default=None,
                   help="validation episodes per candidate (default: the policy's residual_gate.episodes)")
    g.add_argument("--scales", type=float, nargs="+", default=None,
                   help="candidate scales in [0, 1] (default: the policy's residual_gate.scales)")
    g.set_defaults(func=cmd_gate)
