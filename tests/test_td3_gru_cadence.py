"""The GRU's training cadence does not depend on how many envs an EnvRunner steps together (issue 20): with
``estimator.train_every: episode`` the GRU trains (and is gated) once per episode's worth of rows collected,
with ``update`` the gate decides once per episode's worth of rows -- so K=4 envs per runner give the GRU as
many rounds per env step as K=1 (before: one round per K episodes, a quarter of them with 4 envs)."""

import pytest
from conftest import short_scenario

from rllib_depoint.policies import make_algorithm_config

LENGTH = 200  # env steps per episode
WARMUP = 200
STEPS = 2_400  # env steps in all: the warm-up, then 11 episodes' worth of rows
# small nets, few TD3 updates and one GRU epoch: only the counts matter here
SMALL = {"td3.hidden": [16, 16], "td3.batch_size": 32, "td3.warmup_steps": WARMUP, "estimator.hidden": 8,
         "estimator.epochs": 1, "estimator.batch_size": 64, "td3.updates_per_env_step": 0.02}


def _counts(scenario, k: int, train_every: str) -> tuple[int, int, int]:
    """(GRU training rounds, gate calls, env steps) after one iteration of STEPS env steps with k envs."""
    cfg = make_algorithm_config(str(scenario), "policies/centralized.yaml", seed=5, env_steps_per_iteration=STEPS,
                                num_envs_per_env_runner=k, **{**SMALL, "estimator.train_every": train_every})
    algo = cfg.build_algo()
    try:
        gates = []
        inner = algo._gate_estimator
        algo._gate_estimator = lambda: (gates.append(1), inner())[1]
        algo.train()
        st = algo._td3
        return st["gru_trainings"], len(gates), st["env_steps"]
    finally:
        algo.stop()


@pytest.mark.parametrize("train_every", ["episode", "update"])
def test_four_envs_per_runner_train_and_gate_the_gru_as_often_per_env_step_as_one(ray_session, tmp_path,
                                                                                 train_every):
    scenario = short_scenario(tmp_path, LENGTH)
    one = _counts(scenario, 1, train_every)
    four = _counts(scenario, 4, train_every)
    assert one[2] == four[2] == STEPS  # the same env steps (both fragment sizes divide STEPS)
    episodes_of_rows = (STEPS - WARMUP) // LENGTH  # after the pre-training on the warm-up data
    if train_every == "episode":
        # the pre-training round, then one round per episode of rows (K=4 arrives in 200-row fragments:
        # the last partial episode's round may be one short)
        assert one[0] == 1 + episodes_of_rows
        assert abs(four[0] - one[0]) <= 1 and four[0] >= 1 + episodes_of_rows - 1
    else:
        assert one[0] == four[0] == 1  # only the pre-training round: the GRU trains inside the TD3 updates
    # gates: one per episode of rows (the YAML as written has no measurement to refine: no gate after the
    # pre-training)
    assert one[1] == episodes_of_rows
    assert abs(four[1] - one[1]) <= 1 and four[1] >= episodes_of_rows - 1
