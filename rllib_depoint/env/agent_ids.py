"""Agent ids of the multi-agent views: UAV ``i`` is agent ``uav_i`` (and its actor module ``uav_i``).

The one place ids are built and parsed: the PettingZoo/RLlib env (env/parallel.py) names its agents with
them, the TD3 config its per-UAV actor modules, and whoever orders agents or modules by UAV (the joint
action is concatenated in UAV order) sorts with ``uav_index``.
"""

from __future__ import annotations

from collections.abc import Iterable

PREFIX = "uav_"


def agent_id(i: int) -> str:
    """The id of UAV ``i`` (0-based): ``uav_<i>``."""
    return f"{PREFIX}{int(i)}"


def agent_ids(n_uavs: int) -> list[str]:
    """The ids of ``n_uavs`` UAVs in UAV order."""
    return [agent_id(i) for i in range(n_uavs)]


def uav_index(agent: object) -> int:
    """The UAV index of an agent or module id (``uav_3`` -> 3); ``ValueError`` naming it otherwise."""
    text = str(agent)
    head, _, tail = text.rpartition("_")
    if head + "_" != PREFIX or not tail.isdigit():
        raise ValueError(f"{text!r} is not a UAV agent id (expected {PREFIX}<index>, e.g. {agent_id(0)})")
    return int(tail)


def in_uav_order(ids: Iterable[object]) -> list:
    """``ids`` sorted by their UAV index (``uav_2`` before ``uav_10``)."""
    return sorted(ids, key=uav_index)
