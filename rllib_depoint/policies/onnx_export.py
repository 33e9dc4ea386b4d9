"""Export for flight: a policy as one ONNX graph (GRU estimator + state featurizer + actor(s)).

``export_onnx(policy, "policy.onnx")`` traces ``PolicyGraph`` with ``torch.onnx.export(dynamo=True)``
(the torch.export-based exporter; needs onnxscript) with a dynamic batch dimension:

* input ``obs``: the raw observation block, float32 (B, H, F) -- the same rows the env emits;
* output ``actions``: float32 (B, n_uavs * dims) in [-1, 1], UAV-major (see ``rllib_depoint.policies.export``
  for the mapping to degrees);
* output ``estimate_deg`` (policies with a GRU): the GRU's de-pointing estimate (B, dims), degrees.

The file's ``metadata_props`` carry ``depoint.policy``: the export's JSON description minus the full
scenario (structure, layout, action mode and scales), so a flight computer can check what it runs.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import torch
from torch import nn

METADATA_KEY = "depoint.policy"


class PolicyGraph(nn.Module):
    """Observation block -> (actions, GRU estimate): what ``InferencePolicy.act`` / ``estimate_deg`` compute."""

    def __init__(self, modules: list, residual_scale: float = 1.0, estimate_scale: float = 1.0):
        super().__init__()
        self.acting = nn.ModuleList(modules)
        self.has_estimator = modules[0].estimator is not None
        self.residual_scale = float(residual_scale)  # the actor gate (InferencePolicy.residual_scale)
        self.estimate_scale = float(estimate_scale)  # the measurement gate (InferencePolicy.estimate_scale)

    def forward(self, obs: torch.Tensor):
        outs, first_est = [], None
        for i, m in enumerate(self.acting):
            state, est = m.featurize(obs)
            if i == 0:
                first_est = est
            outs.append(m.actor(state))
        actions = torch.cat(outs, dim=-1) if len(outs) > 1 else outs[0]
        if self.residual_scale != 1.0:
            actions = actions * self.residual_scale
        if self.has_estimator:
            return actions, self.acting[0].estimator.scaled_correction(obs, first_est[:, -1], self.estimate_scale)
        return actions


def export_onnx(policy, path: str | Path, opset: int | None = None) -> Path:
    """Write ``policy`` (an ``InferencePolicy``, e.g. from ``load_policy``) as an ONNX file at ``path``
    (written next to it first, then renamed into place).  Returns the path."""
    import logging


    # the exporter logs one warning per torchvision op it cannot register (torchvision is not a dependency)
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    path = Path(path)
    graph = PolicyGraph(list(policy.modules), getattr(policy, "residual_scale", 1.0),
                        getattr(policy, "estimate_scale", 1.0)).eval()
    lay = policy.modules[0].layout
    example = torch.zeros(3, lay.horizon, lay.n_features)
    outputs = ["actions"] + (["estimate_deg"] if graph.has_estimator else [])
    kwargs = {} if opset is None else {"opset_version": int(opset)}
    with torch.no_grad(), warnings.catch_warnings():
        # torch.export notes that nn.GRU re-assigns its flat weights while tracing: harmless here
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", FutureWarning)
        program = torch.onnx.export(graph, (example,), dynamo=True, input_names=["obs"], output_names=outputs,
                                    dynamic_shapes={"obs": {0: torch.export.Dim("batch", min=1)}},
                                    external_data=False, verbose=False, **kwargs)
    model = program.model_proto
    meta = dict(getattr(policy, "meta", None) or {})
    meta.pop("scenario", None)
    if not meta:
        meta = {"structure": getattr(policy, "structure", None), "n_uavs": policy.n_uavs, "dims": policy.dims}
    return save_tagged_onnx(model, path, METADATA_KEY, meta)


def save_tagged_onnx(proto, path: Path, key: str, metadata: dict) -> Path:
    """Tag the ONNX ``proto`` with ``metadata`` (JSON under ``key``), check it and write it to ``path``
    beside it first, then renamed into place: a failed write never leaves a half-written model."""
    import onnx

    entry = proto.metadata_props.add()
    entry.key, entry.value = key, json.dumps(metadata)
    onnx.checker.check_model(proto)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        onnx.save(proto, str(tmp))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def is_depoint_onnx(path: str | Path) -> bool:
    """True for an ONNX file this project wrote (what ``depoint export --overwrite`` may replace)."""
    import onnx

    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception:  # not an ONNX file at all
        return False
    return any(p.key == METADATA_KEY for p in model.metadata_props)
