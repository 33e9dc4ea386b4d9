"""Batched evaluation episodes and the Table I statistics (RMSE per episode over steps >= start_step)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..physics.kalman import DepointingKalmanFilter
from ..physics.trackers import MatchTracker
from .seeds import TEST

#: test episodes use seeds from here on (``seeds.TEST``), disjoint from training and validation seeds
TEST_SEED_BASE = TEST.start


@dataclass
class EpisodeStats:
    """Per-episode figures (arrays of length n_episodes), angles in degrees."""

    rmse_deg: np.ndarray
    crb_rmse_deg: np.ndarray
    collisions: np.ndarray
    mean_reward: np.ndarray
    #: per-episode RMSE of the controller's own de-pointing estimate (the policy's GRU), if it has one
    own_rmse_deg: np.ndarray | None = None
    #: per-episode RMSE of a Kalman filter run on the controller's own per-step matches (physics.kalman)
    kalman_rmse_deg: np.ndarray | None = None

    def row(self) -> dict[str, float]:
        """Table I columns: average, min and max of the per-episode RMSE, plus the CRB on the same episodes
        (and ``gru_*`` columns for a controller that estimates the de-pointing itself)."""
        out = {
            "episodes": int(self.rmse_deg.size),
            "mean_rmse_deg": float(self.rmse_deg.mean()),
            "min_rmse_deg": float(self.rmse_deg.min()),
            "max_rmse_deg": float(self.rmse_deg.max()),
            "crb_rmse_deg": float(self.crb_rmse_deg.mean()),
            "collisions_per_episode": float(self.collisions.mean()),
        }
        if self.own_rmse_deg is not None:
            out.update(own_mean_rmse_deg=float(self.own_rmse_deg.mean()),
                       own_min_rmse_deg=float(self.own_rmse_deg.min()),
                       own_max_rmse_deg=float(self.own_rmse_deg.max()))
        if self.kalman_rmse_deg is not None:
            out.update(kalman_mean_rmse_deg=float(self.kalman_rmse_deg.mean()),
                       kalman_min_rmse_deg=float(self.kalman_rmse_deg.min()),
                       kalman_max_rmse_deg=float(self.kalman_rmse_deg.max()))
        return out


def episode_rmse(errors_deg: np.ndarray, steps: np.ndarray, start_step: int) -> np.ndarray:
    """RMSE of each episode over steps >= start_step; errors (T, E), steps (T,)."""
    mask = np.asarray(steps) >= start_step
    return np.sqrt(np.mean(np.asarray(errors_deg)[mask] ** 2, axis=0))


def run_episodes(env: BatchedDepointEnv, controller, n_episodes: int, seed: int = TEST_SEED_BASE,
                 with_crb: bool = True, record: bool = False, with_kalman: bool = True):
    """Run ``n_episodes`` in batches of ``env.num_envs``; returns EpisodeStats (and traces if ``record``).

    Episode i has episode seed ``seed + i`` whatever the batch size, so every controller run with the same
    ``seed`` meets the same de-pointing trajectories and noise draws (``BatchedDepointEnv``'s streams).
    Traces (for plots and the measurement report) hold, per episode, the true and measured de-pointing
    and the UAV positions over time.  ``with_kalman`` also scores the controller's matches through a
    Kalman filter (the same one as ``KalmanController``: exact motion model, CRB variance at the positions
    that made each match), the classical optimum a learned measurement is compared with; where the
    scenario's tracker is another (``observation.tracker: bayes_powers``, the particle filter on the
    powers), that column is the env's own tracker on the controller's flight instead.
    """
    sc = env.scenario
    start = env.cfg.reward.start_step
    rmse, crb, coll, rew, traces, own, kal = [], [], [], [], [], [], []
    own_tracker = with_kalman and env.tracker_kind not in (None, "kalman")
    kf = None
    if with_kalman and not own_tracker:
        kf = MatchTracker(DepointingKalmanFilter(sc.motion, env.num_envs), sc.noise, sc.matcher)

    def filter_match(info) -> np.ndarray:
        if not own_tracker:
            # env.pattern: the pattern of this step (a steered array's current steering; else the scenario's)
            kf.take(info["estimate_deg"], info["positions_deg"], env.pattern)
        return np.linalg.norm((env.kalman_deg if own_tracker else kf.angle_deg) - info["depointing_deg"], axis=-1)

    estimates = getattr(controller, "estimate_deg", None)  # a controller's own measurement, if any
    n_batches = -(-n_episodes // env.num_envs)
    for b in range(n_batches):
        seeds = seed + b * env.num_envs + np.arange(env.num_envs)
        obs = env.reset(episode_seeds=seeds, positions_deg=controller.initial_positions_deg(env))
        controller.reset(env)
        errs, crbs, steps, cols, rews, own_errs, kal_errs = [], [], [], [], [], [], []
        if kf is not None:  # (the env's own tracker took the reset's step already)
            kf.reset(env.num_envs)
            filter_match(env.last_info)  # the reset's match
        true_t, est_t, pos_t = [], [], []
        for _ in range(env.episode_length):
            obs, reward, truncated, info = env.step(controller.act(obs, env))
            errs.append(info["error_deg"])
            steps.append(info["step"][0])
            cols.append(info["collisions"])
            rews.append(reward)
            if estimates is not None:
                own_errs.append(np.linalg.norm(estimates(obs) - info["depointing_deg"], axis=-1))
            if with_kalman:
                kal_errs.append(filter_match(info))
            if with_crb:
                crbs.append(sc.crb_rmse_deg(info["positions_deg"], info["depointing_deg"], env.pattern))
            if record:
                true_t.append(info["depointing_deg"])
                est_t.append(info["estimate_deg"])
                pos_t.append(info["positions_deg"])
            if truncated[0]:
                break
        steps = np.asarray(steps)
        rmse.append(episode_rmse(np.asarray(errs), steps, start))
        if own_errs:
            own.append(episode_rmse(np.asarray(own_errs), steps, start))
        if kal_errs:
            kal.append(episode_rmse(np.asarray(kal_errs), steps, start))
        if with_crb:
            # Where the geometry is (nearly) singular the bound is huge; no windowed matcher errs by more
            # than its search window, so the per-step bound is capped there to keep averages meaningful.
            c = np.minimum(np.asarray(crbs), env.cfg.estimator.search_halfwidth_deg)
            crb.append(np.sqrt(np.mean(c[steps >= start] ** 2, axis=0)))
        else:
            crb.append(np.full(env.num_envs, np.nan))
        coll.append(np.asarray(cols)[steps >= start].sum(axis=0))
        rew.append(np.asarray(rews).mean(axis=0))
        if record:
            traces.append({"steps": steps, "true_deg": np.stack(true_t, 1), "estimate_deg": np.stack(est_t, 1),
                           "positions_deg": np.stack(pos_t, 1)})
    cut = slice(0, n_episodes)
    stats = EpisodeStats(np.concatenate(rmse)[cut], np.concatenate(crb)[cut], np.concatenate(coll)[cut],
                         np.concatenate(rew)[cut], np.concatenate(own)[cut] if own else None,
                         np.concatenate(kal)[cut] if kal else None)
    if record:
        merged = {k: np.concatenate([t[k] for t in traces])[cut] if k != "steps" else traces[0][k]
                  for k in traces[0]}
        return stats, merged
    return stats
