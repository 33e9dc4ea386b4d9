"""The TD3 update rules as small pure functions (Fujimoto et al. 2018, Alg. 1), unit-tested against
hand-computed tensors and shared by the RLlib Learner and the raw-PyTorch benchmark reference.
"""

from __future__ import annotations

from typing import Sequence

import torch


def smoothed_target_action(
    target_action: torch.Tensor, noise_std: float, noise_clip: float, generator: torch.Generator | None = None,
    noise: torch.Tensor | None = None,
) -> torch.Tensor:
    """Target policy smoothing: a' = clip(mu'(s') + clip(eps, -c, c), -1, 1), eps ~ N(0, sigma).

    ``noise`` may be passed explicitly (tests); otherwise it is drawn (from ``generator`` if given).
    Actions live in [-1, 1]: the env scales them by ``max_step_deg``.
    """
    if noise is None:
        noise = torch.randn(target_action.shape, generator=generator, dtype=target_action.dtype) * noise_std
    return (target_action + noise.clamp(-noise_clip, noise_clip)).clamp(-1.0, 1.0)


def clipped_double_q_target(
    reward: torch.Tensor, q1_next: torch.Tensor, q2_next: torch.Tensor, gamma: float, terminated: torch.Tensor,
) -> torch.Tensor:
    """y = r + gamma * (1 - terminated) * min(Q1'(s', a'), Q2'(s', a')).

    Only true terminations stop bootstrapping: the 1000-step truncation of the de-pointing episode is a
    time limit, not a terminal state (the env never terminates), so it bootstraps.
    """
    return reward + gamma * (1.0 - terminated) * torch.minimum(q1_next, q2_next)


def critic_loss(q1: torch.Tensor, q2: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    # Sum of both heads' MSE, as in the author's implementation (one optimizer over both critics).
    return torch.nn.functional.mse_loss(q1, target) + torch.nn.functional.mse_loss(q2, target)


def is_policy_update_step(critic_updates_done: int, policy_delay: int) -> bool:
    """Delayed policy updates: actor + targets move after every ``policy_delay``-th critic update.

    ``critic_updates_done`` counts critic updates including the current one (1-based), so with delay 2
    the actor steps on updates 2, 4, 6, ... (Fujimoto's ``total_it % policy_freq == 0``).
    """
    return critic_updates_done % policy_delay == 0


@torch.no_grad()
def polyak_update(main_params: Sequence[torch.Tensor], target_params: Sequence[torch.Tensor], tau: float) -> None:
    """theta' <- tau * theta + (1 - tau) * theta', in place, as one fused foreach kernel."""
    torch._foreach_lerp_(list(target_params), list(main_params), tau)


def estimated_states(estimator, featurizer, obs: torch.Tensor, next_obs: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """S-hat of a minibatch's blocks and of their next blocks: one GRU (``estimator``, or None: the no-GRU
    ablation) and one featurizer pass over both, stacked."""
    both = torch.cat([obs, next_obs], 0)
    states = featurizer(both, estimator(both) if estimator is not None else None)
    return states[: obs.shape[0]], states[obs.shape[0]:]


def td3_target(target_actor, target_critic, next_state: torch.Tensor, reward: torch.Tensor,
               terminated: torch.Tensor, gamma: float, noise_std: float, noise_clip: float) -> torch.Tensor:
    """The clipped double-Q target y of one minibatch: one forward of the target actor (smoothed) and one of
    the twin target critic (both critics in one pass where it is a ``BatchedTwinQ``).  Call under no_grad."""
    a2 = smoothed_target_action(target_actor(next_state), noise_std, noise_clip)
    q1_next, q2_next = target_critic(next_state, a2)
    return clipped_double_q_target(reward, q1_next, q2_next, gamma, terminated)
