"""EnvRunner-side metrics of the de-pointing task, reported in ``Algorithm.train()`` results under
``env_runners/``: per-episode de-pointing RMSE over the rewarded steps (``step >= start_step``), the
GRU estimate's RMSE against the true de-pointing, the collision count, and the team return.

``team_return_mean`` is the episode return of the team: the sum of the shared team reward over the
episode's steps.  RLlib's own ``episode_return_mean`` of a multi-agent episode is the *sum of the agents'*
returns (``MultiAgentEpisode.get_return``), i.e. N times the team return when each of the N UAVs receives
the team reward (the CTDE structures); for the single-agent team env the two are equal.  Averaged over the
same window of episodes as RLlib's.  The callback also works for RLlib's stock algorithms (no GRU: no
``gru_rmse_deg``).

Running sums live in ``episode.custom_data``, which RLlib carries across episode chunks (episodes are
cut at every ``sample()`` call, so the full info history is never in one chunk).
"""

from __future__ import annotations

import math

import numpy as np
from ray.rllib.callbacks.callbacks import RLlibCallback

from .rl_modules import GRU_ESTIMATE

METRIC_WINDOW = 20


def _team_reward(episode) -> float:
    """The team reward of the episode's last step: the mean of the agents' rewards of that step (each UAV
    receives the same shared reward) or the single agent's reward."""
    if hasattr(episode, "agent_episodes"):
        rewards = episode.get_rewards(-1)
        return float(np.mean(list(rewards.values()))) if rewards else 0.0
    return float(episode.get_rewards(-1))


def _return_window(env_runner) -> int:
    # the window RLlib averages episode_return_mean over (MultiAgentEnvRunner._log_episode_metrics)
    cfg = getattr(env_runner, "config", None)
    if cfg is None:
        return METRIC_WINDOW
    return max(1, int(math.ceil(cfg.metrics_num_episodes_for_smoothing / (cfg.num_env_runners or 1))))


def _last_info(episode) -> dict:
    if hasattr(episode, "agent_episodes"):  # MultiAgentEpisode: every UAV gets the same team info
        infos = episode.get_infos(-1)
        return next(iter(infos.values())) if infos else {}
    return episode.get_infos(-1)


def _last_estimate(episode):
    try:
        if hasattr(episode, "agent_episodes"):
            agents = sorted(episode.agent_episodes)
            return episode.agent_episodes[agents[0]].get_extra_model_outputs(GRU_ESTIMATE, -1)
        return episode.get_extra_model_outputs(GRU_ESTIMATE, -1)
    except (KeyError, IndexError):  # random warm-up actions carry no model outputs
        return None


class DepointMetricsCallback(RLlibCallback):
    def on_episode_start(self, *, episode, env_runner=None, **kwargs) -> None:
        cd = episode.custom_data
        cd.update(se=0.0, n=0, gse=0.0, gn=0, collisions=0, team_return=0.0)
        info = _last_info(episode)
        cd["last_dep"] = None if not info else np.asarray(info["depointing_deg"], float)

    def on_episode_step(self, *, episode, env_runner=None, **kwargs) -> None:
        cd = episode.custom_data
        info = _last_info(episode)
        if not info:
            return
        cd["team_return"] += _team_reward(episode)
        start = getattr(getattr(env_runner, "config", None), "metrics_start_step", 50)
        if int(info["step"]) >= start:
            cd["se"] += float(info["error_deg"]) ** 2
            cd["n"] += 1
        cd["collisions"] += int(info["collisions"])
        # The action of this step was computed from the previous observation block, so the GRU
        # estimate it carries belongs to the previous step's true de-pointing.
        est = _last_estimate(episode)
        # the same steps as the de-pointing RMSE (>= the reward's start): the estimate belongs to step - 1
        if est is not None and cd.get("last_dep") is not None and int(info["step"]) - 1 >= start:
            cd["gse"] += float(np.sum((np.asarray(est, float) - cd["last_dep"]) ** 2))
            cd["gn"] += 1
        cd["last_dep"] = np.asarray(info["depointing_deg"], float)

    def on_episode_end(self, *, episode, env_runner=None, metrics_logger=None, **kwargs) -> None:
        cd = episode.custom_data
        if metrics_logger is None or "n" not in cd:
            return
        if cd["n"]:
            metrics_logger.log_value("depointing_rmse_deg", float(np.sqrt(cd["se"] / cd["n"])),
                                     window=METRIC_WINDOW)
        if cd["gn"]:
            metrics_logger.log_value("gru_rmse_deg", float(np.sqrt(cd["gse"] / cd["gn"])), window=METRIC_WINDOW)
        metrics_logger.log_value("collisions", float(cd["collisions"]), window=METRIC_WINDOW)
        metrics_logger.log_value("team_return_mean", float(cd["team_return"]), window=_return_window(env_runner))
