"""The training loop of GRU-TD3 as a native RLlib algorithm on the new API stack: ``TD3Training``, the base
of ``TD3`` (td3_config.py, beside its ``TD3Config``, as RLlib's SAC keeps ``SACConfig`` and ``SAC``).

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
from typing import Any, Dict

import numpy as np
import torch
from ray.rllib.algorithms.algorithm import Algorithm
from ray.rllib.algorithms.algorithm_config import AlgorithmConfig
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

from .buffer import FlatReplayBuffer
from .episodes import EpisodeHoldout, episodes_to_rows
from .finite import NonFiniteGuard, finite_rows, scenario_hint
from .gru_warm_start import warm_start_rows
from .rl_modules import ACTIONS, DEP, DEP_NEXT, HOLDOUT, NEXT_OBS, OBS, REWARDS, STEP, TERMINATEDS
from .state_cache import ITERATION, ROW_ID, ROW_SLOT

TD3_STATE = "td3"


class TD3Training(Algorithm):
    """GRU-TD3's training (see module docstring); ``TD3`` (td3_config.py) adds its default config, so this
    module needs nothing of the config's."""

    @override(Algorithm)
    def setup(self, config: AlgorithmConfig) -> None:  # a TD3Config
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
        # The GRU's cadence: one training round (or, per-update, one gate) per episode's worth of rows
        # collected, whatever the number of envs stepped together -- K envs per runner bring K episodes in
        # the time 1 env brings one, and counting one round per K episodes (as before) gave the GRU 1/K of
        # the rounds and gates per env step (issue 20: 4 envs lost 2D 2 UAVs accuracy).  Per episode of
        # rows, not per whole episode: with fragments of rollout_fragment_length steps the K episodes
        # arrive interleaved, and a round every episode.length rows keeps the acting GRU refreshed as
        # often per env step as with 1 env (rounds bunched at the end of K episodes would not).
        self._gru_rows = scen.episode.length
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
            rounds = st["since_gru"] // self._gru_rows if est.kind == "gru" else 0
            if rounds and est.train_every == "episode":
                # one round per episode of rows that arrived, oldest first (several only when one sample
                # brings more than an episode of rows: many envs x runners x fragment); the remainder counts on
                for r in range(rounds):
                    self._train_estimator(self._gru_rows, skip=(rounds - 1 - r) * self._gru_rows)
            elif rounds:
                # per-update GRU training: the gate still decides once per fresh episode of rows (gating
                # again with no update in between would change nothing)
                self._gate_estimator()
            if rounds:
                st["since_gru"] -= rounds * self._gru_rows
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
            rows, slots, ids = self._buffer.sample_with_ids(k * bs)
            if self.config.cache_estimated_states:
                # each row's identity and the iteration: the learner computes S-hat once per row and acting
                # GRU within an iteration (state_cache.py)
                rows.update({ROW_SLOT: slots, ROW_ID: ids, ITERATION: np.full(k * bs, self.iteration, np.int64)})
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
        ec = self.config.estimator_settings
        warm = self._warm_start_rows() if ec.kind == "gru" and ec.warm_start.episodes else None
        if warm is not None and ec.warm_start.keep > 0:
            self._warm = warm  # later GRU rounds draw from them (_warm_pool)
        if warm is not None:
            # the GRU's inputs are scaled for the warm start's formations as well as for the random warm-up
            # (the featurizer's rate statistics stay the warm-up's: it never sees the warm-start rows)
            take = np.random.default_rng([int(self.config.seed or 0), 20_202]).permutation(len(warm[DEP]))[:n]
            obs_all = np.concatenate([obs, warm[NEXT_OBS][take]])
            dep_all = np.concatenate([dep, warm[DEP_NEXT][take]])
            self.learner_group.foreach_learner(lambda learner: learner.fit_normalizer(
                obs_all, dep_all, dep_next, featurizer_rows=len(obs)))
        else:
            self.learner_group.foreach_learner(lambda learner: learner.fit_normalizer(obs, dep, dep_next))
        self._td3["fitted"] = True
        if ec.kind == "gru":
            # Pre-train on the warm-up data (and the warm start's, if any) so the first policy actions use a
            # working estimate.  With a measurement to refine, the gate decides on the held-out warm-up
            # episodes whether the pre-trained GRU acts (otherwise the untrained GRU, i.e. exactly that
            # measurement, does); without one there is nothing better to keep, and the pre-trained GRU acts.
            if warm is not None:
                self._train_warm_start(warm)
            else:
                self._train_estimator(len(self._buffer), gate=False)
            self._td3["since_gru"] = 0  # the warm-up data is trained on: the per-episode cadence starts here
            if self._layout.anchor_at is not None:
                self._gate_estimator()
            else:
                self.learner_group.foreach_learner(lambda learner: learner._team.accept())
        self._sync_actors()

    def _warm_start_rows(self) -> Dict[str, np.ndarray]:
        ws = self.config.estimator_settings.warm_start
        return warm_start_rows(self.config.scenario_config(), ws.episodes, ws.action_noise, self.config.seed or 0)

    def _warm_pool(self) -> Dict[str, np.ndarray] | None:
        """The warm-start rows later GRU rounds draw ``warm_start.keep`` of their rows from (None: not kept).
        Not checkpointed: a restored run simulates them again, the same rows (deterministic in the seed)."""
        ws = self.config.estimator_settings.warm_start
        if not (ws.episodes and ws.keep > 0):
            return None
        if getattr(self, "_warm", None) is None:
            self._warm = self._warm_start_rows()
        return self._warm

    def _train_warm_start(self, warm: Dict[str, np.ndarray]) -> None:
        """The GRU's warm start (gru_warm_start.py): ``warm_start.epochs`` passes over the simulated rows
        together with the warm-up data (held-out episodes excluded), before the policy first acts."""
        ec = self.config.estimator_settings
        own = self._buffer.gather(self._buffer.sample_indices_where(len(self._buffer), HOLDOUT, 0.0))
        rows = {k: np.concatenate([warm[k], own[k].astype(warm[k].dtype)]) for k in (NEXT_OBS, DEP, DEP_NEXT)}
        seed = (self.config.seed or 0) * 100_003 + self._td3["gru_trainings"]
        self.learner_group.foreach_learner(
            lambda learner: learner.train_estimator(rows, ec.warm_start.epochs, ec.batch_size, seed))
        self._td3["gru_trainings"] += 1
        self.metrics.log_value("td3/gru_warm_start_rows", len(rows[DEP]), window=1)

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

    def _train_estimator(self, n_rows: int, gate: bool = True, skip: int = 0) -> None:
        """One GRU training round: ``epochs`` passes over ``n_rows`` rows -- the latest rows but the newest
        ``skip`` ones (paper: the episode just collected) or, with ``data: buffer``, as many rows drawn
        from the whole replay buffer (more independent de-pointing trajectories: far less overfitting).
        Rows of held-out episodes never train the GRU.

        With ``gate`` the held-out pool first decides whether the previous round's candidate replaces the
        acting GRU (``_gate_estimator``)."""
        ec = self.config.estimator_settings
        if gate:
            self._gate_estimator()
        if ec.data == "episode":
            rows = self._buffer.latest(n_rows + skip)
            train = rows[HOLDOUT][:n_rows] == 0.0
            rows = {k: v[:n_rows][train] for k, v in rows.items()}
            epochs = ec.epochs
        else:
            n_draw = min(n_rows, len(self._buffer)) * ec.epochs
            pool = self._warm_pool()
            n_warm = int(round(n_draw * ec.warm_start.keep)) if pool is not None else 0
            rows = self._buffer.gather(self._buffer.sample_indices_where(n_draw - n_warm, HOLDOUT, 0.0))
            if n_warm:  # (the buffer's generator: checkpointed, so a resumed run draws the same rows)
                ix = self._buffer.rng.integers(0, len(pool[DEP]), size=n_warm)
                rows = {k: np.concatenate([rows[k], pool[k][ix].astype(rows[k].dtype)])
                        for k in (NEXT_OBS, DEP, DEP_NEXT)}
            epochs = 1
        rows = {k: rows[k] for k in (NEXT_OBS, DEP, DEP_NEXT)}
        seed = (self.config.seed or 0) * 100_003 + self._td3["gru_trainings"]
        self.learner_group.foreach_learner(
            lambda learner: learner.train_estimator(rows, epochs, ec.batch_size, seed)
        )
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
