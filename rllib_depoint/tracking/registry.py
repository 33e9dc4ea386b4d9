"""The MLflow model registry of trained policies: one registered model per antenna and scenario.

``register_run(run)`` (``depoint register <run>``) logs the run's safe policy export (``<checkpoint>/policy``:
safetensors + JSON) as an MLflow pyfunc model defined from code (``pyfunc_model.py``, nothing pickled),
registers it as a new version of ``depoint-<scenario>-<dims>d-<N>uav`` and tags it (AUT, dims, number of
UAVs, structure, setting, the standard evaluation's RMSE and its per-episode scores).  Whether the alias
``champion`` moves is the pure rule of ``champion.py``: only when the paired per-episode difference
(new - champion, on the same standard episodes) is below zero by more than its standard error.

Standard evaluation: ``STANDARD_EPISODES`` (100) episodes on the validation seeds (``evaluation/seeds.py``
VALIDATION, never the test seeds Table I reports), the policy acting on the scenario's physics; the score
is the per-episode RMSE of the measurement the policy delivers, as ``depoint evaluate`` reports it (its
``policy_gru`` row: the GRU's estimate with the run's gate applied -- the tracker's estimate where the
gate chose it); a policy without a GRU (the no-GRU ablation) delivers the pattern match, which is then
its score.  The per-step match RMSE with the policy's formation (Table I's "ours (match)") is tagged
beside it (``depoint.match_rmse_deg``), never used to choose.  A champion scored under another protocol
(other episodes, seeds, scenario physics or metric), or without per-episode scores, is evaluated again
on the new version's episodes before the two are compared.

Crash safety: the version is created, then tagged, then the alias is moved, last.  If any step fails,
the half-made version (and a registered model this call created, and its MLflow run) is deleted again, so
the registry is as it was; a process killed between two steps leaves at worst an untagged version that
is not the champion.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata as md
import json
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..env import BatchedDepointEnv, load_scenario
from ..errors import UserInputError
from ..evaluation.conditions import PolicyController
from ..evaluation.rollout import run_episodes
from ..evaluation.seeds import VALIDATION
from ..experiments.registered_policy import (  # noqa: F401 (downloaded_policy, parse_model_uri: read from here)
    download_policy,
    downloaded_policy,
    is_missing,
    parse_model_uri,
    registry_client,
    resolve_model_version,
)
from ..experiments.run_folder import load_run_policy, read_gate_choice, read_run_config, resolve_run
from ..policies.export import export_policy, is_policy_folder, load_policy, read_policy_meta, scenario_summary
from .champion import CHAMPION, decide, format_scores, parse_scores

STANDARD_EPISODES = 100
#: the score's name in the protocol tag: a champion scored under another metric is evaluated again
METRIC = "measurement_rmse_deg"
EXPERIMENT = "depoint/registry"
T = "depoint."  # tag prefix
_NAME_OK = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
#: what the served model needs at import time (pinned to this environment's versions)
_RUNTIME = ("mlflow", "torch", "numpy", "safetensors", "ray", "gymnasium", "pydantic", "PyYAML", "scipy", "rich",
            "psutil")


def validation_seed_base() -> int:
    """The first validation seed (``evaluation/seeds.py``): the standard episodes' seeds start there."""
    return int(VALIDATION.start)


# ------------------------------------------------------------------------------------------ names, URIs
def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def model_name_for(scenario: dict[str, Any]) -> str:
    """``depoint-<scenario name>[-<dims>d]-<N>uav``, e.g. ``depoint-parabolic-1d-2uav``."""
    dims, n = int(scenario["geometry"]["dims"]), int(scenario["geometry"]["n_uavs"])
    base = _slug(scenario["name"]) or scenario["aut"]["kind"]
    if f"{dims}d" not in base.split("-"):
        base = f"{base}-{dims}d"
    return f"depoint-{base}-{n}uav"


def check_model_name(name: str) -> str:
    if not _NAME_OK.match(name or ""):
        raise UserInputError(f"--name {name!r}: a registered model name is 1-128 letters, digits, '.', '_' or "
                             f"'-', starting with a letter or digit")
    return name


# -------------------------------------------------------------------------------------- evaluation
_PHYSICS = ("aut", "geometry", "noise", "motion", "reward", "episode")


def _protocol(scenario: dict[str, Any], episodes: int, seed: int) -> str:
    """Identifies the standard evaluation episodes: scenario physics, seeds, count, metric."""
    phys = json.dumps({k: scenario.get(k) for k in _PHYSICS}, sort_keys=True, default=str)
    digest = hashlib.sha256(phys.encode()).hexdigest()[:12]
    return f"{METRIC}:validation:{seed}+{episodes}:physics-{digest}"


def standard_evaluation(policy_folder: Path, episodes: int = STANDARD_EPISODES,
                        physics_of: dict[str, Any] | None = None) -> dict[str, Any]:
    """Score an exported policy on the standard evaluation episodes (see module docstring).

    ``physics_of``: take the physics sections from this scenario instead of the policy's own (to score a
    champion on a new version's episodes); the policy keeps its own action and observation settings."""
    policy = load_policy(policy_folder)
    scen = dict(policy.meta["scenario"])
    if physics_of is not None:
        scen.update({k: physics_of[k] for k in _PHYSICS if k in physics_of})
    cfg = load_scenario(scen)
    seed = validation_seed_base()
    env = BatchedDepointEnv(cfg, num_envs=min(100, episodes), seed=seed)
    stats = run_episodes(env, PolicyController(policy), episodes, seed=seed, with_crb=False)
    # the delivered measurement: the (gated) GRU estimate; the match where the policy has no GRU
    delivered = stats.rmse_deg if stats.own_rmse_deg is None else stats.own_rmse_deg
    return {"rmse_deg": float(np.mean(delivered)), "episode_rmse_deg": [float(x) for x in delivered],
            "measurement": "match" if stats.own_rmse_deg is None else "gru",
            "match_rmse_deg": float(np.mean(stats.rmse_deg)),
            "episodes": int(episodes), "seed": seed, "protocol": _protocol(scen, episodes, seed)}


# ------------------------------------------------------------------------------------------ register
@dataclass
class Registration:
    name: str
    version: str
    rmse_deg: float
    champion: bool
    reason: str
    previous_champion: str | None
    model_uri: str


def pip_requirements() -> list[str]:
    out = []
    for dist in _RUNTIME:
        try:
            v = md.version(dist)
        except md.PackageNotFoundError:
            continue
        v = v.split("+", 1)[0]  # torch 2.13.0+cpu -> 2.13.0 (the CPU wheel index is the installer's choice)
        out.append(f"ray[rllib]=={v}" if dist == "ray" else f"{dist}=={v}")
    return out


def _run_policy_folder(run: str | Path, work: Path) -> tuple[Path, Path, Path, dict]:
    """(policy export folder, checkpoint, run folder, run config) of a run; a checkpoint written before the
    safe export existed is exported from its (manifest-verified) RLlib checkpoint once, into ``work``."""
    ckpt, run_dir = resolve_run(run)
    saved = read_run_config(run_dir / "config.json")
    folder = ckpt / "policy"
    # a gated actor (residual_gate.py) or a checkpoint from before the safe export: exported once into work
    if not is_policy_folder(folder) or read_gate_choice(run_dir, ckpt) != (1.0, 1.0):
        folder = export_policy(load_run_policy(ckpt, run_dir), work / "policy", scenario=saved["scenario"],
                               policy_name=saved["policy"].get("name"))
    return folder, ckpt, run_dir, saved


def _test_rmse(run_dir: Path) -> dict[str, Any] | None:
    """The run's own ``depoint evaluate`` result (test episodes), informative only: never used to pick."""
    path = run_dir / "eval" / "summary.json"
    try:
        rows = json.loads(path.read_text())
        row = next(r for r in rows if r.get("controller") == "policy")
        return {"rmse_deg": float(row["mean_rmse_deg"]), "episodes": int(row["episodes"])}
    except (OSError, ValueError, StopIteration, KeyError, TypeError):
        return None


def _signature_and_example(meta: dict[str, Any]):
    from mlflow.models import ModelSignature
    from mlflow.types.schema import Schema, TensorSpec

    lay = meta["layout"]
    h, f, n = int(lay["horizon"]), int(lay["n_features"]), int(lay["n_uavs"]) * int(lay["dims"])
    sig = ModelSignature(inputs=Schema([TensorSpec(np.dtype(np.float32), (-1, h, f))]),
                         outputs=Schema([TensorSpec(np.dtype(np.float32), (-1, n))]))
    env = BatchedDepointEnv(load_scenario(meta["scenario"]), num_envs=2, seed=validation_seed_base())
    example = np.asarray(env.reset(), dtype=np.float32)  # two real observation blocks (2, H, F)
    return sig, example


def _registry_experiment(client, store: str) -> None:
    """The MLflow experiment the registration runs go to.  With a sqlite store its artifacts live next to
    the database file (``<db folder>/mlruns``), not in whatever folder the command happened to run in."""
    import mlflow

    if client.get_experiment_by_name(EXPERIMENT) is None and store.startswith("sqlite:"):
        db = Path(store.split(":///", 1)[1]).expanduser().resolve()
        client.create_experiment(EXPERIMENT, artifact_location=(db.parent / "mlruns").as_uri())
    mlflow.set_experiment(EXPERIMENT)


def register_run(run: str | Path, name: str | None = None, tracking_uri: str | None = None,
                 episodes: int = STANDARD_EPISODES) -> Registration:
    """Register the run's policy (see module docstring); returns what was done and why."""
    import mlflow
    from mlflow.exceptions import MlflowException

    client, store = registry_client(tracking_uri)
    with tempfile.TemporaryDirectory(prefix="depoint-register-") as tmp:
        work = Path(tmp)
        folder, ckpt, run_dir, saved = _run_policy_folder(run, work)
        meta = read_policy_meta(folder)
        scenario = meta.get("scenario") or saved["scenario"]
        summ = scenario_summary(scenario)
        name = check_model_name(name) if name else model_name_for(scenario)
        static = {T + "aut": summ["aut"], T + "dims": str(summ["dims"]), T + "n_uavs": str(summ["n_uavs"]),
                  T + "scenario": summ["name"]}

        # the registered model, if it exists, must hold policies for the same antenna and geometry
        created_model = False
        try:
            model = client.get_registered_model(name)
            for key, value in static.items():
                have = model.tags.get(key)
                if have is not None and have != value:
                    raise UserInputError(f"registered model {name!r} holds policies with {key}={have!r}; this run "
                                         f"has {value!r}: register it under another --name")
        except MlflowException as exc:
            if not is_missing(exc):
                raise
            model = None

        # standard evaluation of the new policy, and the champion's score on the same episodes
        score = standard_evaluation(folder, episodes)
        champ, champ_scores, champ_note = None, None, ""
        if model is not None:
            with contextlib.suppress(MlflowException):
                champ = client.get_model_version_by_alias(name, CHAMPION)
        if champ is not None:
            if champ.tags.get(T + "eval_protocol") == score["protocol"]:
                champ_scores = parse_scores(champ.tags.get(T + "episode_rmse_deg"))
            if champ_scores is None or len(champ_scores) != len(score["episode_rmse_deg"]):
                champ_folder, _ = download_policy(f"models:/{name}/{champ.version}", work / "champion", store)
                champ_scores = standard_evaluation(champ_folder, episodes, physics_of=scenario)["episode_rmse_deg"]
                champ_note = (" (champion re-evaluated on these episodes: it was scored under another protocol or "
                              "without per-episode scores)")
        # both sides at the precision the tag keeps: the same policy registered again is an exact tie
        decision = decide(parse_scores(format_scores(score["episode_rmse_deg"])),
                          parse_scores(format_scores(champ_scores)) if champ_scores is not None else None,
                          None if champ is None else str(champ.version), champ_note)
        better, reason = decision.moves, decision.reason

        tags = {**static, T + "structure": meta["structure"], T + "setting": summ["setting"],
                T + "action_mode": summ["action_mode"], T + "rmse_deg": f"{score['rmse_deg']:.6f}",
                T + "episode_rmse_deg": format_scores(score["episode_rmse_deg"]),
                T + "measurement": score["measurement"], T + "match_rmse_deg": f"{score['match_rmse_deg']:.6f}",
                T + "eval_protocol": score["protocol"], T + "eval_episodes": str(score["episodes"]),
                T + "eval_seeds": f"validation {score['seed']}..{score['seed'] + score['episodes'] - 1}",
                T + "source_run": str(Path(run_dir).resolve()), T + "checkpoint": Path(ckpt).name,
                T + "format_version": str(meta["format_version"])}
        test = _test_rmse(Path(run_dir))
        if test is not None:
            tags[T + "test_rmse_deg"] = f"{test['rmse_deg']:.6f}"
            tags[T + "test_episodes"] = str(test["episodes"])

        signature, example = _signature_and_example({**meta, "scenario": scenario})
        pkg = work / "code" / "rllib_depoint"  # the package the model's code imports, without caches
        shutil.copytree(Path(__file__).resolve().parents[1], pkg,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        _registry_experiment(client, store)
        mlflow_run, mv = None, None
        try:
            with mlflow.start_run(run_name=f"register {Path(run_dir).name}") as mlflow_run:
                mlflow.set_tags({T + "source_run": tags[T + "source_run"], T + "registered_model": name})
                mlflow.log_metrics({"rmse_deg": score["rmse_deg"], "match_rmse_deg": score["match_rmse_deg"]})
                info = mlflow.pyfunc.log_model(
                    name="policy", python_model=str(Path(__file__).with_name("pyfunc_model.py")),
                    artifacts={"policy": str(folder)}, code_paths=[str(pkg)], signature=signature,
                    input_example=example, pip_requirements=pip_requirements(),
                    metadata={"depoint_policy_format": meta["format_version"]},
                )
            if model is None:
                client.create_registered_model(name, tags=static, description=(
                    f"depoint policies for {summ['name']} ({summ['aut']}, {summ['dims']}D, {summ['n_uavs']} UAVs); "
                    f"input: observation blocks (E, H, F) float32; output: actions in [-1, 1] (E, N*d)"))
                created_model = True
            mv = client.create_model_version(name, source=info.model_uri, run_id=mlflow_run.info.run_id,
                                             model_id=getattr(info, "model_id", None))
            for key, value in tags.items():
                client.set_model_version_tag(name, mv.version, key, value)
            client.set_model_version_tag(name, mv.version, T + "champion_decision", reason)
            if better:
                client.set_registered_model_alias(name, CHAMPION, mv.version)  # last: the one visible switch
        except BaseException:
            # leave the registry as it was: no half-made version, no empty model, no orphan run
            with contextlib.suppress(Exception):
                if mv is not None:
                    client.delete_model_version(name, mv.version)
            with contextlib.suppress(Exception):
                if created_model:
                    client.delete_registered_model(name)
            with contextlib.suppress(Exception):
                if mlflow_run is not None:
                    client.delete_run(mlflow_run.info.run_id)
            raise
        return Registration(name, str(mv.version), score["rmse_deg"], better, reason,
                            None if champ is None else str(champ.version), f"models:/{name}/{mv.version}")
