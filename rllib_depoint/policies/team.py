"""The team's nets regardless of structure: the joint actor, the one twin critic and the one GRU.

A centralized ``TD3TorchRLModule`` holds all of them; the CTDE structures hold one ``TD3ActorRLModule``
per UAV and the shared ``TeamCriticRLModule``.  ``TeamView`` gives the TD3 Learner one interface to both.
"""

from __future__ import annotations

import torch

from ..env.agent_ids import uav_index
from .rl_modules import TD3ActorRLModule, TD3TorchRLModule

TEAM_CRITIC_ID = "shared_critic"


def _unwrapped(m):
    """The RLModule inside RLlib's DDP wrapper (num_learners > 1), or ``m`` itself."""
    return m.unwrapped() if hasattr(m, "unwrapped") else m


class TeamView:
    """The team's nets regardless of structure (centralized module, or per-UAV actors + shared critic)."""

    def __init__(self, module):
        mods = {mid: _unwrapped(module[mid]) for mid in module.keys()}
        central = [m for m in mods.values() if isinstance(m, TD3TorchRLModule)]
        if central:
            self.critic_id = next(mid for mid, m in mods.items() if m is central[0])
            self.critic_module = central[0]
            self.actor_ids = [self.critic_id]
        else:
            self.critic_id = TEAM_CRITIC_ID
            self.critic_module = mods[TEAM_CRITIC_ID]
            # UAV order uav_0, uav_1, ... : the joint action is concatenated in this order.
            self.actor_ids = sorted((mid for mid, m in mods.items() if isinstance(m, TD3ActorRLModule)),
                                    key=uav_index)
        self.actor_modules = [mods[mid] for mid in self.actor_ids]
        self.actors = [m.actor for m in self.actor_modules]
        self.target_actors = [m._target_actor for m in self.actor_modules]
        self.critic = self.critic_module.critic
        self.target_critic = self.critic_module._target_critic
        self.estimator = self.critic_module.estimator  # the accepted GRU (None: no-GRU ablation)
        self.candidate = self.critic_module.candidate_estimator  # the GRU that trains (see accept())
        self.featurizer = self.critic_module.featurizer
        # counts the changes of the acting GRU or its normalizer (broadcast_estimator): S-hat of a buffer row is
        # the same while it stands (state_cache.py)
        self.estimator_version = 0
        self.actor_params = [p for a in self.actors for p in a.parameters()]
        self.target_actor_params = [p for a in self.target_actors for p in a.parameters()]
        self.critic_params = list(self.critic.parameters())
        self.target_critic_params = list(self.target_critic.parameters())
        # one flat list each: the Polyak update of actors and critics is one foreach kernel
        self.polyak_main = self.actor_params + self.critic_params
        self.polyak_target = self.target_actor_params + self.target_critic_params

    def joint_action(self, state: torch.Tensor) -> torch.Tensor:
        outs = [a(state) for a in self.actors]
        return outs[0] if len(outs) == 1 else torch.cat(outs, dim=-1)

    def joint_target_action(self, state: torch.Tensor) -> torch.Tensor:
        outs = [a(state) for a in self.target_actors]
        return outs[0] if len(outs) == 1 else torch.cat(outs, dim=-1)

    def accept(self) -> None:
        """The candidate GRU becomes the accepted one (and is broadcast to the actors)."""
        if self.estimator is not None:
            self.estimator.load_state_dict(self.candidate.state_dict())
        self.broadcast_estimator()

    def broadcast_estimator(self) -> None:
        """Copy the accepted GRU (and the normalizer) into every actor module (CTDE: each UAV runs a copy)."""
        self.estimator_version += 1
        src_est = self.estimator.state_dict() if self.estimator is not None else None
        src_feat = self.featurizer.state_dict()
        for m in self.actor_modules:
            if m is self.critic_module:
                continue
            if src_est is not None:
                m.estimator.load_state_dict(src_est)
            m.featurizer.load_state_dict(src_feat)
