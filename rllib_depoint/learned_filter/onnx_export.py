"""Export for flight: one step of the learned filter as an ONNX graph, and that graph run in onnxruntime.

``export_filter_onnx(model, "filter.onnx")`` traces ``FilterStep`` with ``torch.onnx.export(dynamo=True)``
(as ``policies.onnx_export`` does the policy) with a dynamic batch dimension:

* input ``features``: the step's inputs (B, F), float32, in filter.json's ``features`` order, raw (the graph
  normalises them as ``LearnedFilter.forward`` does);
* input ``state``: the GRU state (layers, B, hidden), float32; zeros before the first step (the reset's
  match), as torch's ``None``;
* output ``correction_deg``: the correction (B, d), degrees, to add to the base tracker's posterior;
* output ``new_state``: the state to feed with the next step.

The file's ``metadata_props`` carry ``depoint.learned_filter``: filter.json's architecture, features,
scenario name and base tracker, and the weights' sha256 (what the gate in gate_validation.json is keyed
by), so flight software can check what it runs.  ``OnnxFilter`` stands in for ``LearnedFilter`` where the
measurement runtime calls it (``baseline.LearnedFilterController``): the same call, float32 kernels of
another library, equal to torch's to float32 rounding (tests/test_learned_filter_onnx.py).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..errors import UserInputError
from ..outputs import sha256_file
from ..policies.onnx_export import save_tagged_onnx
from .model import WEIGHTS_FILE, LearnedFilter, load_filter

METADATA_KEY = "depoint.learned_filter"
ONNX_FILE = "filter.onnx"


class FilterStep(nn.Module):
    """(features (B, F), state (layers, B, hidden)) -> (correction (B, d) degrees, new state): one step of
    ``LearnedFilter.forward``."""

    def __init__(self, model: LearnedFilter):
        super().__init__()
        self.model = model

    def forward(self, features: torch.Tensor, state: torch.Tensor):
        y, new_state = self.model(features[:, None, :], state)
        return y[:, 0], new_state


def onnx_metadata(folder: Path, meta: dict) -> dict:
    base = (meta.get("base_tracker") or {"name": "kalman"}).get("name")
    return {"architecture": meta.get("architecture"), "features": meta.get("features"),
            "scenario": (meta.get("scenario") or {}).get("name"), "base_tracker": base,
            "weights_sha256": sha256_file(Path(folder) / WEIGHTS_FILE)}


def export_filter_onnx(folder: str | Path, path: str | Path | None = None, opset: int | None = None) -> Path:
    """The filter saved in ``folder`` as an ONNX file at ``path`` (default ``folder``/filter.onnx), written
    beside it first, then renamed into place.  Returns the path."""
    import logging


    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    folder = Path(folder)
    model, meta = load_filter(folder)
    path = folder / ONNX_FILE if path is None else Path(path)
    graph = FilterStep(model).eval()
    example = (torch.zeros(3, model.n_features), torch.zeros(model.layers, 3, model.hidden))
    batch = torch.export.Dim("batch", min=1)
    kwargs = {} if opset is None else {"opset_version": int(opset)}
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # nn.GRU re-assigns its flat weights while tracing
        warnings.simplefilter("ignore", FutureWarning)
        program = torch.onnx.export(graph, example, dynamo=True, input_names=["features", "state"],
                                    output_names=["correction_deg", "new_state"],
                                    dynamic_shapes={"features": {0: batch}, "state": {1: batch}},
                                    external_data=False, verbose=False, **kwargs)
    return save_tagged_onnx(program.model_proto, path, METADATA_KEY, onnx_metadata(folder, meta))


class OnnxFilter:
    """The exported step in onnxruntime (one thread), called like ``LearnedFilter``: ``(features (B, T, F),
    state or None) -> (correction (B, T, d), state)`` as torch tensors, the T steps one run each.
    ``path``: an exported file (its metadata must name ``expected_sha256`` where given); default: exported
    from ``folder`` into a temporary file."""

    def __init__(self, folder: str | Path, path: str | Path | None = None):
        import tempfile

        import onnx
        import onnxruntime as ort

        folder = Path(folder)
        model, _ = load_filter(folder)
        self.n_features, self.dims, self.hidden, self.layers = model.n_features, model.dims, model.hidden, model.layers
        with tempfile.TemporaryDirectory() as tmp:
            if path is None:
                path = export_filter_onnx(folder, Path(tmp) / ONNX_FILE)
            else:
                sha = sha256_file(folder / WEIGHTS_FILE)
                props = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
                recorded = json.loads(props.get(METADATA_KEY, "{}")).get("weights_sha256")
                if recorded != sha:
                    raise UserInputError(f"{path}: exported from weights {recorded!r}, not {folder / WEIGHTS_FILE} "
                                         f"({sha}); export again: depoint filter export {folder}")
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = opts.inter_op_num_threads = 1
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def eval(self):
        return self

    def step(self, features: np.ndarray, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """One step: features (B, F), state (layers, B, hidden) or None -> (correction (B, d) deg, new state)."""
        features = np.ascontiguousarray(features, np.float32)
        if state is None:
            state = np.zeros((self.layers, features.shape[0], self.hidden), np.float32)
        y, new = self.session.run(None, {"features": features, "state": np.ascontiguousarray(state, np.float32)})
        return y, new

    def __call__(self, features, state=None):
        x = np.asarray(features, np.float32)
        state = None if state is None else np.asarray(state, np.float32)
        out = []
        for t in range(x.shape[1]):
            y, state = self.step(x[:, t], state)
            out.append(y)
        return torch.from_numpy(np.stack(out, axis=1)), torch.from_numpy(state)
