"""A trained policy in a safe format: ``policy.safetensors`` (weights) + ``policy.json`` (how to rebuild).

``export_policy(source, folder)`` writes the acting part of a GRU-TD3 policy -- per acting module (one for
the centralized structure, one per UAV for ctde_joint / ctde_local) its GRU estimator, the state
featurizer's normalisation buffers and the tanh actor(s) -- and ``load_policy(folder)`` rebuilds the torch
modules from the JSON and loads the weights.  Loading never unpickles: safetensors is a flat tensor format,
the JSON is plain data, and no RLlib checkpoint is opened (the critic, target nets, optimizer state and
replay buffer are not part of the export).  Training writes this export into every checkpoint
(``<checkpoint>/policy``), so it is covered by the checkpoint's hash manifest; the registry
(``rllib_depoint.tracking.registry``) and the ONNX export (``rllib_depoint.policies.onnx_export``) work from it.

Folder layout::

    policy.json          format, format_version, layout, structure, modules (hidden sizes, action dims,
                         input indices), estimator settings, action mode, scenario (full) and its summary,
                         sha256 of the weights file
    policy.safetensors   tensors named ``m<i>.estimator.*``, ``m<i>.featurizer.*``, ``m<i>.actor.*``

Actions are in [-1, 1] per UAV and axis (see ``action`` in the JSON: ``step`` mode moves a UAV by
``action * max_step_deg``; ``offset`` mode places it at ``estimate + action * offset_range_deg`` around
the latest measurement, on the CRB formation if ``base`` is ``crb``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..config_utils import read_format_json
from ..errors import UserInputError
from ..outputs import sha256_file
from .export_meta import check_policy_meta, scenario_summary
from .nets import Actors, GRUEstimator, StateFeaturizer

FORMAT = "depoint-policy"
FORMAT_VERSION = 1
JSON_NAME = "policy.json"
WEIGHTS_NAME = "policy.safetensors"
_PARTS = ("estimator", "featurizer", "actor")


class ActingModule(nn.Module):
    """What one acting RLModule does at inference time (estimator -> featurizer -> actor), as plain torch.

    Rebuilt from the JSON's module config with the same classes (``nets.py``) the RLModules use, so the
    same weights give the same numbers.  ``model_config`` mirrors the RLModule's (layout, hidden,
    estimator, action_dim, input_index), which lets a loaded policy be exported again.
    """

    def __init__(self, model_config: dict[str, Any]):
        super().__init__()
        # lazy: pulls RLlib (rl_modules); loading an exported policy needs torch only
        from .rl_modules import layout_from  # the one reading of a module config's layout

        self.model_config = model_config
        self.layout = layout_from(model_config)
        est = model_config["estimator"]
        use_gru = est["kind"] == "gru"
        self.estimator = GRUEstimator(self.layout, int(est["hidden"]), int(est["num_layers"])) if use_gru else None
        self.featurizer = StateFeaturizer(self.layout, use_gru=use_gru, use_rate=bool(est["use_rate"]))
        state_dim = self.featurizer.state_dim
        index = model_config.get("input_index") or list(range(state_dim))
        self.actor = Actors(state_dim, [list(map(int, index))], [int(model_config["action_dim"])],
                            list(map(int, model_config["hidden"])))

    def featurize(self, obs: torch.Tensor):
        est = None if self.estimator is None else self.estimator(obs)
        return self.featurizer(obs, est), est


def _acting_modules(source) -> tuple[list, str]:
    """(acting modules in UAV order, structure) of a live TD3 algorithm or an ``InferencePolicy``."""
    # lazy: pulls RLlib; only exporting a live algorithm or checkpoint needs it
    from .inference import InferencePolicy, _acting, learner_modules
    from .rl_modules import TD3TorchRLModule

    if hasattr(source, "learner_group"):  # a live algorithm: the learner's current modules
        return _acting(learner_modules(source)), str(source.config.structure)
    if isinstance(source, InferencePolicy):
        mods = list(source.modules)
        structure = getattr(source, "structure", None)
        if structure is None:
            if len(mods) == 1 and isinstance(mods[0], TD3TorchRLModule):
                structure = "centralized"
            else:
                structure = "ctde_local" if mods[0].model_config.get("input_index") else "ctde_joint"
        return mods, structure
    raise TypeError(f"export_policy: expected a TD3 algorithm or an InferencePolicy, got {type(source).__name__}")


def _layout_summary(lay) -> dict[str, Any]:
    """The block's shape and where the measurement sits: what a consumer of the export needs."""
    return {"n_uavs": int(lay.n_uavs), "dims": int(lay.dims), "n_features": int(lay.n_features),
            "horizon": int(lay.horizon), "estimate_at": None if lay.estimate_at is None else int(lay.estimate_at)}


def _module_config(m) -> dict[str, Any]:
    mc = m.model_config
    return {
        "layout": json.loads(json.dumps(dict(mc["layout"]))),  # as the RLModule's config holds it
        "hidden": [int(h) for h in mc["hidden"]],
        "estimator": json.loads(json.dumps(dict(mc["estimator"]))),
        "action_dim": int(mc["action_dim"]),
        "input_index": None if mc.get("input_index") is None else [int(i) for i in mc["input_index"]],
    }


def export_policy(source, folder: str | Path, *, scenario: Any = None, policy_name: str | None = None) -> Path:
    """Write ``policy.safetensors`` + ``policy.json`` of ``source`` (a TD3 algorithm or an InferencePolicy)
    into ``folder`` (created; it must not hold another export).  ``scenario`` (a ScenarioConfig or its
    dict) is taken from the algorithm's config when not given; an InferencePolicy loaded by
    ``load_policy`` carries its own.  Returns the folder."""
    from safetensors.torch import save_file

    folder = Path(folder)
    modules, structure = _acting_modules(source)
    if scenario is None:
        if hasattr(source, "config") and hasattr(source.config, "scenario_config"):
            scenario = source.config.scenario_config()
        elif getattr(source, "meta", None) is not None:
            scenario = source.meta.get("scenario")
    if scenario is not None and hasattr(scenario, "model_dump"):
        scenario = scenario.model_dump(mode="json")
    tensors: dict[str, torch.Tensor] = {}
    for i, m in enumerate(modules):
        for part in _PARTS:
            sub = getattr(m, part)
            if sub is None:
                continue
            for k, v in sub.state_dict().items():
                tensors[f"m{i}.{part}.{k}"] = v.detach().to("cpu").clone().contiguous()
    mconfs = [_module_config(m) for m in modules]
    first = mconfs[0]
    meta: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "structure": structure,
        "layout": _layout_summary(modules[0].layout),
        "estimator": first["estimator"],
        "modules": mconfs,
        "action": None if scenario is None else dict(scenario["action"], max_step_deg=scenario["geometry"]["max_step_deg"]),
        "scenario_summary": None if scenario is None else scenario_summary(scenario),
        "scenario": scenario,
        "policy": {"name": policy_name or structure, "structure": structure},
        # the actor gate chosen on validation episodes (experiments/residual_gate.py); 1: the actor as trained
        "residual_scale": float(getattr(source, "residual_scale", 1.0)),
        # the measurement gate: 0 reports the Kalman tracker's estimate the GRU refines, 1 the GRU's
        "estimate_scale": float(getattr(source, "estimate_scale", 1.0)),
        "output": "actions in [-1, 1], (E, n_uavs * dims), UAV-major; see the module docstring for degrees",
    }
    folder.mkdir(parents=True, exist_ok=True)
    if (folder / JSON_NAME).exists() or (folder / WEIGHTS_NAME).exists():
        raise UserInputError(f"export_policy: {str(folder)!r} already holds a policy export")
    weights = folder / WEIGHTS_NAME
    save_file(tensors, str(weights), metadata={"format": FORMAT, "format_version": str(FORMAT_VERSION)})
    meta["weights"] = {"file": WEIGHTS_NAME, "sha256": sha256_file(weights), "tensors": len(tensors)}
    tmp = folder / (JSON_NAME + ".tmp")
    tmp.write_text(json.dumps(meta, indent=1))
    os.replace(tmp, folder / JSON_NAME)
    return folder


def is_policy_folder(path: str | Path) -> bool:
    p = Path(path)
    return (p / JSON_NAME).is_file() and (p / WEIGHTS_NAME).is_file()


def read_policy_meta(folder: str | Path) -> dict[str, Any]:
    """The export's JSON, checked for format and version (``UserInputError`` naming the problem)."""
    folder = Path(folder)
    path = folder / JSON_NAME
    if not path.is_file():
        raise UserInputError(f"{str(folder)!r} is not an exported policy (no {JSON_NAME})")
    meta = read_format_json(path, FORMAT, FORMAT_VERSION, "depoint policy export", "; export it again")
    for key in ("structure", "modules", "weights"):
        if key not in meta:
            raise UserInputError(f"{path}: field {key!r} missing")
    check_policy_meta(meta, path)  # every field typed, before anything reads or copies it (ONNX metadata)
    return meta


def load_policy(folder: str | Path, num_threads: int | None = 1):
    """``InferencePolicy`` rebuilt from an export folder (no pickle, no RLlib).  The returned policy has
    ``meta`` (the JSON) and ``structure`` attributes.  ``UserInputError`` for a missing, foreign, modified
    or inconsistent export."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    # lazy: pulls RLlib (inference); read_policy_meta and is_policy_folder need torch only
    from .inference import InferencePolicy, checked_residual_scale

    folder = Path(folder)
    meta = read_policy_meta(folder)
    weights = folder / meta["weights"].get("file", WEIGHTS_NAME)
    if not weights.is_file():
        raise UserInputError(f"{str(folder)!r}: weights file {weights.name} missing")
    if meta["weights"].get("sha256") and sha256_file(weights) != meta["weights"]["sha256"]:
        raise UserInputError(f"{weights}: differs from the sha256 in {JSON_NAME} (modified or truncated)")
    try:
        tensors = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as exc:
        raise UserInputError(f"{weights}: not a readable safetensors file ({exc})") from None
    modules = []
    try:
        for i, mc in enumerate(meta["modules"]):
            m = ActingModule(mc)
            for part in _PARTS:
                sub = getattr(m, part)
                if sub is None:
                    continue
                prefix = f"m{i}.{part}."
                sub.load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)},
                                    strict=True)
            modules.append(m)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise UserInputError(f"{str(folder)!r}: the weights do not match the modules its {JSON_NAME} "
                             f"describes ({str(exc).splitlines()[0]})") from None
    expected = {f"m{i}.{part}." for i in range(len(modules)) for part in _PARTS}
    stray = sorted(k for k in tensors if not any(k.startswith(p) for p in expected))
    if stray:
        raise UserInputError(f"{weights}: tensors not described by {JSON_NAME}: {stray[:3]}")
    lay = modules[0].layout
    policy = InferencePolicy(modules, lay.n_uavs, lay.dims, num_threads=num_threads)
    # older exports have no gate: the actor as trained
    policy.residual_scale = checked_residual_scale(meta.get("residual_scale", 1.0), folder / JSON_NAME, "residual_scale")
    policy.estimate_scale = checked_residual_scale(meta.get("estimate_scale", 1.0), folder / JSON_NAME, "estimate_scale")
    policy.meta = meta
    policy.structure = meta["structure"]
    return policy
