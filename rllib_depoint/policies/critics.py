"""Both TD3 critics as one batched module (clipped double-Q's Q1 and Q2 in one pass).

``BatchedTwinQ`` holds layer l of both critics as one stacked weight ``(2, out, in)`` and bias ``(2, out)``;
each layer is one ``torch.baddbmm`` over the pair.  That is the arithmetic of two separate MLPs
(``nets.TwinQ``) in half the kernel launches (LeanRL / CleanRL stack their Q-ensembles for the same
reason).  On one CPU core at batch 256 the critics' time is GEMM time, so the gain is small: critic step
(forward + backward) 0.91x the separate critics' time at 64-64, 1.06x at 256-256 (a 2-matrix bmm runs a
few % below one large sgemm); a first layer as one GEMM against both weights side by side measured
slower still (its strided output is copied by the later bmm).  The maths is unchanged: the two critics
have separate weights, separate inputs to every layer after the first, and their own gradients;
``tests/test_td3_batched_critics.py`` checks outputs and gradients against two ``TwinQ`` critics with the
same weights to 1e-6.

Checkpoints written before this module (``TwinQ``: keys ``q1.<k>.weight``, ``q2.<k>.bias``, ...) load into
it: ``_load_from_state_dict`` stacks the old per-critic keys, and ``stack_critic_adam_state`` turns the old
critic optimizer's per-tensor Adam moments into the stacked ones (``TD3TorchLearner._set_optimizer_state``).
"""

from __future__ import annotations

import contextlib
from typing import Any, Dict, Sequence

import torch
from torch import nn

from .nets import TwinQ, mlp

N_CRITICS = 2


#: the widest hidden layer up to which the batched critic is the default: on one CPU core at batch 256 its
#: critic step took 0.91x the separate critics' time at 64-64 and 1.06-1.12x at 256-256 (end to end at
#: 256-256: 0.92-0.94x the env steps per CPU-second, within the loaded box's noise); 128 lies between
BATCHED_MAX_WIDTH = 128


def use_batched_critics(hidden: Sequence[int], batched: bool | None = None) -> bool:
    """``batched`` if given, else the faster implementation for these widths (``BATCHED_MAX_WIDTH``)."""
    return bool(batched) if batched is not None else max(hidden) <= BATCHED_MAX_WIDTH


def make_twin_critic(state_dim: int, action_dim: int, hidden: Sequence[int], batched: bool = True) -> nn.Module:
    """The twin critic: ``BatchedTwinQ``, or ``TwinQ`` (two ``nn.Sequential`` MLPs, the implementation before
    issue 20; ``TD3Config.batched_critics``, default: ``use_batched_critics``).  Same initial weights."""
    return (BatchedTwinQ if batched else TwinQ)(state_dim, action_dim, hidden)


class BatchedTwinQ(nn.Module):
    """Two independent Q(s, a) MLPs (ReLU, ``hidden`` widths, scalar output) evaluated as one batch.

    Initialised exactly as ``TwinQ`` would be from the same RNG state (the two MLPs are built in the same
    order with PyTorch's ``nn.Linear`` init and then stacked), so a seed gives the same initial critics.
    """

    def __init__(self, state_dim: int, action_dim: int, hidden: Sequence[int]):
        super().__init__()
        heads = [mlp(state_dim + action_dim, hidden, 1) for _ in range(N_CRITICS)]
        linears = [[m for m in h if isinstance(m, nn.Linear)] for h in heads]
        self.n_layers = len(linears[0])
        self.weights = nn.ParameterList(
            nn.Parameter(torch.stack([ls[i].weight.detach() for ls in linears])) for i in range(self.n_layers))
        self.biases = nn.ParameterList(
            nn.Parameter(torch.stack([ls[i].bias.detach() for ls in linears])) for i in range(self.n_layers))
        # index of each old TwinQ layer in its nn.Sequential (Linear, ReLU, Linear, ...): 0, 2, 4, ...
        self._old_index = [2 * i for i in range(self.n_layers)]

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = self.forward_stacked(torch.cat([state, action], dim=-1))
        return q[0], q[1]

    def forward_stacked(self, sa: torch.Tensor) -> torch.Tensor:
        """(B, in) -> (2, B): both critics' Q values, one ``baddbmm`` per layer for the pair.  (The shared
        input as one GEMM against both first-layer weights side by side leaves a strided (2, B, out) view
        that the later bmm and its backward copy: measured 5-10 % slower, so every layer is a bmm.)"""
        h = sa.unsqueeze(0).expand(self.weights[0].shape[0], -1, -1)
        for i in range(self.n_layers):
            h = torch.baddbmm(self.biases[i].unsqueeze(1), h if i == 0 else torch.relu(h),
                              self.weights[i].transpose(1, 2))
        return h.squeeze(-1)

    def q1_only(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        # The actor loss uses Q1 only (Fujimoto 2018, Alg. 1): half the critic cost per actor step.
        h = torch.cat([state, action], dim=-1)
        for i in range(self.n_layers):
            h = nn.functional.linear(h if i == 0 else torch.relu(h), self.weights[i][0], self.biases[i][0])
        return h.squeeze(-1)

    # --- checkpoints of TwinQ (two nn.Sequential critics) ------------------------------------------------
    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        old = [f"{prefix}q{c + 1}.{k}.{kind}" for c in range(N_CRITICS) for k in self._old_index
               for kind in ("weight", "bias")]
        if any(k in state_dict for k in old):
            stack_twinq_keys(state_dict, prefix, self._old_index)
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)


def stack_twinq_keys(state_dict: Dict[str, Any], prefix: str, old_index: Sequence[int]) -> None:
    """In place: ``TwinQ``'s ``<prefix>q1.<k>.weight`` / ``q2.<k>.weight`` (and biases) -> the stacked
    ``<prefix>weights.<i>`` / ``biases.<i>``.  A key missing for one of the critics is left alone, so
    ``load_state_dict`` reports it as missing instead of a half-built critic loading silently."""
    for i, k in enumerate(old_index):
        for kind, new in (("weight", "weights"), ("bias", "biases")):
            keys = [f"{prefix}q{c + 1}.{k}.{kind}" for c in range(N_CRITICS)]
            if all(key in state_dict for key in keys):
                state_dict[f"{prefix}{new}.{i}"] = torch.stack(
                    [torch.as_tensor(state_dict.pop(key)) for key in keys])


def stack_critic_adam_state(state: Dict[str, Any], n_layers: int) -> Dict[str, Any]:
    """An Adam ``state_dict`` of ``TwinQ.parameters()`` (Q1's weight, bias per layer, then Q2's) -> the one of
    ``BatchedTwinQ.parameters()`` (stacked weights of every layer, then stacked biases): the moments of
    the pair of tensors that became one stacked parameter are stacked the same way; ``step`` is common
    (every critic tensor is stepped by every critic update)."""
    per_critic = 2 * n_layers
    groups = state["param_groups"]
    if len(groups) != 1 or len(groups[0]["params"]) != N_CRITICS * per_critic:
        raise ValueError(f"not a TwinQ Adam state of {n_layers} layers: {[len(g['params']) for g in groups]} tensors")
    old_ids = list(groups[0]["params"])
    # TwinQ order within one critic: w0, b0, w1, b1, ...; BatchedTwinQ: w0, w1, ..., b0, b1, ...
    new_order = [2 * i for i in range(n_layers)] + [2 * i + 1 for i in range(n_layers)]
    new_state = {}
    for j, pos in enumerate(new_order):
        parts = [state["state"].get(old_ids[c * per_critic + pos]) for c in range(N_CRITICS)]
        if any(p is None for p in parts):
            continue  # never stepped: Adam starts that tensor fresh, as it would have
        entry = {}
        for name, v in parts[0].items():
            v = torch.as_tensor(v)
            entry[name] = v if v.ndim == 0 or name == "step" else torch.stack(
                [v] + [torch.as_tensor(p[name]) for p in parts[1:]])
        new_state[j] = entry
    group = {**groups[0], "params": list(range(len(new_order)))}
    return {"state": new_state, "param_groups": [group]}


@contextlib.contextmanager
def frozen(params: Sequence[torch.Tensor]):
    """Build the graph inside without gradients for ``params`` (the critic during the actor's step: its
    backward then computes dQ/da only, not the critic's weight gradients, which the actor step discards)."""
    flags = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, f in zip(params, flags):
            p.requires_grad_(f)
