"""Agent ids (env/agent_ids.py): the one builder and parser of ``uav_<i>``, used by the env and the policies."""

from __future__ import annotations

import pytest

from rllib_depoint.env.agent_ids import agent_id, agent_ids, in_uav_order, uav_index


def test_ids_round_trip_and_sort_by_uav_not_text():
    assert agent_ids(3) == ["uav_0", "uav_1", "uav_2"] and agent_id(11) == "uav_11"
    assert [uav_index(a) for a in agent_ids(12)] == list(range(12))
    assert in_uav_order(["uav_10", "uav_2", "uav_0"]) == ["uav_0", "uav_2", "uav_10"]  # not "uav_10" < "uav_2"


@pytest.mark.parametrize("bad", ["team_critic", "uav_", "uav_x", "drone_1", "uav_-1"])
def test_a_foreign_id_is_named(bad):
    with pytest.raises(ValueError, match="not a UAV agent id"):
        uav_index(bad)


def test_the_env_and_the_policy_modules_use_them():
    from rllib_depoint.env import DepointParallelEnv
    from rllib_depoint.policies.td3_config import uav_module_id

    env = DepointParallelEnv(n_uavs=3)
    assert env.possible_agents == agent_ids(3)
    assert [uav_module_id(i) for i in range(3)] == agent_ids(3)
