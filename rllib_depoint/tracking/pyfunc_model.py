"""MLflow "models from code" definition of a registered depoint policy (``rllib_depoint.tracking.registry``).

MLflow stores this file with the model and runs it on ``mlflow.pyfunc.load_model`` / ``mlflow models
serve``: no Python object is pickled.  The model's one artifact, ``policy``, is the safe export folder
(``policy.json`` + ``policy.safetensors``), loaded with ``rllib_depoint.policies.export.load_policy``.

* input: the raw observation block, float32 (E, H, F) -- the rows the env emits (a single (H, F) block
  is taken as E = 1);
* output: float32 (E, n_uavs * dims), UAV-major: the policy's action in [-1, 1] per UAV and axis.  With
  ``action.mode: step`` a UAV moves by ``action * geometry.max_step_deg`` degrees; with ``offset`` its next
  position is ``estimate + action * action.offset_range_deg`` degrees around the latest measured
  de-pointing (offsets' mean removed; a residual on the CRB formation if ``action.base`` is ``crb``),
  reached at no more than ``max_step_deg`` per step.  ``policy.json`` (``action``) holds the scales.
"""

import mlflow
import numpy as np
from mlflow.pyfunc import PythonModel


class DepointPolicyModel(PythonModel):
    def load_context(self, context):
        # lazy: torch and the env stack, when MLflow loads the model, not when it reads the class
        from rllib_depoint.policies.export import load_policy

        self.policy = load_policy(context.artifacts["policy"])
        lay = self.policy.modules[0].layout
        self.block_shape = (lay.horizon, lay.n_features)

    def predict(self, context, model_input: np.ndarray, params=None) -> np.ndarray:
        # (np.ndarray hints: MLflow validates against the explicit tensor signature, not the hints)
        x = model_input.to_numpy() if hasattr(model_input, "to_numpy") else model_input
        x = np.asarray(x, dtype=np.float32)
        if x.ndim == 2:
            x = x[None]
        if x.ndim != 3 or tuple(x.shape[1:]) != self.block_shape:
            raise ValueError(f"expected observation blocks of shape (E, {self.block_shape[0]}, "
                             f"{self.block_shape[1]}), got {tuple(x.shape)}")
        a = self.policy.act(x)
        return a.reshape(a.shape[0], -1).astype(np.float32)


mlflow.models.set_model(DepointPolicyModel())
