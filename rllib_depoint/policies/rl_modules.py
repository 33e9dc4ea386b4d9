"""RLlib RLModules of GRU-TD3 (new API stack).

* ``TD3TorchRLModule`` -- the fully centralized structure: GRU estimator, one deterministic tanh actor
  for all UAVs, twin Q critic, and (on the Learner only) their target nets (``make_target_networks``, called
  by the TD3 Learner's ``build``; the TD3 update drives the target nets directly, so RLlib's
  ``TargetNetworkAPI`` with its ``forward_target`` is not used).
  EnvRunners build its inference-only view (``InferenceOnlyAPI``): estimator + actor, no critic.
* ``TD3ActorRLModule`` -- one UAV's actor in the CTDE structures (plus a copy of the team's GRU so the
  UAV can act on its own observation block: decentralized execution).
* ``TeamCriticRLModule`` -- the one twin critic shared by the whole team (CTDE), with the master copy
  of the GRU estimator.  ``learner_only=True``: EnvRunners never build it.

Modules emit ``Columns.ACTIONS`` directly (deterministic policy), so RLlib's ``GetActions`` connector
passes them through untouched; exploration noise N(0, sigma) is added in ``_forward_exploration``.
Actions are in [-1, 1] (the env scales them by ``max_step_deg``).
"""

from __future__ import annotations

import copy
from typing import Any, Dict, List, Tuple

import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.learner.utils import make_target_network
from ray.rllib.core.rl_module.apis import InferenceOnlyAPI
from ray.rllib.core.rl_module.torch.torch_rl_module import TorchRLModule

from .critics import make_twin_critic, use_batched_critics
from .nets import Actors, GRUEstimator, ObsLayout, StateFeaturizer

# Keys of the train batch (the flat replay rows; see buffer.py / episodes.py).
OBS, ACTIONS, REWARDS, NEXT_OBS, TERMINATEDS = "obs", "actions", "rewards", "new_obs", "terminateds"
DEP, DEP_NEXT = "depointing_deg", "next_depointing_deg"
#: step index of the row's next observation within its episode, and whether the row belongs to an episode
#: held out from GRU training (the gate's validation pool; episodes.py)
STEP, HOLDOUT = "step", "gru_holdout"
GRU_ESTIMATE = "gru_estimate_deg"  # extra model output, scored by callbacks.py


def layout_from(mc: Dict[str, Any]) -> ObsLayout:
    lay = mc["layout"]
    return ObsLayout.from_dict(lay)


class _EstimatingMixin:
    """Observation block -> (S-hat, GRU estimates): shared by every module that acts or criticises."""

    def _build_estimation(self, mc: Dict[str, Any]) -> None:
        est = mc["estimator"]
        self.layout = layout_from(mc)
        use_gru = est["kind"] == "gru"
        self.estimator = GRUEstimator(self.layout, est["hidden"], est["num_layers"]) if use_gru else None
        self.featurizer = StateFeaturizer(self.layout, use_gru=use_gru, use_rate=est["use_rate"])

    def _build_candidate(self) -> None:
        """The GRU that trains (learner only).  ``estimator`` is the accepted one: what the actors act on
        and S-hat is computed with; a training round's result replaces it only where it measures fresh
        episodes better (the learner's gate), so the acting GRU never gets worse than the measurement
        it refines."""
        self.candidate_estimator = copy.deepcopy(self.estimator) if self.estimator is not None else None

    def estimate(self, obs: torch.Tensor) -> torch.Tensor | None:
        return None if self.estimator is None else self.estimator(obs)

    def featurize(self, obs: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor | None]:
        est = self.estimate(obs)
        return self.featurizer(obs, est), est


class _ActingMixin(_EstimatingMixin):
    """Listed before TorchRLModule in the bases so its forward passes override TorchRLModule's defaults."""

    def _build_acting(self, mc: Dict[str, Any]) -> None:
        self._build_estimation(mc)
        state_dim = self.featurizer.state_dim
        index = mc.get("input_index") or list(range(state_dim))
        self.actor = Actors(state_dim, [index], [mc["action_dim"]], mc["hidden"])
        self.exploration_noise = float(mc.get("exploration_noise", 0.1))

    def _act(self, batch: Dict[str, Any], explore: bool) -> Dict[str, Any]:
        with torch.no_grad():
            state, est = self.featurize(batch[Columns.OBS].float())
            a = self.actor(state)
            if explore:
                a = (a + torch.randn_like(a) * self.exploration_noise).clamp(-1.0, 1.0)
            out = {Columns.ACTIONS: a}
            if est is not None:
                # Kept in the episode as an extra model output: the metrics callback scores it.
                out[GRU_ESTIMATE] = est[:, -1]
            return out

    def _forward_inference(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        return self._act(batch, explore=False)

    def _forward_exploration(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        return self._act(batch, explore=True)

    # TorchRLModule's public forward_inference/exploration toggle eval()/train() on the whole module
    # tree at every env step; these nets have no dropout or batch-norm, so skip that per-step walk.
    def forward_inference(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        return self._act(batch, explore=False)

    def forward_exploration(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        return self._act(batch, explore=True)


class TD3TorchRLModule(_ActingMixin, TorchRLModule, InferenceOnlyAPI):
    """Fully centralized GRU-TD3: estimator + joint actor + twin critic (+ targets on the Learner)."""

    def setup(self):
        mc = self.model_config
        self._build_acting(mc)
        # Built here and deleted again by TorchRLModule.__init__ on inference-only (EnvRunner) copies.
        self.critic = make_twin_critic(self.featurizer.state_dim, mc["action_dim"], mc["hidden"],
                                       use_batched_critics(mc["hidden"], mc.get("batched_critics")))
        self._build_candidate()

    def _forward_train(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        # The TD3 Learner drives the nets directly (critic and actor steps are sequential within one
        # minibatch); this generic pass exists for RLlib tooling that calls forward_train.
        state, est = self.featurize(batch[Columns.OBS].float())
        q1, q2 = self.critic(state, batch[Columns.ACTIONS].float())
        return {Columns.ACTIONS: self.actor(state), "q1": q1, "q2": q2}

    # target nets (Learner only) -------------------------------------------------------------------
    def make_target_networks(self) -> None:
        self._target_actor = make_target_network(self.actor)
        self._target_critic = make_target_network(self.critic)

    # InferenceOnlyAPI ------------------------------------------------------------------------------
    def get_non_inference_attributes(self) -> List[str]:
        return ["critic", "_target_actor", "_target_critic", "candidate_estimator"]


class TD3ActorRLModule(_ActingMixin, TorchRLModule, InferenceOnlyAPI):
    """One UAV's deterministic actor (CTDE); its GRU is a copy of the team critic module's master GRU."""

    def setup(self):
        self._build_acting(self.model_config)

    def _forward_train(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        state, _ = self.featurize(batch[Columns.OBS].float())
        return {Columns.ACTIONS: self.actor(state)}

    def make_target_networks(self) -> None:
        self._target_actor = make_target_network(self.actor)

    def get_non_inference_attributes(self) -> List[str]:
        return ["_target_actor"]


class TeamCriticRLModule(_EstimatingMixin, TorchRLModule):
    """The team's shared twin critic Q(S-hat_1..N, a_1..N) and the master GRU (CTDE, Learner only)."""

    def setup(self):
        mc = self.model_config
        self._build_estimation(mc)
        self.critic = make_twin_critic(self.featurizer.state_dim, mc["action_dim"], mc["hidden"],
                                       use_batched_critics(mc["hidden"], mc.get("batched_critics")))
        self._build_candidate()

    def _forward(self, batch: Dict[str, Any], **kwargs) -> Dict[str, Any]:
        state, _ = self.featurize(batch[Columns.OBS].float())
        q1, q2 = self.critic(state, batch[Columns.ACTIONS].float())
        return {"q1": q1, "q2": q2}

    def make_target_networks(self) -> None:
        self._target_critic = make_target_network(self.critic)
