"""Deterministic decisions from a trained algorithm or checkpoint, without RLlib's sampling stack.

``policy = load_inference_policy(checkpoint_dir)``; ``actions = policy.act(obs_blocks)`` maps
observation blocks (E, H, F) to actions (E, N, d) in [-1, 1] (displacements times ``max_step_deg``, or
formation offsets, per the scenario's ``action.mode``).
The policy is stateless: the rate input (the estimate's change) is computed from the block itself
(GRU outputs at rows H-1 and H-2), so ``reset(E)`` only exists for API symmetry with stateful policies.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..env.agent_ids import uav_index
from ..errors import UserInputError
from .rl_modules import TD3ActorRLModule, TD3TorchRLModule


def checked_residual_scale(value, file, field: str) -> float:
    """An actor-gate scale read from ``file``: a number in [0, 1] (``UserInputError`` naming file and field)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0.0 <= value <= 1.0:
        raise UserInputError(f"{file}: {field} {value!r}: allowed a number in [0, 1]")
    return float(value)


class InferencePolicy:
    def __init__(self, acting_modules: list, n_uavs: int, dims: int, num_threads: int | None = 1):
        self.modules = acting_modules  # UAV order; one module (centralized) or one per UAV
        self.n_uavs, self.dims = n_uavs, dims
        #: the actor gate (experiments/residual_gate.py): the actions are multiplied by this, in [0, 1].
        #: With offset actions on a base formation, 0 is the base formation itself (no residual).
        self.residual_scale = 1.0
        #: the measurement gate (residual_gate.py): the GRU's correction to the measurement it refines (its
        #: anchor, the Kalman tracker's estimate in the project setting) is multiplied by this, in [0, 1];
        #: 0 reports the tracker's estimate itself.  Only the reported measurement: the actor still reads
        #: the GRU's own output, so the formation does not change with it.
        self.estimate_scale = 1.0
        for m in self.modules:
            m.eval()
        if num_threads:
            torch.set_num_threads(num_threads)
        # (obs block, GRU output) of the latest ``estimate_deg`` call: an evaluation loop measures the new
        # block and then acts on that same block, so the GRU runs once per step instead of twice
        self._last_estimate: tuple[np.ndarray, torch.Tensor] | None = None

    @property
    def has_estimator(self) -> bool:
        """False for the no-GRU ablation, which makes no de-pointing measurement of its own."""
        return self.modules[0].estimator is not None

    def reset(self, num_envs: int = 1) -> None:
        """No memory to clear (see module docstring)."""

    @torch.no_grad()
    def act(self, obs_blocks: np.ndarray) -> np.ndarray:
        obs = torch.as_tensor(np.asarray(obs_blocks, np.float32))
        if obs.ndim == 2:
            obs = obs[None]
        cached = self._last_estimate
        reuse = cached is not None and cached[0] is obs_blocks
        outs = []
        for i, m in enumerate(self.modules):
            if reuse and i == 0:
                state = m.featurizer(obs, cached[1])
            else:
                state, _ = m.featurize(obs)
            outs.append(m.actor(state))
        a = torch.cat(outs, dim=-1) if len(outs) > 1 else outs[0]
        if self.residual_scale != 1.0:
            a = a * self.residual_scale
        return a.numpy().reshape(obs.shape[0], self.n_uavs, self.dims)

    @torch.no_grad()
    def estimate_deg(self, obs_blocks: np.ndarray) -> np.ndarray | None:
        """The GRU's current de-pointing estimate (E, d) in degrees (None for the no-GRU ablation)."""
        m = self.modules[0]
        if m.estimator is None:
            return None
        obs = torch.as_tensor(np.asarray(obs_blocks, np.float32))
        obs = obs if obs.ndim == 3 else obs[None]
        est = m.estimator(obs)
        self._last_estimate = (obs_blocks, est)
        return m.estimator.scaled_correction(obs, est[:, -1], self.estimate_scale).numpy()


def _acting(modules: dict) -> list:
    central = [m for m in modules.values() if isinstance(m, TD3TorchRLModule)]
    if central:
        return central[:1]
    ids = sorted((k for k, m in modules.items() if isinstance(m, TD3ActorRLModule)), key=uav_index)
    return [modules[k] for k in ids]


def learner_modules(algo) -> dict:
    """A live TD3 algorithm's learner modules by id: the local Learner's own, or with remote learners
    (num_learners >= 1) a local copy built from the algorithm's module spec with the first learner's
    weights (all learners hold the same ones)."""
    from ray.rllib.core import COMPONENT_LEARNER, COMPONENT_RL_MODULE

    # lazy: RLlib's learner stack (~115 more modules), only for a live algorithm
    from .learner import _unwrapped

    group = algo.learner_group
    if group.is_local:
        mrm = group._learner.module
        return {k: _unwrapped(mrm[k]) for k in mrm.keys()}
    spec = algo.config.get_multi_rl_module_spec(spaces=algo.env_runner_group.get_spaces(), inference_only=False)
    mrm = spec.build()
    state = group.get_state(components=f"{COMPONENT_LEARNER}/{COMPONENT_RL_MODULE}")
    mrm.set_state(state[COMPONENT_LEARNER][COMPONENT_RL_MODULE])
    return {k: mrm[k] for k in mrm.keys()}


def load_inference_policy(source, num_threads: int | None = 1) -> InferencePolicy:
    """From a ``TD3`` algorithm object or a checkpoint directory written by ``algo.save_to_path``."""
    if hasattr(source, "learner_group"):  # a live algorithm: use the learner's (full) modules
        modules = learner_modules(source)
    else:
        from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule

        path = Path(source).resolve() / "learner_group" / "learner" / "rl_module"  # pyarrow wants absolute
        if not path.is_dir():
            raise UserInputError(f"{source!s} is not a TD3 checkpoint (no {path})")
        try:
            mrm = MultiRLModule.from_checkpoint(path)
        except (RuntimeError, KeyError, ValueError) as exc:  # e.g. weights of another network layout
            raise UserInputError(f"{source!s}: the checkpoint does not load into this version's TD3 modules "
                                 f"({str(exc).splitlines()[0]}); retrain it with this version") from exc
        modules = {k: mrm[k] for k in mrm.keys()}
    acting = _acting(modules)
    lay = acting[0].layout
    return InferencePolicy(acting, lay.n_uavs, lay.dims, num_threads=num_threads)
