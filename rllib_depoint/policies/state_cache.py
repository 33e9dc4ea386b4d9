"""S-hat per replay-buffer row, computed once per row and acting GRU instead of once per draw.

Why: the TD3 update needs the estimated state S-hat of every minibatch row and of its next row, which is the
accepted GRU's forward pass over both observation blocks (``td3_math.estimated_states``).  The GRU learns
only from its own supervised loss, so between two acceptances (``TeamView.accept``: once per episode of rows
or per gate) S-hat of a row does not change; at 0.25 updates per env step a row is drawn ~16 times per
iteration in ``make demo``'s buffer.  The forward pass is ~20-30 % of a 64-64 update.  The cache keeps S-hat
per buffer slot with the row's lifetime index (``FlatReplayBuffer.sample_with_ids``), and computes only the
rows it does not hold for the current key.

The key is (the algorithm's iteration, the team's estimator version): it changes at every acceptance and at
every iteration's start, so a run restored from a checkpoint (taken between iterations) computes exactly
the rows the original run computed at the same points, and resumes bit for bit.  A learner whose state is
set (``TD3TorchLearner.set_state``) clears it.

Memory: 2 x state_dim float32 values and one int64 per buffer slot drawn so far (grown on demand), about a
tenth of what the buffer itself holds per row (two observation blocks and the rest); 96 MB for a full
1M-row buffer of 4 UAVs in 2D (state_dim 12).
"""

from __future__ import annotations

from typing import Callable, Hashable

import torch

#: the minibatch columns that carry each row's identity (``TD3Training._run_updates``) and the iteration
ROW_SLOT, ROW_ID, ITERATION = "row_slot", "row_id", "row_iteration"

StatesFn = Callable[[torch.Tensor, torch.Tensor], "tuple[torch.Tensor, torch.Tensor]"]


class EstimatedStateCache:
    """S-hat of (block, next block) per buffer slot, valid for one key."""

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        self._key: Hashable | None = None
        self._ids: torch.Tensor | None = None  # (slots,) the lifetime index of the row held, -1: none
        self._states: torch.Tensor | None = None  # (slots, 2, state_dim)
        self.computed = self.served = 0  # rows computed / rows served since the last clear (diagnostics)

    def _reserve(self, slots: int, state_dim: int, dtype) -> None:
        have = 0 if self._ids is None else self._ids.numel()
        if slots <= have and self._states.shape[-1] == state_dim:
            return
        size = max(slots, 2 * have, 1024)
        ids = torch.full((size,), -1, dtype=torch.int64)
        states = torch.zeros((size, 2, state_dim), dtype=dtype)
        if have and self._states.shape[-1] == state_dim:
            ids[:have], states[:have] = self._ids, self._states
        self._ids, self._states = ids, states

    def states(self, key: Hashable, slots: torch.Tensor, ids: torch.Tensor, obs: torch.Tensor,
               next_obs: torch.Tensor, compute: StatesFn) -> tuple[torch.Tensor, torch.Tensor]:
        """S-hat of ``obs`` and ``next_obs`` (rows at buffer ``slots`` with lifetime ``ids``): the held value
        where the slot holds that row under ``key``, else ``compute(obs, next_obs)`` of the missing rows."""
        if key != self._key:
            self._key = key
            if self._ids is not None:
                self._ids.fill_(-1)
        slots, ids = slots.long(), ids.long()
        miss = (self._ids[slots] != ids).nonzero().squeeze(1) if self._ids is not None and \
            int(slots.max()) < self._ids.numel() else torch.arange(slots.numel())
        if miss.numel():
            s, s2 = compute(obs[miss], next_obs[miss])
            self._reserve(int(slots.max()) + 1, s.shape[-1], s.dtype)
            self._states[slots[miss]] = torch.stack([s, s2], 1)
            self._ids[slots[miss]] = ids[miss]
        self.computed += int(miss.numel())
        self.served += int(slots.numel())
        both = self._states[slots]
        return both[:, 0], both[:, 1]
