"""Sampled episodes -> flat replay rows, once per sample (the only place episodes are touched).

For the CTDE structures this is also where the **joint transitions** are assembled: the per-UAV
``SingleAgentEpisode``s of one ``MultiAgentEpisode`` are zipped step by step into one team row
(the common observation block, the actions of all UAVs concatenated in UAV order, the shared team
reward), because the one shared critic learns Q(S-hat_1..N, a_1..N) on the team reward.  Doing it in
the algorithm's training step, right where EnvRunners hand over their episodes, means each transition
is assembled exactly once; a learner connector would redo it for every minibatch, and an EnvRunner
callback would have to ship a second copy of the data.  See docs/algorithm.md.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from ..env.agent_ids import uav_index
from .rl_modules import ACTIONS, DEP, DEP_NEXT, HOLDOUT, NEXT_OBS, OBS, REWARDS, STEP, TERMINATEDS

#: one episode in this many is held out from GRU training: the pool on which a trained GRU must measure
#: better before it acts (algorithm.py's gate).  Whole episodes: rows of one episode share overlapping
#: observation blocks, so holding out single rows would leak
HOLDOUT_EVERY = 5


class EpisodeHoldout:
    """Numbers episodes in the order they are first seen and holds out the 2nd, 7th, 12th, ... (so a
    short run has a held-out episode early, within its warm-up)."""

    def __init__(self):
        self.seen: dict[str, int] = {}

    def __call__(self, episode_id) -> bool:
        key = str(episode_id)
        if key not in self.seen:
            self.seen[key] = len(self.seen)
            if len(self.seen) > 10_000:  # old episodes never come back: keep the map small
                for old in list(self.seen)[:5_000]:
                    self.seen[old] = -1
                self.seen = {k: v for k, v in self.seen.items() if v >= 0}
        return self.seen[key] % HOLDOUT_EVERY == 1


def _infos_dep(infos, dims: int) -> np.ndarray:
    # Reset infos carry the de-pointing too; a missing key (should not happen) becomes NaN so the GRU
    # loss would show it instead of silently training on zeros.
    out = np.full((len(infos), dims), np.nan, np.float32)
    for i, inf in enumerate(infos):
        if inf and "depointing_deg" in inf:
            out[i] = np.asarray(inf["depointing_deg"], np.float32).reshape(dims)
    return out


def single_agent_rows(episode, dims: int, episode_id=None, holdout=None) -> dict[str, np.ndarray]:
    """Rows of one ``SingleAgentEpisode`` chunk (obs_t, a_t, r_t, obs_t+1, terminal, dep_t, dep_t+1, the
    step of obs_t+1, held out or not)."""
    t = len(episode)
    obs = np.asarray(episode.get_observations(), np.float32)  # (T+1, H, F)
    infos = episode.get_infos()
    dep = _infos_dep(infos, dims)
    steps = np.array([float(inf.get("step", np.nan)) if inf else np.nan for inf in infos[1:]], np.float32)
    term = np.zeros(t, np.float32)
    if episode.is_terminated:
        term[-1] = 1.0  # truncation (the 1000-step limit) is not terminal: it bootstraps
    return {
        OBS: obs[:-1], NEXT_OBS: obs[1:], ACTIONS: np.asarray(episode.get_actions(), np.float32).reshape(t, -1),
        REWARDS: np.asarray(episode.get_rewards(), np.float32), TERMINATEDS: term,
        DEP: dep[:-1], DEP_NEXT: dep[1:], STEP: steps,
        HOLDOUT: np.full(t, float(bool(holdout(episode.id_ if episode_id is None else episode_id)))
                         if holdout is not None else 0.0, np.float32),
    }


def multi_agent_rows(episode, dims: int, holdout=None) -> dict[str, np.ndarray]:
    """Joint team rows of one ``MultiAgentEpisode`` chunk (see module docstring)."""
    agents = sorted(episode.agent_episodes, key=uav_index)
    per_agent = [episode.agent_episodes[a] for a in agents]
    lengths = {len(e) for e in per_agent}
    if len(lengths) != 1:
        # All UAVs act at every step in this env; unequal chunks would mean a broken episode.
        raise ValueError(f"agents' episode chunks differ in length: {dict(zip(agents, map(len, per_agent)))}")
    first = per_agent[0]
    rows = single_agent_rows(first, dims, episode.id_, holdout)  # the shared block, team reward, de-pointing
    rows[ACTIONS] = np.concatenate(
        [np.asarray(e.get_actions(), np.float32).reshape(len(e), -1) for e in per_agent], axis=1
    )
    return rows


def episodes_to_rows(episodes: Iterable, dims: int, holdout=None) -> dict[str, np.ndarray] | None:
    """Rows of the sampled episode chunks; ``holdout(episode_id) -> bool`` marks held-out episodes."""
    parts = []
    for ep in episodes:
        if len(ep) == 0:
            continue
        parts.append(multi_agent_rows(ep, dims, holdout) if hasattr(ep, "agent_episodes")
                     else single_agent_rows(ep, dims, holdout=holdout))
    if not parts:
        return None
    return {k: np.concatenate([p[k] for p in parts], axis=0) for k in parts[0]}
