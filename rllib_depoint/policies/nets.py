"""Plain torch building blocks of GRU-TD3: MLPs, the twin critic, the GRU de-pointing estimator and the
state featurizer that turns an observation block into the estimated state S-hat (paper III-C).

Everything here is framework-free torch so that the RLlib modules, the raw-PyTorch benchmark and the
unit tests share one implementation of the maths.  Angles are degrees throughout.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from ..env.layout import ObsLayout

__all__ = ["Actors", "GRUEstimator", "ObsLayout", "StateFeaturizer", "TwinQ", "make_adam", "mlp"]


def make_adam(params, lr: float) -> torch.optim.Optimizer:
    """Adam with the fused CPU/GPU kernel where this torch build has it (~1 ms of an 8 ms TD3 step)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr, foreach=True)


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, out_act: nn.Module | None = None) -> nn.Sequential:
    """ReLU MLP (Fujimoto's 256-256 by default); ``out_act`` e.g. Tanh for the deterministic actor."""
    layers: list[nn.Module] = []
    last = in_dim
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ReLU()]
        last = h
    layers.append(nn.Linear(last, out_dim))
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


class TwinQ(nn.Module):
    """Two independent Q(s, a) heads (clipped double-Q needs both)."""

    def __init__(self, state_dim: int, action_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.q1 = mlp(state_dim + action_dim, hidden, 1)
        self.q2 = mlp(state_dim + action_dim, hidden, 1)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        sa = torch.cat([state, action], dim=-1)
        return self.q1(sa).squeeze(-1), self.q2(sa).squeeze(-1)

    def q1_only(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        # The actor loss uses Q1 only (Fujimoto 2018, Alg. 1): half the critic cost per actor step.
        return self.q1(torch.cat([state, action], dim=-1)).squeeze(-1)


class GRUEstimator(nn.Module):
    """GRU over the H-step observation block -> de-pointing estimate (degrees) for every row.

    Inputs are the raw rows (positions, powers, evaluation angle), standardised with statistics fitted
    once from warm-up data (``fit_normalizer``) and kept in buffers, so they travel with the weights to
    EnvRunners and into checkpoints.  (A translation-equivariant variant -- positions relative to the
    formation centre, powers relative to their mean -- generalised worse on random-walk data, where
    the UAVs are often off the main lobe and only the prior |dep| ~ rms is informative.)  With the
    matcher's estimate in the observation (``observation.include_estimate``) the GRU is a residual on that
    estimate, and reads positions relative to it (see ``_inputs``).

    The output for row k estimates the de-pointing at that row's time step: the last row is the
    current estimate, row H-2 the previous one, which gives the estimate's rate from one block (no
    recurrent state has to be carried between env steps).
    """

    def __init__(self, layout: ObsLayout, hidden: int = 64, num_layers: int = 1):
        super().__init__()
        self.layout = layout
        n_in = layout.n_features + (layout.dims if layout.anchor_at is not None else 0)
        self.gru = nn.GRU(n_in, hidden, num_layers=num_layers, batch_first=True)
        self.head = nn.Linear(hidden, layout.dims)
        if layout.anchor_at is not None:
            # Residual on the anchor measurement (the Kalman tracker's estimate where the row has one, else
            # the per-step match): the GRU starts as exactly that measurement and only learns what the
            # history adds (smoothing, lock recovery) -- it cannot do worse early on.
            nn.init.zeros_(self.head.weight)
            nn.init.zeros_(self.head.bias)
        self.register_buffer("feat_mean", torch.zeros(n_in))
        self.register_buffer("feat_std", torch.ones(n_in))
        # Scale of the targets (deg): the net predicts dep / dep_scale.
        self.register_buffer("dep_scale", torch.ones(1))

    @torch.no_grad()
    def fit_normalizer(self, obs_block: torch.Tensor, dep: torch.Tensor) -> None:
        """Standardisation from a sample of blocks (B, H, F) and their current de-pointing (B, d)."""
        f = self._inputs(obs_block).reshape(-1, self.feat_mean.numel())
        self.feat_mean.copy_(f.mean(0))
        self.feat_std.copy_(f.std(0).clamp_min(1e-3))
        target = dep - self.anchor(obs_block)[:, -1] if self.layout.anchor_at is not None else dep
        self.dep_scale.copy_(target.pow(2).mean().sqrt().clamp_min(1e-3).reshape(1))

    def _columns(self, obs_block: torch.Tensor, at: int) -> torch.Tensor:
        return obs_block[..., at: at + self.layout.dims]

    def anchor(self, obs_block: torch.Tensor) -> torch.Tensor:
        """The measurement the GRU refines (B, H, d), degrees (``ObsLayout.anchor_at``)."""
        return self._columns(obs_block, self.layout.anchor_at)

    def scaled_correction(self, obs_block: torch.Tensor, current: torch.Tensor, scale: float) -> torch.Tensor:
        """The current estimate (B, d) with the GRU's correction to its anchor multiplied by ``scale`` (the
        measurement gate, ``InferencePolicy.estimate_scale``; 0: the anchor itself); unchanged at scale 1 or
        without an anchor."""
        if scale == 1.0 or self.layout.anchor_at is None:
            return current
        anchor = self.anchor(obs_block)[:, -1]
        return anchor + scale * (current - anchor)

    def _inputs(self, obs_block: torch.Tensor) -> torch.Tensor:
        """The rows the GRU reads.  With a measurement in the block, positions and measured angles are
        taken relative to the latest anchor (which is appended on its own): the residual to learn is
        ~0.01 deg, far below the spread of absolute positions, so it has to be visible in the inputs."""
        lay = self.layout
        if lay.anchor_at is None:
            return obs_block
        anchor = self.anchor(obs_block)[:, -1:, :]  # (B, 1, d)
        b, h, _ = obs_block.shape
        pos = obs_block[..., : lay.n_pos].reshape(b, h, lay.n_uavs, lay.dims) - anchor[:, :, None, :]
        parts = [pos.reshape(b, h, -1), obs_block[..., lay.n_pos: lay.estimate_at],
                 self._columns(obs_block, lay.estimate_at) - anchor]
        if lay.kalman_at is not None:
            parts += [self._columns(obs_block, lay.kalman_at) - anchor, obs_block[..., lay.kalman_std]]
        return torch.cat(parts + [anchor.expand(b, h, lay.dims)], dim=-1)

    def forward(self, obs_block: torch.Tensor) -> torch.Tensor:
        """obs_block (B, H, F) -> estimates (B, H, d) in degrees."""
        out, _ = self.gru((self._inputs(obs_block) - self.feat_mean) / self.feat_std)
        delta = self.head(out) * self.dep_scale
        return delta if self.layout.anchor_at is None else self.anchor(obs_block) + delta


class StateFeaturizer(nn.Module):
    """Observation block -> estimated state S-hat (paper III-C, Table I).

    With the GRU: S-hat = UAV positions relative to the estimated beam direction (N*d values, UAV-major)
    plus, if ``use_rate``, the estimate's change since the previous step (d values).  With the matcher's
    estimate in the observation, positions are taken relative to it instead (the frame of ``offset``
    actions) and the GRU's correction to it (d values) is added.  Positions are
    divided by the position spread of the warm-up data so the actor/critic see O(1) inputs.
    Without a GRU ("no-GRU" ablation of Fig. 4) S-hat is the whole standardised block, flattened.
    """

    def __init__(self, layout: ObsLayout, use_gru: bool, use_rate: bool):
        super().__init__()
        self.layout = layout
        self.use_gru = use_gru
        self.use_rate = use_rate and use_gru
        self.register_buffer("pos_scale", torch.ones(1))
        self.register_buffer("rate_scale", torch.ones(1))
        self.register_buffer("obs_mean", torch.zeros(layout.n_features))
        self.register_buffer("obs_std", torch.ones(layout.n_features))

    @property
    def state_dim(self) -> int:
        lay = self.layout
        if not self.use_gru:
            return lay.horizon * lay.n_features
        return lay.n_pos + (lay.dims if self.use_rate else 0) + (lay.dims if self.anchored else 0)

    @property
    def anchored(self) -> bool:
        """Positions relative to the measurement in the observation (``ObsLayout.anchor_at``: the frame of
        offset actions), plus the GRU's correction to it."""
        return self.layout.anchor_at is not None and self.use_gru

    def per_uav_slices(self) -> list[list[int]]:
        """Column indices of S-hat that belong to each UAV (for ctde_local actors)."""
        lay = self.layout
        if not self.use_gru:
            # A block-only state has no per-UAV split: every actor sees everything.
            return [list(range(self.state_dim))] * lay.n_uavs
        shared = list(range(lay.n_pos, self.state_dim))  # the rate is common knowledge
        return [list(range(i * lay.dims, (i + 1) * lay.dims)) + shared for i in range(lay.n_uavs)]

    @torch.no_grad()
    def fit_normalizer(self, obs_block: torch.Tensor, dep_change: torch.Tensor) -> None:
        """Scales from warm-up blocks (B, H, F) and the true de-pointing's one-step change (B, d)."""
        f = obs_block[:, -1, :]
        self.obs_mean.copy_(f.mean(0))
        self.obs_std.copy_(f.std(0).clamp_min(1e-3))
        # one scale for all position columns keeps the formation's geometry (UAV spacing) undistorted
        self.pos_scale.copy_(f[:, : self.layout.n_pos].std().clamp_min(1e-3).reshape(1))
        # the rate is ~100x smaller than positions: give it its own O(1) scale
        self.rate_scale.copy_(dep_change.pow(2).mean().sqrt().clamp_min(1e-6).reshape(1))

    def forward(self, obs_block: torch.Tensor, estimates: torch.Tensor | None) -> torch.Tensor:
        """obs_block (B, H, F), estimates (B, H, d) from the GRU (or None) -> S-hat (B, state_dim)."""
        lay = self.layout
        if not self.use_gru:
            x = (obs_block - self.obs_mean) / self.obs_std
            return x.reshape(x.shape[0], -1)
        pos = obs_block[:, -1, : lay.n_pos].reshape(-1, lay.n_uavs, lay.dims)
        est = estimates[:, -1, :]
        parts = []
        if self.anchored:
            # the frame offset actions are given in: the latest measurement; the GRU says how far off it is
            anchor = obs_block[:, -1, lay.anchor_at: lay.anchor_at + lay.dims]
            parts = [(pos - anchor[:, None, :]).reshape(-1, lay.n_pos) / self.pos_scale,
                     (est - anchor) / self.pos_scale]
        else:
            parts = [(pos - est[:, None, :]).reshape(-1, lay.n_pos) / self.pos_scale]
        if self.use_rate:
            parts.append((estimates[:, -1, :] - estimates[:, -2, :]) / self.rate_scale)
        return torch.cat(parts, dim=-1)


class Actors(nn.Module):
    """The team's deterministic tanh actors: one joint actor (centralized) or one per UAV (ctde).

    ``input_index[i]`` lists the S-hat columns actor i sees; actor i emits ``out_dims[i]`` actions and
    the joint action is their concatenation in UAV order (what the env and the shared critic expect).
    """

    def __init__(self, state_dim: int, input_index: list[list[int]], out_dims: list[int], hidden,
                 final_init_scale: float = 1e-2):
        super().__init__()
        self.nets = nn.ModuleList(mlp(len(ix), hidden, od, nn.Tanh()) for ix, od in zip(input_index, out_dims))
        # Start from (nearly) zero displacement: a freshly initialised tanh actor emits roughly constant
        # actions, which march every UAV into the test-area wall within ~50 steps, far from the beam,
        # where the critic sees nothing to learn from.  (DDPG's small final-layer init; Fujimoto's TD3
        # code keeps PyTorch's default -- see docs/algorithm.md.)
        with torch.no_grad():
            for net in self.nets:
                last = net[-2]
                last.weight.mul_(final_init_scale)
                last.bias.mul_(final_init_scale)
        full = list(range(state_dim))
        self._select = [None if ix == full else ix for ix in input_index]
        for k, ix in enumerate(self._select):
            if ix is not None:
                self.register_buffer(f"_ix{k}", torch.as_tensor(ix, dtype=torch.long), persistent=False)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        outs = []
        for k, net in enumerate(self.nets):
            x = state if self._select[k] is None else state.index_select(-1, getattr(self, f"_ix{k}"))
            outs.append(net(x))
        return outs[0] if len(outs) == 1 else torch.cat(outs, dim=-1)
