"""EnvRunners whose checkpoint state includes the running env and the ongoing episode chunks.

RLlib's EnvRunner state holds the module and connector states only; a restored algorithm therefore
starts from freshly reset envs, and the first iteration after a restore differs from the one the
original run would have made.  To resume *exactly* (issue: same seed, no remote EnvRunners ->
identical next results) the local EnvRunner also snapshots its vector env (including the env RNGs)
and the episodes in flight.  Remote EnvRunners are not snapshotted: their sampling order is not
deterministic anyway, and their envs would be a large, slow state to ship with every checkpoint.
"""

from __future__ import annotations

import types

import cloudpickle
import ray
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

ENV_SNAPSHOT = "td3_env_snapshot"
#: the EnvRunner attributes that hold its sampling state between ``sample()`` calls (RLlib 2.61): the vector
#: env, the episode chunks in flight, the cached env-to-module output of the last observation, the reset
#: flag, the connectors' shared data and the episodes waiting for their metrics.  Single- and multi-agent
#: runners have all of them; each must exist, or the snapshot would resume inexactly without a word.
_ATTRS = ("env", "_ongoing_episodes", "_cached_to_module", "_needs_initial_reset", "_shared_data",
          "_ongoing_episodes_for_metrics", "_done_episodes_for_metrics")
REQUIRED_ATTRS = {SingleAgentEnvRunner: _ATTRS, MultiAgentEnvRunner: _ATTRS}


class _EnvSnapshotMixin:
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self._snapshots_env():  # fail at build, not at the first checkpoint hours later
            self._require_attrs()

    def _snapshots_env(self) -> bool:
        return getattr(self, "worker_index", 0) == 0 and self.config.num_env_runners == 0

    def _required_attrs(self) -> tuple:
        return next(attrs for cls, attrs in REQUIRED_ATTRS.items() if isinstance(self, cls))

    def _require_attrs(self, names=None) -> None:
        missing = [a for a in (names or self._required_attrs()) if not hasattr(self, a)]
        if missing:
            raise RuntimeError(
                f"{type(self).__name__}: the exact-resume env snapshot (policies/env_runners.py) reads the EnvRunner "
                f"attributes {list(self._required_attrs())}, written for RLlib 2.61; this RLlib ({ray.__version__}) "
                f"has no {missing}. Update _ATTRS to the attributes that hold this RLlib's sampling state.")

    def make_env(self):
        super().make_env()
        self._seed_action_spaces()

    def _seed_action_spaces(self) -> None:
        # Warm-up actions come from the action spaces' own RNGs, which gymnasium seeds from OS entropy
        # unless told otherwise: seed them from the config so a fixed seed means a fixed run.
        if self.config.seed is None or getattr(self, "env", None) is None:
            return
        base = int(self.config.seed) * 7919 + 1000 * int(getattr(self, "worker_index", 0))
        spaces = []
        if hasattr(self.env, "action_space") and not hasattr(self.env, "envs"):
            spaces.append(self.env.action_space)
        for sub in getattr(self.env, "envs", []):
            env = sub.unwrapped
            if hasattr(env, "get_action_space"):
                agents = getattr(env, "possible_agents", None) or getattr(env, "agents", [])
                spaces += [env.get_action_space(a) for a in agents]
        if hasattr(self.env, "action_space"):
            spaces.append(self.env.action_space)
        seen = set()
        for k, space in enumerate(spaces):
            if space is not None and id(space) not in seen:
                seen.add(id(space))
                space.seed(base + k)

    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        if self._snapshots_env() and self._check_component(ENV_SNAPSHOT, components, not_components):
            self._require_attrs()
            snap = {a: getattr(self, a) for a in self._required_attrs()}
            # gymnasium's SyncVectorEnv keeps the generator of env constructors it was built from,
            # which cannot pickle and is never used again after construction: leave it out.
            held = []
            vec = getattr(self, "env", None)
            while vec is not None:
                if isinstance(getattr(vec, "env_fns", None), types.GeneratorType):
                    held.append((vec, vec.env_fns))
                    vec.env_fns = None
                vec = getattr(vec, "env", None)
            try:
                state[ENV_SNAPSHOT] = cloudpickle.dumps(snap)
            finally:
                for obj, fns in held:
                    obj.env_fns = fns
        return state

    def set_state(self, state):
        super().set_state(state)
        if ENV_SNAPSHOT in state:
            snap = cloudpickle.loads(state[ENV_SNAPSHOT])
            self._require_attrs()  # setattr would otherwise add attributes RLlib never reads
            lacking = [a for a in self._required_attrs() if a not in snap]
            if lacking:
                raise RuntimeError(f"{type(self).__name__}: the checkpoint's env snapshot lacks {lacking}; it cannot "
                                   "resume this EnvRunner exactly")
            for name, value in snap.items():
                setattr(self, name, value)


class TD3SingleAgentEnvRunner(_EnvSnapshotMixin, SingleAgentEnvRunner):
    """SingleAgentEnvRunner (centralized structure) with an exact-resume env snapshot."""


class TD3MultiAgentEnvRunner(_EnvSnapshotMixin, MultiAgentEnvRunner):
    """MultiAgentEnvRunner (CTDE structures) with an exact-resume env snapshot."""
