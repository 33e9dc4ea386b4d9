"""The exact-resume env snapshot (policies/env_runners.py) reads private EnvRunner attributes: on RLlib
2.61 both runner types have every one of them, and a runner without one (what an RLlib upgrade that
renames it looks like) fails loudly at build, at save and at restore instead of resuming inexactly."""

import pytest
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

from rllib_depoint.policies import make_algorithm_config
from rllib_depoint.policies.env_runners import (
    ENV_SNAPSHOT,
    REQUIRED_ATTRS,
    TD3MultiAgentEnvRunner,
    TD3SingleAgentEnvRunner,
)

TINY = {"td3.hidden": [8], "td3.batch_size": 16, "td3.warmup_steps": 100, "estimator.hidden": 4}


@pytest.mark.parametrize("structure, runner_cls, base", [
    ("centralized", TD3SingleAgentEnvRunner, SingleAgentEnvRunner),
    ("ctde_local", TD3MultiAgentEnvRunner, MultiAgentEnvRunner),
])
def test_snapshot_requires_the_env_runner_attributes(ray_session, monkeypatch, structure, runner_cls, base):
    cfg = make_algorithm_config("env/parabolic_1d.yaml", f"policies/{structure}.yaml", seed=0,
                                env_steps_per_iteration=100, **TINY)
    algo = cfg.build_algo()  # builds: the 2.61 runner has every attribute the snapshot reads
    try:
        runner = algo.env_runner
        assert isinstance(runner, runner_cls)
        algo.train()
        state = runner.get_state()
        assert ENV_SNAPSHOT in state
        for name in REQUIRED_ATTRS[base]:
            assert hasattr(runner, name), name
        saved = runner._shared_data
        del runner._shared_data
        with pytest.raises(RuntimeError, match=r"has no \['_shared_data'\]"):
            runner.get_state()
        with pytest.raises(RuntimeError, match=r"has no \['_shared_data'\]"):
            runner.set_state(state)
        runner._shared_data = saved
        runner.set_state(state)  # intact again: restores
    finally:
        algo.stop()
    # a runner class without one of the attributes fails at build, not at the first checkpoint
    monkeypatch.setitem(REQUIRED_ATTRS, base, REQUIRED_ATTRS[base] + ("_renamed_in_a_later_rllib",))
    with pytest.raises(Exception, match="_renamed_in_a_later_rllib"):
        make_algorithm_config("env/parabolic_1d.yaml", f"policies/{structure}.yaml", seed=0,
                              env_steps_per_iteration=100, **TINY).build_algo()
