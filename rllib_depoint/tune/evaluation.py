"""The sweep metric: the trained policy on a fixed set of VALIDATION episodes, as RLlib's custom evaluation.

``config.evaluation(evaluation_interval=1, custom_evaluation_function=ValidationEvaluation(episodes))`` makes
every ``Algorithm.train()`` iteration end with the deterministic policy (``load_inference_policy(algo)``)
run by the batched env on validation episodes ``VALIDATION.start .. + episodes - 1``
(``rllib_depoint.evaluation.seeds``; never the test seeds): the same de-pointing trajectories and noise
draws for every trial and every iteration, so trials are compared on the same episodes.

RLlib 2.61 (new API stack) ignores the dict a custom evaluation function returns: ``Algorithm.evaluate``
replaces it by ``self.metrics.peek(EVALUATION_RESULTS, latest_merged_only=True)``.  The figures are
therefore merged into the algorithm's MetricsLogger under ``EVALUATION_RESULTS`` and reach the result dict as
``result["evaluation"]["validation_rmse_deg"]``, which Tune flattens to ``evaluation/validation_rmse_deg``
(``METRIC_PREFIX``).
"""

from __future__ import annotations

import math

import numpy as np
from ray.rllib.utils.metrics import EVALUATION_RESULTS

from ..env import BatchedDepointEnv
from ..evaluation.conditions import PolicyController
from ..evaluation.rollout import run_episodes
from ..evaluation.seeds import VALIDATION

#: Tune's (flattened) path of the figures in a training result
METRIC_PREFIX = f"{EVALUATION_RESULTS}/"
#: the GRU measurement's RMSE (the default sweep metric) and the per-step pattern match's, degrees
METRICS = ("validation_rmse_deg", "validation_match_rmse_deg")
#: what a non-finite figure (a diverged policy) is reported as: worse than any real RMSE in the ±5° area,
#: finite so that Optuna and ASHA can rank it
DIVERGED_DEG = 100.0


def validation_figures(algorithm, episodes: int, score_from_step: int | None = None,
                       num_envs: int | None = None) -> dict[str, float]:
    """{validation_rmse_deg, validation_match_rmse_deg, validation_collisions} of the algorithm's current
    deterministic policy on validation episodes 0 .. episodes-1 (degrees; mean of per-episode RMSEs over
    steps >= ``score_from_step``, default the scenario's reward.start_step: a sweep over the reward's start
    scores every trial from the same step).  Without a GRU (``estimator.kind: none``) the policy's
    measurement is the match, so both figures are the match's."""
    # lazy: RLlib's inference stack, in the trial that validates
    from ..policies import load_inference_policy

    seed = int(VALIDATION.seeds(episodes)[0])
    scen = algorithm.config.scenario_config()
    if score_from_step is not None:  # only what is scored changes (the reward field), not the physics
        scen = scen.model_copy(update={"reward": scen.reward.model_copy(update={"start_step": int(score_from_step)})})
    env = BatchedDepointEnv(scen, num_envs=min(num_envs or episodes, episodes), seed=seed)
    policy = load_inference_policy(algorithm, num_threads=None)
    stats = run_episodes(env, PolicyController(policy), episodes, seed=seed, with_crb=False)
    match = float(np.mean(stats.rmse_deg))
    gru = float(np.mean(stats.own_rmse_deg)) if stats.own_rmse_deg is not None else match
    def fix(v: float) -> float:
        return v if math.isfinite(v) else DIVERGED_DEG

    return {"validation_rmse_deg": fix(gru), "validation_match_rmse_deg": fix(match),
            "validation_collisions": float(np.mean(stats.collisions))}


class ValidationEvaluation:
    """RLlib ``custom_evaluation_function``: (algorithm, eval_env_runner_group) -> (results, env steps,
    agent steps).  A picklable object (Tune checkpoints the config) holding the number of episodes and the
    step the RMSE counts from."""

    def __init__(self, episodes: int = 10, score_from_step: int | None = None):
        self.episodes = int(episodes)
        self.score_from_step = score_from_step

    def __call__(self, algorithm, eval_env_runner_group):
        from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

        figures = validation_figures(algorithm, self.episodes, self.score_from_step)
        # as an EnvRunner's metrics: logged into a logger of their own and merged under EVALUATION_RESULTS
        # (Algorithm.evaluate peeks the *merged* values only; a value logged there directly fails to peek)
        own = MetricsLogger()
        for key, value in figures.items():
            own.log_value(key, value, reduce="mean", window=1)
        algorithm.metrics.aggregate([own.reduce()], key=EVALUATION_RESULTS)
        steps = self.episodes * int(algorithm.config.scenario_config().episode.length)
        return figures, steps, steps * algorithm.config.obs_layout().n_uavs
