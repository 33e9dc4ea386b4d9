"""Typed policy configuration: the schema of ``policies/*.yaml`` (structure, TD3 and GRU settings).

These models are the one source of the TD3 and GRU defaults: ``TD3Config()`` (policies/algorithm.py)
takes its defaults from ``TD3Settings()`` and ``EstimatorSettings()`` through ``td3_training_fields``, the
shipped YAMLs spell out the same values (tests/test_config_defaults.py checks both), and
``TD3Config.training(estimator_config=...)`` validates the GRU settings through ``EstimatorSettings``.

Defaults are Fujimoto et al. 2018 ("the parameters of TD3 follow [17]"); the paper's GRU details are
not published, so the estimator defaults are ours (documented in docs/algorithm.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from ..config_utils import (
    Finite,
    StrictModel,
    apply_dotted_overrides,
    source_data,
    validate,
    validated_as_written,
)

Structure = Literal["centralized", "ctde_joint", "ctde_local"]

#: sane upper limits of the network and batch sizes (a typo such as 25600 must not allocate gigabytes)
MAX_WIDTH = 4096
MAX_LAYERS = 8
MAX_BATCH = 65_536
MAX_BUFFER = 10_000_000
MAX_ENVS = 256


class TD3Settings(StrictModel):
    gamma: Finite = Field(0.99, gt=0, le=1, description="discount factor, (0, 1]")
    tau: Finite = Field(0.005, gt=0, le=1, description="Polyak rate of the target networks per update, (0, 1]")
    actor_lr: Finite = Field(3e-4, gt=0, le=1, description="actor Adam learning rate, (0, 1]")
    critic_lr: Finite = Field(3e-4, gt=0, le=1, description="critic Adam learning rate, (0, 1]")
    batch_size: int = Field(256, ge=1, le=MAX_BATCH, description=f"TD3 minibatch, rows, 1..{MAX_BATCH}")
    hidden: list[Annotated[int, Field(ge=1, le=MAX_WIDTH)]] = Field(
        default_factory=lambda: [256, 256], min_length=1, max_length=MAX_LAYERS,
        description=f"hidden layer widths of actor and critics, 1..{MAX_LAYERS} layers of 1..{MAX_WIDTH} units")
    policy_delay: int = Field(2, ge=1, le=100, description="critic updates per actor and target update, 1..100")
    target_noise: Finite = Field(0.2, ge=0, le=1, description="std of the target-policy smoothing noise, in "
                                                             "action units ([-1, 1] per axis), [0, 1]")
    target_noise_clip: Finite = Field(0.5, ge=0, le=1, description="clip of the target-policy smoothing noise, "
                                                                  "action units, [0, 1]")
    exploration_noise: Finite = Field(0.1, ge=0, le=1, description="std of the Gaussian exploration noise, "
                                                                  "action units, [0, 1]")
    warmup_steps: int = Field(5000, ge=0, le=10_000_000,
                              description="env steps of uniformly random actions before the policy acts and "
                                          "learning starts (Fujimoto: 25e3 for MuJoCo; the de-pointing task is "
                                          "small, so 5000), 0..1e7")
    updates_per_env_step: Finite = Field(1.0, gt=0, le=100, description="gradient updates per env step (TD3: 1), "
                                                                       "RLlib's training_intensity convention: "
                                                                       "0.25 = one update every 4 env steps; "
                                                                       "(0, 100]")
    buffer_capacity: int = Field(1_000_000, ge=1, le=MAX_BUFFER,
                                 description=f"replay buffer capacity, rows (env steps), 1..{MAX_BUFFER}")


class WarmStartSettings(StrictModel):
    """The GRU's supervised warm start before the RL (policies/gru_warm_start.py; paper setting only)."""

    episodes: int = Field(0, ge=0, le=100_000, description="simulated episodes flown by the Kalman controller from "
                                                           "random starts, trained on by the GRU before the RL "
                                                           "begins (step actions only); 0: off, 0..100000")
    action_noise: Finite = Field(0.5, ge=0, le=2, description="largest std of the Gaussian noise on the warm-start "
                                                             "controller's actions, action units (each episode "
                                                             "draws its std uniformly below it), [0, 2]")
    epochs: int = Field(2, ge=1, le=100, description="passes over the warm-start rows (with the warm-up data), "
                                                    "1..100")
    keep: Finite = Field(0.0, ge=0, lt=1, description="share of every later GRU round's rows drawn from the "
                                                     "warm-start rows (the rest from the replay buffer), so the "
                                                     "GRU keeps measuring the held beam while the policy learns "
                                                     "to fly it; 0: only the warm start itself, [0, 1)")


class EstimatorSettings(StrictModel):
    kind: Literal["gru", "none"] = Field("gru", description="gru: the paper's GRU de-pointing estimator; none: "
                                                            "the no-GRU ablation (S-hat = the raw block)")
    hidden: int = Field(64, ge=1, le=1024, description="GRU hidden size, 1..1024")
    num_layers: int = Field(1, ge=1, le=4, description="stacked GRU layers, 1..4")
    lr: Finite = Field(1e-3, gt=0, le=1, description="GRU Adam learning rate, (0, 1]")
    use_rate: bool = Field(True, description="the estimate's change since the previous step as an extra "
                                             "actor/critic input (Table I 'delta theta'); off without a GRU")
    train_every: Literal["episode", "update"] = Field(
        "episode", description="episode: train once per episode of collected data on that episode (paper "
                               "III-C); update: one supervised step per TD3 minibatch")
    data: Literal["buffer", "episode"] = Field(
        "buffer", description="per-episode training data: buffer -- rows drawn from the whole replay buffer "
                              "(many independent de-pointing trajectories, less overfitting); episode -- the "
                              "episode just collected (the paper's wording)")
    epochs: int = Field(20, ge=1, le=1000, description="per-episode training = epochs x one episode's worth of "
                                                       "rows (batch_size rows per step), 1..1000")
    batch_size: int = Field(256, ge=1, le=MAX_BATCH, description=f"GRU minibatch, rows, 1..{MAX_BATCH}")
    gate: bool = Field(True, description="the trained GRU replaces the acting one only where it measures the "
                                         "next fresh episode (not trained on yet) better, so the acting GRU "
                                         "never gets worse than the measurement it refines; false: every "
                                         "training round acts at once")
    warm_start: WarmStartSettings = Field(default_factory=WarmStartSettings,
                                          description="supervised GRU training on simulated episodes of the "
                                                      "Kalman controller before the RL (episodes: 0 = off)")

    @model_validator(mode="after")
    def _no_rate_without_gru(self) -> EstimatorSettings:
        if self.kind == "none" and self.use_rate:
            # The rate is the change of the GRU estimate; without a GRU there is nothing to difference.
            object.__setattr__(self, "use_rate", False)
        return self


class ResidualGateSettings(StrictModel):
    """The actor's gate (experiments/residual_gate.py), the GRU gate's counterpart for the formation."""

    enabled: bool = Field(True, description="after training, choose the scale of the actor's residual formation "
                                            "on validation episodes (offset actions on a base formation only; "
                                            "0 keeps the base formation, 1 the actor as trained); false: 1")
    episodes: int = Field(200, ge=1, le=10_000, description="validation episodes per candidate scale and start "
                                                            "protocol (random, formation), 1..10000")
    scales: list[Annotated[Finite, Field(ge=0, le=1)]] = Field(
        default_factory=lambda: [0.0, 0.5, 1.0], min_length=1, max_length=21,
        description="candidate scales of the residual, each in [0, 1], 1..21 of them, scored by the validation "
                    "RMSE of the policy's measurement")
    rule: Literal["one_se", "best"] = Field(
        "one_se", description="how the (scale, measurement) candidate is picked: one_se (the simplest within one "
                              "paired standard error of the best: the base formation and the tracker's estimate "
                              "unless a learned candidate is clearly better) or best (the lowest mean; ties: the "
                              "more learned candidate)")


class EnvRunnerSettings(StrictModel):
    """Sampling (RLlib's ``AlgorithmConfig.env_runners`` naming): several envs per EnvRunner step as one batch,
    so the actor's forward pass runs once per step for all of them, and, for the centralized structure, the
    env's vectorized physics too (one ``BatchedDepointEnv`` of all of them: ``env/vector.py``; RLlib's
    multi-agent runner of the CTDE structures steps one copy per env)."""

    num_envs_per_env_runner: int = Field(1, ge=1, le=MAX_ENVS, description=f"envs each EnvRunner steps together "
                                                                         f"(one batched actor call per step), "
                                                                         f"1..{MAX_ENVS}")


class PolicyConfig(StrictModel):
    name: str = Field("policy", min_length=1, max_length=100, description="policy name (progress bar, "
                                                                          "MLflow), 1-100 chars")
    structure: Structure = Field("centralized", description="centralized (one actor moves every UAV), "
                                                            "ctde_joint (actor i sees every UAV's state) or "
                                                            "ctde_local (actor i sees its own); one shared "
                                                            "critic either way")
    td3: TD3Settings = Field(default_factory=TD3Settings, description="TD3 (Fujimoto et al. 2018)")
    estimator: EstimatorSettings = Field(default_factory=EstimatorSettings,
                                         description="GRU de-pointing estimator (paper III-C, Fig. 3)")
    env_runners: EnvRunnerSettings = Field(default_factory=EnvRunnerSettings,
                                           description="sampling: envs per EnvRunner (RLlib's env_runners)")
    residual_gate: ResidualGateSettings = Field(default_factory=ResidualGateSettings,
                                                description="actor gate: the residual formation acts only as far "
                                                            "as it measures validation episodes better")


#: ``TD3Settings`` field -> the ``TD3Config`` attribute that holds it (the other names are the same)
TD3_CONFIG_NAMES = {"batch_size": "train_batch_size_per_learner",
                    "warmup_steps": "num_steps_sampled_before_learning_starts",
                    "buffer_capacity": "replay_buffer_capacity"}


def td3_training_fields(td3: TD3Settings | None = None, estimator: EstimatorSettings | None = None
                        ) -> dict[str, Any]:
    """The ``TD3Config`` attributes (``training()`` keywords) of TD3 and GRU settings; the defaults of
    ``TD3Config()`` are ``td3_training_fields()``."""
    td3 = td3 if td3 is not None else TD3Settings()
    estimator = estimator if estimator is not None else EstimatorSettings()
    out = {TD3_CONFIG_NAMES.get(k, k): v for k, v in td3.model_dump().items()}
    out["estimator_config"] = estimator.model_dump()
    return out


def estimator_config_dict(data: dict[str, Any], source: str = "TD3Config.training(estimator_config=...)"
                          ) -> dict[str, Any]:
    """GRU settings validated through ``EstimatorSettings`` (``ConfigError`` naming the field), as the plain
    dict that travels in the RLModule model_config (RLlib serialises it)."""
    return validate(EstimatorSettings, dict(data), source).model_dump()


def load_policy_config(source: str | Path | dict[str, Any] | PolicyConfig, **overrides: Any) -> PolicyConfig:
    """Policy config from a YAML path, a dict or a config; ``overrides`` are dotted keys
    (``load_policy_config("policies/centralized.yaml", **{"td3.warmup_steps": 500})``) or sections.
    Raises ``ConfigError`` naming the bad field."""
    data, where = source_data(source, PolicyConfig)
    validated_as_written(PolicyConfig, data, where, {"--set": overrides}, written=not isinstance(source, PolicyConfig))
    data = apply_dotted_overrides(data, overrides)
    return validate(PolicyConfig, data, where)
