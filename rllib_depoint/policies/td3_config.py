"""``TD3Config``: the settings of GRU-TD3, and ``TD3``, the algorithm they build (its training loop:
``TD3Training`` in td3_training.py), side by side as in RLlib's SAC.

Its TD3 and GRU defaults come from the typed policy schema (``TD3Settings()`` / ``EstimatorSettings()`` in
policies/config.py); ``validate()`` rejects RLlib settings this TD3 does not honour instead of ignoring them.
"""

from __future__ import annotations

import functools
from typing import Any, Dict, List

import gymnasium as gym
import numpy as np
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig, NotProvided
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.utils.annotations import override

from ..env import load_scenario, obs_layout
from ..env.agent_ids import agent_id
from ..env.parallel import OBS_LIMIT
from ..errors import UserInputError
from .callbacks import DepointMetricsCallback
from .config import EstimatorSettings, estimator_config_dict, td3_training_fields
from .critics import use_batched_critics
from .env_runners import TD3MultiAgentEnvRunner, TD3SingleAgentEnvRunner
from .gru_warm_start import check_warm_start_scenario
from .learner import TEAM_CRITIC_ID, TD3TorchLearner
from .nets import ObsLayout, StateFeaturizer
from .overrides import apply_depoint_overrides
from .rl_modules import TD3ActorRLModule, TD3TorchRLModule, TeamCriticRLModule
from .td3_training import TD3Training


def uav_module_id(i: int) -> str:
    return agent_id(i)


def _map_agent_to_module(agent_id, *args, **kwargs) -> str:
    # Env agent "uav_i" is driven by actor module "uav_i" (a module-level function: it must pickle).
    return str(agent_id)


class TD3Config(AlgorithmConfig):
    """TD3 (Fujimoto et al. 2018 defaults) with a GRU de-pointing estimator; see ``training()``."""

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class or TD3)
        # --- TD3 (Fujimoto 2018) and the GRU estimator (estimator_config): the defaults of the typed
        # policy schema, TD3Settings() / EstimatorSettings() in policies/config.py, the one source the
        # policy YAMLs follow too (gamma, tau, actor_lr, critic_lr, train_batch_size_per_learner = the TD3
        # minibatch, hidden, policy_delay, target_noise(_clip), exploration_noise,
        # num_steps_sampled_before_learning_starts, updates_per_env_step, replay_buffer_capacity) ---
        for name, value in td3_training_fields().items():
            setattr(self, name, value)
        # --- speed ---
        self.minibatches_per_update = 50  # TD3 steps per learner_group.update() call
        self.torch_num_threads = 1
        # both critics as one stacked module (critics.BatchedTwinQ) or two nn.Sequential critics (nets.TwinQ,
        # the implementation before issue 20); None: whichever measured faster for the width (critics.py)
        self.batched_critics = None
        # S-hat computed once per buffer row and acting GRU within an iteration (state_cache.py), or, False,
        # for every draw (the implementation before 2026-12-25 pm; benchmarks/bench_td3.py's reference)
        self.cache_estimated_states = True
        # --- structure / estimator / task ---
        self.structure = "centralized"
        self.env_steps_per_iteration = 1000
        self.metrics_start_step = 50  # de-pointing RMSE counts steps >= this (the reward's start)
        # --- RLlib settings that suit TD3 on this env ---
        self.rollout_fragment_length = 50
        self.num_env_runners = 0
        self.callbacks_class = DepointMetricsCallback
        self.normalize_actions = False  # the env's action space already is [-1, 1]
        self.clip_actions = True
        self.min_sample_timesteps_per_iteration = 0
        self.min_time_s_per_iteration = 0
        # remote EnvRunners that die (a killed process, a crashed node) are restarted by Ray and re-synced
        # by RLlib before the next training step; training goes on with the healthy ones meanwhile
        self.restart_failed_env_runners = True
        self.max_num_env_runner_restarts = 1000
        self.delay_between_env_runner_restarts_s = 5.0  # after an exception inside a runner (RLlib: 60)
        # --- sweeps (rllib_depoint/tune) ---
        # dotted policy/scenario YAML fields (and their bases) that `validate()` resolves through
        # load_policy_config / load_scenario into the fields above: how a Tune sample reaches TD3
        # (overrides.apply_depoint_overrides has the layout); empty: the config is used as it is
        self.depoint_overrides: Dict[str, Any] = {}
        # MLflow settings of a sweep trial (tune/tracking.py's RLlib callback reads them); empty: untracked
        self.depoint_tracking: Dict[str, Any] = {}
        # RLlib's DQN/SAC setting, not used here (TD3 keeps its own flat buffer: replay_buffer_capacity);
        # validate() rejects a non-empty one instead of ignoring it
        self.replay_buffer_config: Dict[str, Any] = {}

    @override(AlgorithmConfig)
    def training(
        self, *, tau=NotProvided, actor_lr=NotProvided, critic_lr=NotProvided, hidden=NotProvided,
        policy_delay=NotProvided, target_noise=NotProvided, target_noise_clip=NotProvided,
        exploration_noise=NotProvided, num_steps_sampled_before_learning_starts=NotProvided,
        updates_per_env_step=NotProvided, replay_buffer_capacity=NotProvided,
        minibatches_per_update=NotProvided, torch_num_threads=NotProvided, batched_critics=NotProvided,
        cache_estimated_states=NotProvided, structure=NotProvided,
        estimator_config=NotProvided, env_steps_per_iteration=NotProvided, metrics_start_step=NotProvided,
        replay_buffer_config=NotProvided, **kwargs,
    ) -> TD3Config:
        super().training(**kwargs)
        if replay_buffer_config is not NotProvided:  # accepted so that validate() can say what to use instead
            self.replay_buffer_config = replay_buffer_config
        for name, value in dict(
            tau=tau, actor_lr=actor_lr, critic_lr=critic_lr, hidden=hidden, policy_delay=policy_delay,
            target_noise=target_noise, target_noise_clip=target_noise_clip, exploration_noise=exploration_noise,
            num_steps_sampled_before_learning_starts=num_steps_sampled_before_learning_starts,
            updates_per_env_step=updates_per_env_step, replay_buffer_capacity=replay_buffer_capacity,
            minibatches_per_update=minibatches_per_update, torch_num_threads=torch_num_threads,
            batched_critics=batched_critics, cache_estimated_states=cache_estimated_states,
            structure=structure, env_steps_per_iteration=env_steps_per_iteration,
            metrics_start_step=metrics_start_step,
        ).items():
            if value is not NotProvided:
                setattr(self, name, value)
        if estimator_config is not NotProvided:  # validated through EstimatorSettings, kept a plain dict
            self.estimator_config = estimator_config_dict({**self.estimator_config, **dict(estimator_config)})
        return self

    @property
    def estimator_settings(self) -> EstimatorSettings:
        """The GRU settings, typed.  ``estimator_config`` holds their plain-dict form, because RLlib
        serialises it into the RLModule model_config."""
        return EstimatorSettings.model_validate(self.estimator_config)

    # ------------------------------------------------------------------------------ derived settings
    def scenario_config(self):
        ec = dict(self.env_config or {})
        if "scenario" not in ec:
            raise ValueError("TD3Config needs env_config['scenario'] (a scenario YAML path or dict)")
        return load_scenario(ec["scenario"], n_uavs=ec.get("n_uavs"))

    def obs_layout(self) -> ObsLayout:
        return obs_layout(self.scenario_config())

    @property
    def is_team_structure(self) -> bool:
        return self.structure != "centralized"

    def actor_module_ids(self) -> List[str]:
        if not self.is_team_structure:
            return [DEFAULT_MODULE_ID]
        return [uav_module_id(i) for i in range(self.obs_layout().n_uavs)]

    def critic_module_id(self) -> str:
        return TEAM_CRITIC_ID if self.is_team_structure else DEFAULT_MODULE_ID

    def _td3_module_config(self, action_dim: int, input_index=None) -> Dict[str, Any]:
        lay = self.obs_layout()
        return {
            "layout": lay.to_dict(),
            "hidden": list(self.hidden), "estimator": dict(self.estimator_config), "action_dim": action_dim,
            "input_index": input_index, "exploration_noise": self.exploration_noise,
            "batched_critics": use_batched_critics(self.hidden, self.batched_critics),
        }

    def _spaces(self):
        lay = self.obs_layout()
        obs = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, shape=(lay.horizon, lay.n_features), dtype=np.float32)
        return lay, obs

    @override(AlgorithmConfig)
    def get_default_rl_module_spec(self) -> RLModuleSpec:
        lay, _ = self._spaces()
        if not self.is_team_structure:
            return RLModuleSpec(module_class=TD3TorchRLModule, model_config=self._td3_module_config(lay.n_pos))
        return RLModuleSpec(module_class=TD3ActorRLModule, model_config=self._td3_module_config(lay.dims))

    def team_multi_rl_module_spec(self, inference_only: bool = False) -> MultiRLModuleSpec:
        """CTDE: one actor module per UAV (+ GRU copy) and the one shared critic (learner_only)."""
        lay, obs_space = self._spaces()
        est = self.estimator_settings
        feat = StateFeaturizer(lay, use_gru=est.kind == "gru", use_rate=est.use_rate)
        local = self.structure == "ctde_local"
        act_space = gym.spaces.Box(-1.0, 1.0, shape=(lay.dims,), dtype=np.float32)
        specs = {}
        for i, index in enumerate(feat.per_uav_slices()):
            specs[uav_module_id(i)] = RLModuleSpec(
                module_class=TD3ActorRLModule, observation_space=obs_space, action_space=act_space,
                inference_only=inference_only,
                model_config=self._td3_module_config(lay.dims, input_index=index if local else None),
            )
        if not inference_only:
            joint = gym.spaces.Box(-1.0, 1.0, shape=(lay.n_pos,), dtype=np.float32)
            specs[TEAM_CRITIC_ID] = RLModuleSpec(
                module_class=TeamCriticRLModule, observation_space=obs_space, action_space=joint,
                learner_only=True, model_config=self._td3_module_config(lay.n_pos),
            )
        return MultiRLModuleSpec(rl_module_specs=specs)

    @override(AlgorithmConfig)
    def get_multi_rl_module_spec(self, *, env=None, spaces=None, inference_only=False, policy_dict=None,
                                 single_agent_rl_module_spec=None) -> MultiRLModuleSpec:
        if self.is_team_structure and self._rl_module_spec is None:
            return self.team_multi_rl_module_spec(inference_only=inference_only)
        return super().get_multi_rl_module_spec(env=env, spaces=spaces, inference_only=inference_only,
                                                policy_dict=policy_dict,
                                                single_agent_rl_module_spec=single_agent_rl_module_spec)

    @override(AlgorithmConfig)
    def get_default_learner_class(self):
        return TD3TorchLearner

    def _finalize_structure(self) -> None:
        """Pick the EnvRunner class and the agent -> module mapping the structure needs.

        The team structures run the multi-agent env (agent uav_i -> module uav_i); the centralized one
        the team gymnasium env with a single module.  Our EnvRunner subclasses add the exact-resume
        env snapshot; a user-supplied EnvRunner class is kept.
        """
        if self._is_frozen:
            return
        if self.env_runner_cls in (None, TD3SingleAgentEnvRunner, TD3MultiAgentEnvRunner):
            self.env_runner_cls = TD3MultiAgentEnvRunner if self.is_team_structure else TD3SingleAgentEnvRunner
        if self.is_team_structure and self.env_config and "scenario" in self.env_config:
            ids = self.actor_module_ids()
            if set(self.policies or ()) != set(ids):
                self.multi_agent(policies=set(ids), policy_mapping_fn=_map_agent_to_module)

    @override(AlgorithmConfig)
    def validate(self) -> None:
        if self.depoint_overrides and not self._is_frozen:  # sweeps: sampled YAML fields -> this config
            apply_depoint_overrides(self)
        self._finalize_structure()
        super().validate()
        if self.structure not in ("centralized", "ctde_joint", "ctde_local"):
            self._value_error(f"structure must be centralized, ctde_joint or ctde_local, got {self.structure!r}")
        if self.framework_str != "torch":
            self._value_error("TD3 is implemented for framework='torch' only")
        if self.torch_compile_learner:
            self._value_error("TD3's learner runs its own multi-minibatch loop; torch_compile_learner is unsupported")
        if self.minibatches_per_update < 1:
            self._value_error("minibatches_per_update must be >= 1")
        try:
            estimator_config_dict(self.estimator_config, "TD3Config.estimator_config")
        except UserInputError as exc:
            self._value_error(str(exc))
        if self.estimator_settings.kind == "gru" and self.estimator_settings.warm_start.episodes:
            try:
                check_warm_start_scenario(self.scenario_config())
            except ValueError as exc:
                self._value_error(str(exc))
        self._validate_rllib_settings()

    def _validate_rllib_settings(self) -> None:
        """RLlib settings this algorithm does not honour raise instead of being silently ignored -- only when
        set to something other than RLlib's default (the TD3 update, its optimizers, its minibatches and its
        buffer are this algorithm's own; see docs/algorithm.md)."""
        default = _rllib_defaults()
        ignored = {
            "lr": "TD3 has one Adam per net: set actor_lr and critic_lr (training(actor_lr=..., critic_lr=...); "
                  "policy YAML td3.actor_lr / td3.critic_lr) and the GRU's estimator_config['lr'] (estimator.lr)",
            "train_batch_size": "the TD3 minibatch is train_batch_size_per_learner (policy YAML td3.batch_size)",
            "num_epochs": "TD3 takes updates_per_env_step gradient steps per sampled env step (td3.updates_per_env_step)",
            "minibatch_size": "the TD3 minibatch is train_batch_size_per_learner (td3.batch_size); "
                              "minibatches_per_update sets how many go into one learner update",
            "shuffle_batch_per_epoch": "TD3 draws its minibatches uniformly from its replay buffer",
            "torch_skip_nan_gradients": "TD3's learner already skips a step whose loss is not finite (counted in "
                                        "num_skipped_nonfinite_lifetime); RLlib's option would apply the NaN "
                                        "gradients",
            "_model_config": "the networks are set by hidden (td3.hidden) and estimator_config (estimator.*)",
            "_learner_connector": "TD3 samples its minibatches as rows from its own replay buffer; a learner "
                                  "connector never sees them",
            "_torch_lr_scheduler_classes": "TD3 steps its optimizers itself with the fixed actor_lr / critic_lr",
            "_torch_grad_scaler_class": "TD3 steps its optimizers itself (no mixed-precision grad scaler)",
        }
        public = {"_model_config": "model_config", "_learner_connector": "learner_connector",
                  "_torch_lr_scheduler_classes": "_torch_lr_scheduler_classes",
                  "_torch_grad_scaler_class": "_torch_grad_scaler_class"}
        for name, instead in ignored.items():
            value = getattr(self, name, None)
            if value != getattr(default, name, None):
                self._value_error(f"TD3Config: `{public.get(name, name)}` ({value!r}) is not used by this TD3 and "
                                  f"would be ignored: {instead}.  Leave it at RLlib's default "
                                  f"({getattr(default, name, None)!r}).")
        if self.replay_buffer_config:
            self._value_error(f"TD3Config: `replay_buffer_config` ({self.replay_buffer_config!r}) is not used: TD3 "
                              "keeps its own flat replay buffer; set its size with replay_buffer_capacity "
                              "(training(replay_buffer_capacity=...); policy YAML td3.buffer_capacity).")
        if self.grad_clip is not None and not float(self.grad_clip) > 0:
            self._value_error(f"TD3Config: grad_clip must be > 0 (or None: no clipping), got {self.grad_clip!r}")
        if self.policies_to_train is not None and self.env_config and "scenario" in self.env_config:
            modules = set(self.actor_module_ids()) | {self.critic_module_id()}
            trained = set(self.policies_to_train) if not callable(self.policies_to_train) else None
            if trained is None or not modules <= trained:
                left_out = "a callable" if trained is None else f"leaves out {sorted(modules - trained)}"
                self._value_error(
                    f"TD3Config: policies_to_train ({left_out}) is not honoured: one TD3 update trains every "
                    f"actor and the shared critic together (the actor step ascends the critic just updated), "
                    f"so all of {sorted(modules)} are trained.  Leave policies_to_train at None.")


@functools.lru_cache(maxsize=1)
def _rllib_defaults() -> AlgorithmConfig:
    """RLlib's defaults of the settings ``TD3Config.validate`` checks (a plain ``AlgorithmConfig``)."""
    return AlgorithmConfig()


class TD3(TD3Training):
    """GRU-TD3 (td3_training.py has its training loop), with ``TD3Config`` as its default config."""

    @classmethod
    @override(TD3Training)
    def get_default_config(cls) -> TD3Config:
        return TD3Config()
