"""``TD3Config`` / ``TD3``: GRU-TD3 as a native RLlib algorithm on the new API stack.

One ``training_step`` collects ``env_steps_per_iteration`` env steps from the EnvRunners in fragments of
``rollout_fragment_length`` steps per env.  After each fragment it

1. converts the fragment's episode chunks to flat rows once and appends them to the algorithm's own
   ``FlatReplayBuffer`` (CTDE: joint team rows, see episodes.py);
2. trains the GRU estimator once per episode of collected data (paper III-C), or per update;
3. runs ``updates_per_env_step`` TD3 gradient steps per sampled env step, ``minibatches_per_update`` of
   them per ``learner_group.update(batch=...)`` call;
4. syncs the actor modules (with their GRU copies) to the EnvRunners, naming the module IDs.

The first ``num_steps_sampled_before_learning_starts`` env steps use uniformly random actions
(EnvRunner ``random_actions=True``); at their end the input normalizer is fitted on that data and the
GRU is pre-trained on it, so the policy never acts on an untrained estimate.
"""

from __future__ import annotations

import copy
import functools
from typing import Any, Dict, List

import gymnasium as gym
import numpy as np
import torch
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig, NotProvided
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.execution.rollout_ops import synchronous_parallel_sample
from ray.rllib.policy.sample_batch import MultiAgentBatch, SampleBatch
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    ENV_RUNNER_SAMPLING_TIMER,
    LEARNER_RESULTS,
    LEARNER_UPDATE_TIMER,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    SYNCH_WORKER_WEIGHTS_TIMER,
    TIMERS,
)

from ..errors import UserInputError
from .buffer import FlatReplayBuffer
from .callbacks import DepointMetricsCallback
from .config import EstimatorSettings, estimator_config_dict, td3_training_fields
from .env_runners import TD3MultiAgentEnvRunner, TD3SingleAgentEnvRunner
from .episodes import EpisodeHoldout, episodes_to_rows
from .finite import NonFiniteGuard, finite_rows, scenario_hint
from .learner import TEAM_CRITIC_ID, TD3TorchLearner
from .nets import ObsLayout, StateFeaturizer
from .rl_modules import (
    ACTIONS,
    DEP,
    DEP_NEXT,
    HOLDOUT,
    NEXT_OBS,
    OBS,
    REWARDS,
    STEP,
    TERMINATEDS,
    TD3ActorRLModule,
    TD3TorchRLModule,
    TeamCriticRLModule,
)

_OBS_LIMIT = 1e4
TD3_STATE = "td3"

def uav_module_id(i: int) -> str:
    return f"uav_{i}"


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
        minibatches_per_update=NotProvided, torch_num_threads=NotProvided, structure=NotProvided,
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
        from ..env import load_scenario

        ec = dict(self.env_config or {})
        if "scenario" not in ec:
            raise ValueError("TD3Config needs env_config['scenario'] (a scenario YAML path or dict)")
        return load_scenario(ec["scenario"], n_uavs=ec.get("n_uavs"))

    def obs_layout(self) -> ObsLayout:
        from ..env import obs_layout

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
        }

    def _spaces(self):
        lay = self.obs_layout()
        obs = gym.spaces.Box(-_OBS_LIMIT, _OBS_LIMIT, shape=(lay.horizon, lay.n_features), dtype=np.float32)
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
            from .overrides import apply_depoint_overrides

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


class TD3(Algorithm):
    """GRU-TD3 (see module docstring)."""

    @classmethod
    @override(Algorithm)
    def get_default_config(cls) -> TD3Config:
        return TD3Config()

    @override(Algorithm)
    def setup(self, config: TD3Config) -> None:
        if config.torch_num_threads:
            torch.set_num_threads(int(config.torch_num_threads))
        super().setup(config)
        lay = config.obs_layout()
        self._layout = lay
        self._actor_ids = config.actor_module_ids()
        self._critic_id = config.critic_module_id()
        self._buffer = FlatReplayBuffer(
            config.replay_buffer_capacity,
            {OBS: (lay.horizon, lay.n_features), NEXT_OBS: (lay.horizon, lay.n_features), ACTIONS: (lay.n_pos,),
             REWARDS: (), TERMINATEDS: (), DEP: (lay.dims,), DEP_NEXT: (lay.dims,), STEP: (), HOLDOUT: ()},
            seed=config.seed,
        )
        scen = config.scenario_config()
        self._episode_rows = scen.episode.length * max(1, config.num_envs_per_env_runner) * max(
            1, config.num_env_runners)
        self._td3 = {"env_steps": 0, "since_gru": 0, "update_credit": 0.0, "fitted": False, "gru_trainings": 0}
        self._holdout = EpisodeHoldout()  # which episodes the GRU never trains on (the gate's pool)
        # chunks with NaN/inf are dropped; two episodes' worth of nothing else stops the run (finite.py)
        self._nonfinite = NonFiniteGuard(2 * self._episode_rows, scenario_hint(scen))
        # sweeps: the trial's MLflow run id (tune/tracking.py), checkpointed so a restored trial continues it
        self.tracking_state: Dict[str, Any] = {}

    # ---------------------------------------------------------------------------------- training step
    @override(Algorithm)
    def training_step(self) -> None:
        cfg, st = self.config, self._td3
        warmup = max(int(cfg.num_steps_sampled_before_learning_starts), 1)
        sampled = 0
        while sampled < cfg.env_steps_per_iteration:
            if st["env_steps"] >= warmup and not st["fitted"]:
                self._fit_normalizer_and_pretrain()
            random_actions = st["env_steps"] < warmup
            with self.metrics.log_time((TIMERS, ENV_RUNNER_SAMPLING_TIMER)):
                episodes, runner_metrics = synchronous_parallel_sample(
                    worker_set=self.env_runner_group, concat=True, sample_timeout_s=cfg.sample_timeout_s,
                    random_actions=random_actions, _uses_new_env_runners=True, _return_metrics=True,
                )
            self.metrics.aggregate(runner_metrics, key=ENV_RUNNER_RESULTS)
            rows, dropped, chunks, what = finite_rows(
                episodes, lambda eps: episodes_to_rows(eps, self._layout.dims, self._holdout))
            self._nonfinite.update(st, 0 if rows is None else len(rows[REWARDS]), dropped, chunks, what)
            sampled += dropped
            if rows is None:
                if not episodes and self.env_runner_group.num_remote_env_runners() > 0:
                    break  # no (healthy) remote EnvRunner answered: end the step, RLlib restores them first
                continue
            n = len(rows[REWARDS])
            self._buffer.add(rows)
            st["env_steps"] += n
            st["since_gru"] += n
            sampled += n
            if random_actions:
                continue
            synced_needed = False
            est = cfg.estimator_settings
            if est.kind == "gru" and est.train_every == "episode" \
                    and st["since_gru"] >= self._episode_rows:
                self._train_estimator(self._episode_rows)
                synced_needed = True
            elif est.kind == "gru" and st["since_gru"] >= self._episode_rows:
                # per-update GRU training: the gate still decides once per fresh episode
                self._gate_estimator()
                st["since_gru"] = 0
                synced_needed = True
            st["update_credit"] += n * float(cfg.updates_per_env_step)
            n_updates = int(st["update_credit"])
            st["update_credit"] -= n_updates
            if n_updates:
                self._run_updates(n_updates)
                synced_needed = True
            if synced_needed:
                self._sync_actors()
        self.metrics.log_value("td3/replay_buffer_size", len(self._buffer), window=1)
        self.metrics.log_value("td3/env_steps_lifetime", st["env_steps"], window=1)
        self.metrics.log_value("td3/dropped_nonfinite_rows_lifetime", st.get("dropped_nonfinite_rows", 0), window=1)
        self.metrics.log_value("td3/dropped_nonfinite_chunks_lifetime", st.get("dropped_nonfinite_chunks", 0),
                               window=1)

    def _run_updates(self, n_updates: int) -> None:
        # RLlib's convention: train_batch_size_per_learner rows per learner, so a minibatch of the whole
        # update is that times the learners; the LearnerGroup hands each learner a contiguous shard of the
        # rows, i.e. k minibatches of its own (uniform draws, so any split is as random as another)
        bs = int(self.config.train_batch_size_per_learner) * max(1, int(self.config.num_learners))
        while n_updates > 0:
            k = min(n_updates, int(self.config.minibatches_per_update))
            rows = self._buffer.sample(k * bs)
            batch = MultiAgentBatch({self._critic_id: SampleBatch(rows)}, env_steps=k * bs)
            with self.metrics.log_time((TIMERS, LEARNER_UPDATE_TIMER)):
                results = self.learner_group.update(
                    batch=batch,
                    timesteps={NUM_ENV_STEPS_SAMPLED_LIFETIME: self._td3["env_steps"]},
                )
            self.metrics.aggregate(results, key=LEARNER_RESULTS)
            n_updates -= k

    def _sync_actors(self) -> None:
        # Name the actor modules explicitly: without `policies=` RLlib syncs what the learner results
        # name, which here is only the critic's module -- EnvRunners would keep stale actors.
        with self.metrics.log_time((TIMERS, SYNCH_WORKER_WEIGHTS_TIMER)):
            self.env_runner_group.sync_weights(
                from_worker_or_learner_group=self.learner_group, policies=self._actor_ids, inference_only=True,
            )

    def _fit_normalizer_and_pretrain(self) -> None:
        n = min(len(self._buffer), 20_000)
        rows = self._buffer.latest(n)
        obs, dep, dep_next = rows[OBS], rows[DEP], rows[DEP_NEXT]
        self.learner_group.foreach_learner(lambda learner: learner.fit_normalizer(obs, dep, dep_next))
        self._td3["fitted"] = True
        if self.config.estimator_settings.kind == "gru":
            # Pre-train on the warm-up data so the first policy actions use a working estimate.  With a
            # measurement to refine, the gate decides on the held-out warm-up episodes whether the
            # pre-trained GRU acts (otherwise the untrained GRU, i.e. exactly that measurement, does);
            # without one there is nothing better to keep, and the pre-trained GRU acts.
            self._train_estimator(len(self._buffer), gate=False)
            if self._layout.anchor_at is not None:
                self._gate_estimator()
            else:
                self.learner_group.foreach_learner(lambda learner: learner._team.accept())
        self._sync_actors()

    #: rows of the gate's pool: the newest held-out rows (whole episodes, episodes.py), rewarded steps only
    GATE_POOL_ROWS = 20_000

    def _gate_estimator(self) -> None:
        """Accept the candidate GRU if it measures the held-out episodes (never trained on) better than the
        accepted one, on the steps that count (>= the reward's start step); log both, and the measurement
        they refine, on that pool."""
        pool = self._buffer.latest_where(self.GATE_POOL_ROWS, HOLDOUT, 1.0)
        keep = pool[STEP] >= float(self.config.metrics_start_step)
        if keep.sum() < self._layout.horizon:
            return  # nothing held out yet
        pool = {k: pool[k][keep] for k in (NEXT_OBS, DEP_NEXT)}
        res = _first_result(self.learner_group.foreach_learner(lambda learner: learner.gate_estimator(pool)))
        if not res:
            return
        self._td3["gru_accepted"] = self._td3.get("gru_accepted", 0) + int(res["accepted_now"])
        for key, name in (("accepted", "gru_heldout_rmse_deg"), ("candidate", "gru_candidate_heldout_rmse_deg"),
                          ("anchor", "anchor_heldout_rmse_deg")):
            if np.isfinite(res[key]):
                self.metrics.log_value(f"td3/{name}", res[key], window=1)
        self.metrics.log_value("td3/gru_accepted_lifetime", self._td3["gru_accepted"], window=1)

    def _train_estimator(self, n_rows: int, gate: bool = True) -> None:
        """One GRU training round: ``epochs`` passes over ``n_rows`` rows -- the latest rows (paper:
        the episode just collected) or, with ``data: buffer``, as many rows drawn from the whole
        replay buffer (more independent de-pointing trajectories: far less overfitting).  Rows of
        held-out episodes never train the GRU.

        With ``gate`` the held-out pool first decides whether the previous round's candidate replaces the
        acting GRU (``_gate_estimator``)."""
        ec = self.config.estimator_settings
        if gate:
            self._gate_estimator()
        if ec.data == "episode":
            rows = self._buffer.latest(n_rows)
            train = rows[HOLDOUT] == 0.0
            rows = {k: v[train] for k, v in rows.items()}
            epochs = ec.epochs
        else:
            rows = self._buffer.gather(self._buffer.sample_indices_where(
                min(n_rows, len(self._buffer)) * ec.epochs, HOLDOUT, 0.0))
            epochs = 1
        rows = {k: rows[k] for k in (NEXT_OBS, DEP, DEP_NEXT)}
        seed = (self.config.seed or 0) * 100_003 + self._td3["gru_trainings"]
        self.learner_group.foreach_learner(
            lambda learner: learner.train_estimator(rows, epochs, ec.batch_size, seed)
        )
        self._td3["since_gru"] = 0
        self._td3["gru_trainings"] += 1

    # --------------------------------------------------------------------------------- checkpointing
    @override(Algorithm)
    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        if self._check_component(TD3_STATE, components, not_components):
            state[TD3_STATE] = {
                "counters": copy.deepcopy(self._td3),
                "holdout_seen": dict(self._holdout.seen),
                "buffer": self._buffer.get_state(),
                # Local learner and local EnvRunner share the process' torch RNG (exploration and
                # target-smoothing noise); restoring it makes the next iteration bit-identical.
                "torch_rng": torch.get_rng_state(),
                "numpy_rng": np.random.get_state(),
                "tracking": dict(self.tracking_state),
            }
        return state

    @override(Algorithm)
    def set_state(self, state) -> None:
        super().set_state(state)
        if TD3_STATE in state:
            s = state[TD3_STATE]
            self._td3 = copy.deepcopy(s["counters"])
            self._holdout.seen = dict(s.get("holdout_seen", {}))
            self._buffer.set_state(s["buffer"])
            torch.set_rng_state(s["torch_rng"])
            np.random.set_state(s["numpy_rng"])
            self.tracking_state = dict(s.get("tracking", {}))


def _first_result(out):
    """The value of the first Learner's reply to ``foreach_learner`` (local or remote)."""
    if isinstance(out, list):
        return out[0] if out else None
    try:
        for r in out:
            return r.get() if hasattr(r, "get") else r
    except TypeError:
        return out
    return None
