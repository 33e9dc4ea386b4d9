"""TD3 TorchLearner: clipped double-Q, target policy smoothing, delayed actor + polyak target updates.

One ``LearnerGroup.update(batch=...)`` call carries K minibatches back to back (K * batch_size rows
sampled by the algorithm from its flat buffer) and this Learner runs K TD3 steps inside one ``_update``:
RLlib's per-call overhead (batch conversion, iterator, metrics reduce) is paid once per K steps instead
of once per step, and the polyak target update happens per minibatch inside the loop -- RLlib's own
``after_gradient_based_update`` hook only runs once per ``update()`` call, which would make tau
effectively K times smaller.

The same Learner drives both structures through a "team view": the joint actor (one centralized actor,
or the concatenation of the per-UAV actors in UAV order), the one twin critic and the one GRU.

Several learners (``num_learners > 1``) train data-parallel, as RLlib's DDP learners do: each takes its
shard of every minibatch (``train_batch_size_per_learner`` rows of it), and before every optimizer step
the gradients (and the loss, so every learner takes the same skip decision on a non-finite one) are
averaged over the learners' process group. The learners start from rank 0's weights (RLlib wraps the
modules in DDP, which broadcasts them) and step on the same averaged gradients, so they stay identical:
the update equals one learner's on the whole minibatch, apart from each learner drawing its own
target-smoothing noise.
"""

from __future__ import annotations

import logging
from typing import Any, Dict

import numpy as np
import torch
import torch.distributed as dist
from ray.rllib.core.learner.torch.torch_learner import TorchLearner
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import ALL_MODULES

from . import td3_math
from .critics import BatchedTwinQ, frozen, stack_critic_adam_state
from .nets import make_adam
from .rl_modules import (
    ACTIONS,
    DEP,
    DEP_NEXT,
    NEXT_OBS,
    OBS,
    REWARDS,
    TERMINATEDS,
    TD3ActorRLModule,
    TD3TorchRLModule,
    TeamCriticRLModule,
)
from .state_cache import ITERATION, ROW_ID, ROW_SLOT, EstimatedStateCache
from .team import TEAM_CRITIC_ID, TeamView, _unwrapped  # noqa: F401 (re-exported)

logger = logging.getLogger(__name__)

#: the modules that own target nets (``make_target_networks``)
_WITH_TARGETS = (TD3TorchRLModule, TD3ActorRLModule, TeamCriticRLModule)


def _tensor(a) -> torch.Tensor:
    """A tensor of rows handed to the Learner: a copy, since rows sent to a remote Learner arrive as read-only
    arrays (torch warns on those and could not own them)."""
    return torch.tensor(np.asarray(a))


class TD3TorchLearner(TorchLearner):
    """Learner for ``TD3`` (see module docstring)."""

    @override(TorchLearner)
    def build(self) -> None:
        # One intra-op thread by default: on a loaded 2-core machine two threads made one 256-256 update
        # ~25x slower (threads fight the EnvRunner and each other); see docs/algorithm.md.
        if getattr(self.config, "torch_num_threads", None):
            torch.set_num_threads(int(self.config.torch_num_threads))
        super().build()
        # the target nets live on the Learner only (EnvRunners build inference-only views without them);
        # with num_learners > 1 RLlib has wrapped each module in DDP (after broadcasting rank 0's weights)
        self.module.foreach_module(
            lambda mid, m: _unwrapped(m).make_target_networks() if isinstance(_unwrapped(m), _WITH_TARGETS)
            else None
        )
        self._world = dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1
        self._team = TeamView(self.module)
        # RLlib's grad_clip / grad_clip_by, applied per optimizer step to the parameters that step updates
        # (the critic; each actor module; the training GRU), as RLlib clips per module
        clip = getattr(self.config, "grad_clip", None)
        self._grad_clip = None if clip is None else float(clip)
        self._grad_clip_by = getattr(self.config, "grad_clip_by", "global_norm")
        self._clip_critic = list(self._team.critic_params)
        self._clip_actors = [list(a.parameters()) for a in self._team.actors]
        self._clip_estimator = list(self._team.candidate.parameters()) if self._team.candidate is not None else []
        self._num_critic_updates = 0
        self._num_actor_updates = 0
        self._num_estimator_updates = 0
        self._num_skipped_nonfinite = 0
        self._state_cache = EstimatedStateCache()

    @override(TorchLearner)
    def configure_optimizers_for_module(self, module_id, config=None) -> None:
        cfg = config or self.config
        m = _unwrapped(self._module[module_id])
        if isinstance(m, (TD3TorchRLModule, TD3ActorRLModule)):
            p = list(m.actor.parameters())
            self.register_optimizer(module_id=module_id, optimizer_name="actor",
                                    optimizer=make_adam(p, cfg.actor_lr), params=p, lr_or_lr_schedule=cfg.actor_lr)
        if isinstance(m, (TD3TorchRLModule, TeamCriticRLModule)):
            p = list(m.critic.parameters())
            self.register_optimizer(module_id=module_id, optimizer_name="critic",
                                    optimizer=make_adam(p, cfg.critic_lr), params=p, lr_or_lr_schedule=cfg.critic_lr)
            if m.estimator is not None:
                p = list(m.candidate_estimator.parameters())
                self.register_optimizer(module_id=module_id, optimizer_name="estimator",
                                        optimizer=make_adam(p, cfg.estimator_settings.lr), params=p,
                                        lr_or_lr_schedule=cfg.estimator_settings.lr)

    @override(TorchLearner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        # TD3's critic and actor steps are sequential (the actor ascends the *updated* critic), which the
        # generic "sum of losses, one backward" path cannot express; _update runs them instead.
        raise NotImplementedError("TD3TorchLearner computes its losses inside _update()")

    # ------------------------------------------------------------------------------------ TD3 update
    @override(TorchLearner)
    def _update(self, batch: Dict[str, Any], **kwargs):
        team = self._team
        data = batch[team.critic_id]
        cfg = self.config
        bs = int(cfg.train_batch_size_per_learner)
        n_rows = int(data[REWARDS].shape[0])
        k = max(1, n_rows // bs)
        critic_opt = self.get_optimizer(team.critic_id, "critic")
        actor_opts = [self.get_optimizer(mid, "actor") for mid in team.actor_ids]
        est_opt = self.get_optimizer(team.critic_id, "estimator") if team.estimator is not None else None
        per_update_gru = est_opt is not None and cfg.estimator_settings.train_every == "update"
        use_rate = bool(cfg.estimator_settings.use_rate)

        critic_losses, actor_losses, q_means, gru_losses = [], [], [], []
        for i in range(k):
            sl = slice(i * bs, (i + 1) * bs)
            obs, next_obs = data[OBS][sl], data[NEXT_OBS][sl]
            act, rew, term = data[ACTIONS][sl], data[REWARDS][sl], data[TERMINATEDS][sl]
            # S-hat with the *current* GRU (no gradient: the GRU learns only from its supervised loss); the
            # target: one forward of the target actor(s) and one of the stacked target critics
            with torch.no_grad():
                s, s2 = self._estimated_states(data, sl, obs, next_obs)
                y = td3_math.td3_target(team.joint_target_action, team.target_critic, s2, rew, term, cfg.gamma,
                                        cfg.target_noise, cfg.target_noise_clip)
            q1, q2 = team.critic(s, act)
            lc = td3_math.critic_loss(q1, q2, y)
            critic_opt.zero_grad(set_to_none=True)
            lc.backward()
            lc = self._average_over_learners(self._clip_critic, lc)
            if self._finite(lc):
                self._clip_gradients(self._clip_critic)
                critic_opt.step()
            self._num_critic_updates += 1
            critic_losses.append(lc.detach())
            q_means.append(q1.detach().mean())

            if td3_math.is_policy_update_step(self._num_critic_updates, cfg.policy_delay):
                with frozen(team.critic_params):  # dQ1/da only: no critic weight gradients to discard
                    la = -team.critic.q1_only(s, team.joint_action(s)).mean()
                for o in actor_opts:
                    o.zero_grad(set_to_none=True)
                la.backward()
                la = self._average_over_learners(team.actor_params, la)
                if self._finite(la):
                    for params in self._clip_actors:
                        self._clip_gradients(params)
                    for o in actor_opts:
                        o.step()
                self._num_actor_updates += 1
                actor_losses.append(la.detach())
                # Polyak per minibatch, on the delayed steps (Fujimoto's Alg. 1): actors and critics at once
                td3_math.polyak_update(team.polyak_main, team.polyak_target, cfg.tau)

            if per_update_gru:
                gl = self._estimator_step(est_opt, next_obs, data[DEP_NEXT][sl], data[DEP][sl], use_rate)
                gru_losses.append(gl)

        if per_update_gru and not cfg.estimator_settings.gate:
            team.accept()  # ungated: every step's result acts at once
        self._log_td3_metrics(critic_losses, actor_losses, q_means, gru_losses, k)
        loss = torch.stack(critic_losses).mean()
        return {}, {team.critic_id: loss}, {}

    def _estimated_states(self, data, sl: slice, obs: torch.Tensor, next_obs: torch.Tensor):
        """S-hat of a minibatch's blocks and next blocks; from the per-row cache (state_cache.py) where the
        rows come with their identity and there is a GRU to save."""
        team = self._team

        def compute(o, n):
            return td3_math.estimated_states(team.estimator, team.featurizer, o, n)

        if team.estimator is None or ROW_ID not in data:
            return compute(obs, next_obs)
        key = (int(data[ITERATION][0]), team.estimator_version)
        return self._state_cache.states(key, data[ROW_SLOT][sl], data[ROW_ID][sl], obs, next_obs, compute)

    def _clip_gradients(self, params) -> None:
        """RLlib's ``grad_clip`` semantics (``ray.rllib.utils.torch_utils.clip_gradients``), in place:
        ``value`` clamps every gradient element to [-c, c], ``norm`` scales each tensor's gradient to an
        L2 norm <= c, ``global_norm`` scales the gradients of ``params`` together to a global norm <= c."""
        c = self._grad_clip
        if c is None:
            return
        grads = [p.grad for p in params if p.grad is not None]
        if not grads:
            return
        if self._grad_clip_by == "value":
            torch._foreach_clamp_min_(grads, -c)
            torch._foreach_clamp_max_(grads, c)
        elif self._grad_clip_by == "norm":
            for g in grads:
                norm = g.norm(2).nan_to_num(neginf=-1e9, posinf=1e9)
                if norm > c:
                    g.mul_(c / norm)
        else:
            total = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
            torch._foreach_mul_(grads, torch.clamp(c / (total + 1e-6), max=1.0))

    def _average_over_learners(self, params, loss: torch.Tensor) -> torch.Tensor:
        """Data-parallel learners: the gradients of ``params`` and ``loss`` averaged over all learners in
        one all-reduce (what DDP's backward hooks would do); returns the averaged loss. One learner: as is."""
        if self._world <= 1:
            return loss
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        flat = torch.cat([g.reshape(-1) for g in grads] + [loss.detach().reshape(1)])
        dist.all_reduce(flat)
        flat /= self._world
        offset = 0
        for p, g in zip(params, grads):
            p.grad = flat[offset:offset + g.numel()].view_as(p).clone()
            offset += g.numel()
        return flat[-1]

    def _finite(self, loss: torch.Tensor) -> bool:
        # RLlib's torch_skip_nan_gradients=True *applies* NaN gradients; skip such a step here instead.
        if torch.isfinite(loss):
            return True
        self._num_skipped_nonfinite += 1
        return False

    def _estimator_step(self, opt, obs_block, dep_last, dep_prev, use_rate: bool) -> torch.Tensor:
        """One supervised step of the candidate GRU: last output -> true de-pointing now; output H-2 -> the
        step before (what the rate input differences), so the estimate's change is trained as well."""
        est = self._team.candidate(obs_block)
        scale = self._team.candidate.dep_scale
        loss = torch.nn.functional.mse_loss(est[:, -1] / scale, dep_last / scale)
        if use_rate and est.shape[1] >= 2:
            loss = loss + torch.nn.functional.mse_loss(est[:, -2] / scale, dep_prev / scale)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        loss = self._average_over_learners(self._clip_estimator, loss)
        if self._finite(loss):
            self._clip_gradients(self._clip_estimator)
            opt.step()
        self._num_estimator_updates += 1
        return (est[:, -1].detach() - dep_last).pow(2).sum(-1).mean()  # deg^2 (Euclidean), for the RMSE metric

    def _log_td3_metrics(self, critic_losses, actor_losses, q_means, gru_losses, k) -> None:
        mid = self._team.critic_id
        self.metrics.log_value((mid, "critic_loss"), torch.stack(critic_losses).mean().item(), window=1)
        self.metrics.log_value((mid, "q_mean"), torch.stack(q_means).mean().item(), window=1)
        if actor_losses:
            self.metrics.log_value((mid, "actor_loss"), torch.stack(actor_losses).mean().item(), window=1)
        if gru_losses:
            self.metrics.log_value((mid, "gru_rmse_deg"), float(torch.stack(gru_losses).mean().sqrt()), window=1)
        self.metrics.log_value((ALL_MODULES, "num_td3_updates"), k, reduce="sum")
        self.metrics.log_value((ALL_MODULES, "num_critic_updates_lifetime"), self._num_critic_updates, window=1)
        self.metrics.log_value((ALL_MODULES, "num_actor_updates_lifetime"), self._num_actor_updates, window=1)
        self.metrics.log_value((ALL_MODULES, "num_skipped_nonfinite_lifetime"), self._num_skipped_nonfinite,
                               window=1)

    # ------------------------------------------------------------- non-gradient-loop helpers (foreach)
    def fit_normalizer(self, obs_block: np.ndarray, dep: np.ndarray, dep_next: np.ndarray,
                       featurizer_rows: int | None = None) -> None:
        """Freeze input/target scales fitted on warm-up data into the estimator and featurizer buffers;
        ``featurizer_rows``: the actor/critic featurizer is fitted on the first that many rows only (the RL's
        own warm-up, where the GRU's warm-start rows follow them; ``dep_next`` may hold those rows only; None:
        all)."""
        team = self._team
        obs, dep = _tensor(obs_block), _tensor(dep)
        if team.estimator is not None:
            team.candidate.fit_normalizer(obs, dep)
            team.estimator.load_state_dict(team.candidate.state_dict())  # untrained: exactly the anchor
        k = len(obs) if featurizer_rows is None else int(featurizer_rows)
        team.featurizer.fit_normalizer(obs[:k], _tensor(dep_next)[:k] - dep[:k])
        team.broadcast_estimator()

    @torch.no_grad()
    def gate_estimator(self, rows: Dict[str, np.ndarray]) -> Dict[str, float]:
        """Score the candidate and the accepted GRU (and the measurement they refine) on rows neither has
        trained on, and accept the candidate if it measures them better (a paired comparison on the same
        rows).  Without ``estimator.gate`` the candidate is accepted whatever it scores.

        Returns RMSEs in degrees: ``candidate``, ``accepted`` (before this call), ``anchor`` (nan without
        a measurement in the block) and ``accepted_now`` (1.0 if the candidate was accepted)."""
        team = self._team
        if team.estimator is None:
            return {}
        obs = _tensor(rows[NEXT_OBS])
        dep = _tensor(rows[DEP_NEXT])

        def rmse(est) -> float:
            return float((est[:, -1] - dep).pow(2).sum(-1).mean().sqrt())

        out = {"candidate": rmse(team.candidate(obs)), "accepted": rmse(team.estimator(obs)),
               "anchor": rmse(team.estimator.anchor(obs)) if team.estimator.layout.anchor_at is not None
               else float("nan")}
        take = not self.config.estimator_settings.gate or out["candidate"] < out["accepted"]
        if take:
            team.accept()
        out["accepted_now"] = float(take)
        return out

    def train_estimator(self, rows: Dict[str, np.ndarray], epochs: int, batch_size: int, seed: int) -> float:
        """One GRU training round of the candidate (paper III-C): ``epochs`` passes over ``rows``.

        Returns the candidate's RMSE (deg) on those rows before training.  Without ``estimator.gate`` the
        result acts at once; with it, ``gate_estimator`` decides on the next fresh episode.
        """
        team = self._team
        if team.estimator is None:
            return float("nan")
        opt = self.get_optimizer(team.critic_id, "estimator")
        obs = _tensor(rows[NEXT_OBS])
        dep_last = _tensor(rows[DEP_NEXT])
        dep_prev = _tensor(rows[DEP])
        with torch.no_grad():
            rmse_before = float((team.candidate(obs)[:, -1] - dep_last).pow(2).sum(-1).mean().sqrt())
        gen = torch.Generator().manual_seed(int(seed))
        use_rate = bool(self.config.estimator_settings.use_rate)
        n = obs.shape[0]
        for _ in range(int(epochs)):
            perm = torch.randperm(n, generator=gen)
            for j in range(0, n, batch_size):
                ix = perm[j : j + batch_size]
                self._estimator_step(opt, obs[ix], dep_last[ix], dep_prev[ix], use_rate)
        if not self.config.estimator_settings.gate:
            team.accept()
        return rmse_before

    # --------------------------------------------------------------------------------- checkpointing
    @override(TorchLearner)
    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        state["td3_counters"] = {
            "critic": self._num_critic_updates, "actor": self._num_actor_updates,
            "estimator": self._num_estimator_updates, "skipped": self._num_skipped_nonfinite,
        }
        return state

    @override(TorchLearner)
    def set_state(self, state) -> None:
        super().set_state(state)
        self._state_cache.clear()  # its rows were computed with the weights this state replaces
        c = state.get("td3_counters")
        if c:
            self._num_critic_updates, self._num_actor_updates = int(c["critic"]), int(c["actor"])
            self._num_estimator_updates, self._num_skipped_nonfinite = int(c["estimator"]), int(c["skipped"])

    @override(TorchLearner)
    def _set_optimizer_state(self, state) -> None:
        # A checkpoint from before the batched critics holds the critic Adam's moments per TwinQ tensor
        # (2 x 2 x layers of them): stack them the way the weights are stacked (critics.py).
        critic = self._team.critic
        if isinstance(critic, BatchedTwinQ):
            state = dict(state)
            for name, entry in state.items():
                params = entry["state"]["param_groups"][0]["params"] if entry.get("state") else []
                if name.endswith("critic") and len(params) == 4 * critic.n_layers:
                    state[name] = {**entry, "state": stack_critic_adam_state(entry["state"], critic.n_layers)}
        super()._set_optimizer_state(state)
