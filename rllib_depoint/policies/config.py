"""Typed policy configuration: the schema of ``policies/*.yaml`` (structure, TD3 and GRU settings).

Defaults are Fujimoto et al. 2018 ("the parameters of TD3 follow [17]"); the paper's GRU details are
not published, so the estimator defaults are ours (documented in docs/algorithm.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from ..config_utils import StrictModel, apply_dotted_overrides, source_data, validate

Structure = Literal["centralized", "ctde_joint", "ctde_local"]


class TD3Settings(StrictModel):
    gamma: float = Field(0.99, gt=0, le=1)
    tau: float = Field(0.005, gt=0, le=1)
    actor_lr: float = Field(3e-4, gt=0)
    critic_lr: float = Field(3e-4, gt=0)
    batch_size: int = Field(256, ge=1)
    hidden: list[int] = Field(default_factory=lambda: [256, 256], min_length=1)
    policy_delay: int = Field(2, ge=1)
    target_noise: float = Field(0.2, ge=0)
    target_noise_clip: float = Field(0.5, ge=0)
    exploration_noise: float = Field(0.1, ge=0)
    #: env steps of uniformly random actions before the policy acts and learning starts
    #: (Fujimoto: 25e3 for MuJoCo; the de-pointing task is small, so 5000 by default)
    warmup_steps: int = Field(5000, ge=0)
    #: gradient updates per env step (TD3: 1)
    updates_per_env_step: float = Field(1.0, gt=0)
    buffer_capacity: int = Field(1_000_000, ge=1)


class EstimatorSettings(StrictModel):
    #: "gru": the paper's GRU de-pointing estimator; "none": the no-GRU ablation (S-hat = raw block)
    kind: Literal["gru", "none"] = "gru"
    hidden: int = Field(64, ge=1)
    num_layers: int = Field(1, ge=1, le=4)
    lr: float = Field(1e-3, gt=0)
    #: the estimate's change since the previous step as an extra actor/critic input (Table I "delta theta")
    use_rate: bool = True
    #: "episode": train once per episode of collected data on that episode (paper III-C);
    #: "update": one supervised step per TD3 minibatch
    train_every: Literal["episode", "update"] = "episode"
    #: per-episode training data: "buffer" = rows drawn from the whole replay buffer (default: many
    #: independent de-pointing trajectories, less overfitting), "episode" = the episode just collected
    #: (the paper's wording)
    data: Literal["buffer", "episode"] = "buffer"
    #: per-episode training = epochs x one episode's worth of rows (batch_size rows per step)
    epochs: int = Field(20, ge=1)
    batch_size: int = Field(256, ge=1)
    #: the trained GRU replaces the acting one only where it measures the next fresh episode (not trained
    #: on yet) better, so the acting GRU never gets worse than the measurement it refines (a residual GRU
    #: starts as exactly that measurement); false: every training round acts at once
    gate: bool = True


class PolicyConfig(StrictModel):
    name: str = "policy"
    structure: Structure = "centralized"
    td3: TD3Settings = Field(default_factory=TD3Settings)
    estimator: EstimatorSettings = Field(default_factory=EstimatorSettings)

    @model_validator(mode="after")
    def _check(self) -> PolicyConfig:
        if self.estimator.kind == "none" and self.estimator.use_rate:
            # The rate is the change of the GRU estimate; without a GRU there is nothing to difference.
            object.__setattr__(self.estimator, "use_rate", False)
        return self


def load_policy_config(source: str | Path | dict[str, Any] | PolicyConfig, **overrides: Any) -> PolicyConfig:
    """Policy config from a YAML path, a dict or a config; ``overrides`` are dotted keys
    (``load_policy_config("policies/centralized.yaml", **{"td3.warmup_steps": 500})``) or sections.
    Raises ``ConfigError`` naming the bad field."""
    data, where = source_data(source, PolicyConfig)
    data = apply_dotted_overrides(data, overrides)
    return validate(PolicyConfig, data, where)
