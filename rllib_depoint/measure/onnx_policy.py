"""The policy of a measurement chain run through its ONNX graph (``depoint export``'s, onnxruntime, one
thread): what flight software runs, without torch on the step path.  It stands in for the
``InferencePolicy`` in ``chain.MeasurementChain`` (``has_estimator``, ``reset``, ``estimate_deg``, ``act``):
the graph answers the gated actions and the gated GRU measurement of one block in one run, so the
measurement and the action of a step cost one call.  float32 kernels of another library: its numbers
agree with torch's to float32 rounding (``tests/test_measure_server.py``), not bit for bit."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


class OnnxPolicy:
    def __init__(self, policy, path: str | Path | None = None):
        import onnxruntime as ort

        # lazy: pulls torch (ONNX export), only when no ONNX file is given
        from ..policies.onnx_export import export_onnx

        self.has_estimator = policy.has_estimator
        self.n_uavs, self.dims = policy.n_uavs, policy.dims
        # the gates are baked into the graph (PolicyGraph): kept here for labels only
        self.residual_scale = policy.residual_scale
        self.estimate_scale = getattr(policy, "estimate_scale", 1.0)
        with tempfile.TemporaryDirectory() as tmp:
            path = export_onnx(policy, Path(tmp) / "policy.onnx") if path is None else Path(path)
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = opts.inter_op_num_threads = 1
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self._last: tuple[np.ndarray, list] | None = None

    def reset(self, num_envs: int = 1) -> None:
        """Stateless, like ``InferencePolicy`` (the block carries the history)."""

    def _run(self, obs: np.ndarray) -> list:
        if self._last is not None and self._last[0] is obs:
            return self._last[1]
        out = self.session.run(None, {"obs": np.ascontiguousarray(obs, np.float32)})
        self._last = (obs, out)
        return out

    def estimate_deg(self, obs: np.ndarray) -> np.ndarray | None:
        return np.asarray(self._run(obs)[1], float) if self.has_estimator else None

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._run(obs)[0].reshape(obs.shape[0], self.n_uavs, self.dims)
