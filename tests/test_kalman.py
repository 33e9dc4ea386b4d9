"""Kalman tracker of the de-pointing (issue 11, items 2 and 3's floor): the filter, its Riccati floor, the
gate, the KalmanController on the real envs and the post-hoc scorer.  Real-env episodes use validation
seeds (20,000,000 on), never the test seeds of the reported tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.env.batched import BatchedDepointEnv
from rllib_depoint.env.config import load_scenario
from rllib_depoint.evaluation.controllers import (
    FollowController,
    KalmanController,
    crb_optimal_formation,
    kalman_filter_matches,
)
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.physics.crb import crb_axis_variance_deg2, crb_rmse_deg
from rllib_depoint.physics.kalman import DepointingKalmanFilter, riccati_floor_deg
from rllib_depoint.physics.measurement import ProbeNoise
from rllib_depoint.physics.motion import DepointingMotion
from rllib_depoint.physics.patterns import ParabolicDish

REPO = Path(__file__).resolve().parents[1]
VALIDATION_SEED = 20_000_000


def _simulate(motion: DepointingMotion, n_envs: int, n_steps: int, rng: np.random.Generator) -> np.ndarray:
    """True de-pointing (T, E, d), degrees, from the stationary distribution."""
    state = motion.initial_state(n_envs, rng)
    out = np.empty((n_steps, n_envs, motion.dims))
    for t in range(n_steps):
        state = motion.step(state, rng)
        out[t] = state[..., 0]
    return out


# ---------------------------------------------------------------------------------- the motion model
def test_motion_exposes_its_exact_linear_model():
    m = DepointingMotion(dims=1, rms_deg=0.6)
    a, q, p = m.transition_matrix, m.process_noise_cov, m.stationary_cov
    np.testing.assert_allclose(a @ p @ a.T + q, p, atol=1e-12)  # the stationary Lyapunov equation
    assert p[0, 0] == pytest.approx(0.36, rel=1e-9)
    assert np.sqrt(p[1, 1]) == pytest.approx(m.rms_rate_deg_s, rel=1e-9)
    # one step of the simulation is A s + noise of covariance Q
    rng = np.random.default_rng(1)
    s = m.initial_state(200_000, rng)
    noise = (m.step(s, rng) - s @ a.T).reshape(-1, 2)
    np.testing.assert_allclose(np.cov(noise.T), q, rtol=0.02)


# ------------------------------------------------------------------------------ per-axis CRB variance
def test_axis_variance_is_the_diagonal_of_the_bound_and_is_capped_where_singular():
    dish2 = ParabolicDish(dims=2)
    noise = ProbeNoise()
    ang = 2 * np.pi * np.arange(3) / 3 + 0.3
    form = 1.2 * np.stack([np.cos(ang), np.sin(ang)], -1)
    dep = np.array([[0.0, 0.0], [0.2, -0.1]])
    var = crb_axis_variance_deg2(dish2, noise, np.broadcast_to(form, (2, 3, 2)), dep)
    assert var.shape == (2, 2) and np.all(var > 0)
    np.testing.assert_allclose(var.sum(-1), crb_rmse_deg(dish2, noise, np.broadcast_to(form, (2, 3, 2)), dep) ** 2,
                               rtol=1e-9)
    # two probes in 2D with an unknown level: singular, infinite, or the cap where one is given
    pair = np.array([[0.5, 0.0], [-0.5, 0.0]])
    assert np.all(np.isinf(crb_axis_variance_deg2(dish2, noise, pair, np.zeros(2))[1:]))
    assert crb_axis_variance_deg2(dish2, noise, pair, np.zeros(2), max_var_deg2=1.0)[1] == 1.0


# ------------------------------------------------------------------------------------ Riccati floor
def test_riccati_floor_limits():
    m = DepointingMotion(dims=1, rms_deg=0.6)
    assert riccati_floor_deg(m, 0.0) == 0.0
    assert riccati_floor_deg(m, 1e-10) < 1e-4  # a near-perfect measurement: near-zero error
    assert riccati_floor_deg(m, np.inf) == pytest.approx(0.6, rel=1e-12)
    assert riccati_floor_deg(m, 1e8) == pytest.approx(0.6, rel=1e-4)  # no information: the motion's RMS
    floors = [riccati_floor_deg(m, r) for r in (1e-4, 1e-3, 1e-2, 1e-1)]
    assert np.all(np.diff(floors) > 0)
    # filtering beats one measurement, and a measurement beats none
    assert floors[1] < np.sqrt(1e-3) and floors[-1] < 0.6
    m2 = DepointingMotion(dims=2, rms_deg=0.6)
    assert riccati_floor_deg(m2, 1e-3) == pytest.approx(np.sqrt(2) * floors[1], rel=1e-9)
    assert riccati_floor_deg(m2, [1e-3, 1e-2]) == pytest.approx(np.hypot(floors[1], floors[2]), rel=1e-9)


@pytest.mark.parametrize("dims, var_deg2", [(1, 0.0364**2), (1, 0.1**2), (2, [0.04**2, 0.07**2])])
def test_filter_on_linear_gaussian_data_reaches_the_riccati_floor(dims, var_deg2):
    motion = DepointingMotion(dims=dims, rms_deg=0.6)
    rng = np.random.default_rng(7 + dims)
    n_envs, n_steps, burn_in = 200, 2500, 300
    truth = _simulate(motion, n_envs, n_steps, rng)
    r = np.broadcast_to(np.asarray(var_deg2, float), (dims,))
    z = truth + rng.standard_normal(truth.shape) * np.sqrt(r)
    kf = DepointingKalmanFilter(motion, n_envs)
    est = kf.filter_sequence(z, np.broadcast_to(r, truth.shape))
    err = np.linalg.norm(est - truth, axis=-1)[burn_in:]
    floor = riccati_floor_deg(motion, r)
    assert np.sqrt(np.mean(err**2)) == pytest.approx(floor, rel=0.03)
    # the filter's own covariance converged to the Riccati solution (in the typical env: an outlier
    # a few steps back leaves it slightly larger for a while)
    assert np.median(np.sqrt(kf.angle_var_deg2.sum(-1))) == pytest.approx(floor, rel=1e-6)
    # and it beats the raw measurement by far
    assert floor < 0.75 * np.sqrt(r.sum())
    # the gate down-weights few Gaussian matches (0.1 % of steps a priori)
    assert kf.outliers.sum() < 0.003 * n_envs * n_steps


def test_gate_rejects_a_sidelobe_like_outlier():
    motion = DepointingMotion(dims=1, rms_deg=0.6)
    rng = np.random.default_rng(11)
    n_envs, n_steps, t_bad = 64, 400, 300
    r = 0.0364**2
    truth = _simulate(motion, n_envs, n_steps, rng)
    z = truth + rng.standard_normal(truth.shape) * np.sqrt(r)
    sidelobe = np.arange(n_envs) % 2 == 0
    near = np.arange(n_envs) % 4 == 1
    z[t_bad, sidelobe, 0] += 2.0  # a match on a sidelobe, ~a beamwidth off
    z[t_bad, near, 0] -= 0.5  # ~10 sigma of the innovation: still an outlier
    gated, ungated = DepointingKalmanFilter(motion, n_envs), DepointingKalmanFilter(motion, n_envs, None)
    for t in range(t_bad):
        gated.update(z[t], r)
        ungated.update(z[t], r)
    before = gated.prior_angle_deg[:, 0].copy()
    in_gate = gated.update(z[t_bad], r)
    ungated.update(z[t_bad], r)
    assert not in_gate[sidelobe | near].any()
    assert in_gate[~(sidelobe | near)].mean() > 0.9
    # the outlier barely moves the estimate off the prediction (it is not taken at face value) ...
    assert np.abs(gated.angle_deg[sidelobe, 0] - before[sidelobe]).max() < 0.01
    assert np.abs(gated.angle_deg[near, 0] - before[near]).max() < 0.03
    floor = riccati_floor_deg(motion, r)
    assert np.abs(gated.angle_deg - truth[t_bad])[sidelobe, 0].max() < 5 * floor
    # ... while an ungated filter follows it by its gain, ~40 %
    assert (np.abs(ungated.angle_deg - truth[t_bad])[sidelobe, 0] > 0.5).all()
    # the next good matches are inside the gate again
    assert gated.update(z[t_bad + 1], r)[sidelobe].mean() > 0.9


def test_an_uninformative_match_changes_nothing():
    motion = DepointingMotion(dims=2, rms_deg=0.6)
    kf = DepointingKalmanFilter(motion, 3)
    kf.update(np.full((3, 2), 0.3), 1e-3)
    prior = kf.prior_mean.copy()
    kf.update(np.full((3, 2), 2.9), np.inf)
    np.testing.assert_allclose(kf.mean, prior)
    assert kf.in_gate.all()


# ------------------------------------------------------------------------------------ the real envs
def _one_step_floor(env: BatchedDepointEnv) -> float:
    """Riccati floor with the one-step CRB of the centred formation (beam at its centre)."""
    sc = env.scenario
    offsets = crb_optimal_formation(env, prior_rms_deg=0.0)
    offsets -= offsets.mean(axis=0)
    var = crb_axis_variance_deg2(sc.pattern, sc.noise, offsets, np.zeros(env.dims), sc.matcher.known_offset)
    return riccati_floor_deg(sc.motion, var)


@pytest.mark.parametrize("scenario, n_episodes", [("parabolic_1d", 20), ("ula_1d", 20), ("parabolic_2d", 10)])
def test_kalman_controller_beats_follow_and_reaches_the_floor(scenario, n_episodes):
    cfg = load_scenario(REPO / "env" / f"{scenario}.yaml")
    assert cfg.action.mode == "step" and cfg.geometry.n_uavs == (3 if cfg.geometry.dims == 2 else 2)
    env = BatchedDepointEnv(cfg, num_envs=n_episodes)
    kalman = run_episodes(env, KalmanController(env), n_episodes, seed=VALIDATION_SEED)
    follow, trace = run_episodes(env, FollowController(env), n_episodes, seed=VALIDATION_SEED, record=True)
    own = kalman.own_rmse_deg.mean()
    floor = _one_step_floor(env)
    assert own < 0.7 * follow.rmse_deg.mean()  # its own measurement against follow's raw match
    assert 0.95 * floor < own < 1.10 * floor
    # the same filter post hoc on follow's recorded match does as well as the tracker online
    filtered = kalman_filter_matches(env, np.swapaxes(trace["estimate_deg"], 0, 1),
                                     np.swapaxes(trace["positions_deg"], 0, 1))
    err = np.linalg.norm(filtered - np.swapaxes(trace["true_deg"], 0, 1), axis=-1)[trace["steps"] >= cfg.reward.start_step]
    posthoc = np.sqrt(np.mean(err**2, axis=0)).mean()
    assert posthoc == pytest.approx(own, rel=0.05)


def test_online_and_post_hoc_filters_are_the_same_code_with_one_update_per_step():
    """Calling act and estimate_deg in any order takes each match once: the online estimates equal the
    post-hoc filter over the recorded matches (the reset's match first)."""
    cfg = load_scenario(REPO / "env" / "parabolic_1d.yaml", **{"episode.length": 120})
    env = BatchedDepointEnv(cfg, num_envs=4)
    ctl = KalmanController(env)
    obs = env.reset(seed=VALIDATION_SEED, positions_deg=ctl.initial_positions_deg(env))
    ctl.reset(env)
    matches, positions, online = [env.last_info["estimate_deg"]], [env.last_info["positions_deg"]], []
    online.append(ctl.estimate_deg(obs))
    for t in range(cfg.episode.length):
        if t % 3 == 0:
            ctl.estimate_deg(obs)  # a repeated call: no second update
        obs, _, _, info = env.step(ctl.act(obs, env))
        matches.append(info["estimate_deg"])
        positions.append(info["positions_deg"])
        if t % 2 == 0:
            online.append(ctl.estimate_deg(obs))
        else:  # estimate_deg skipped this step: act takes the match
            ctl.act(obs, env)
            online.append(ctl.filter.angle_deg.copy())
    post = kalman_filter_matches(env.scenario, np.stack(matches), np.stack(positions))
    np.testing.assert_allclose(np.stack(online), post, rtol=0, atol=1e-12)


def test_kalman_controller_needs_step_actions():
    cfg = load_scenario(REPO / "env" / "parabolic_1d.yaml", **{"action.mode": "offset",
                                                                 "observation.include_estimate": True})
    with pytest.raises(ValueError, match="step"):
        KalmanController(BatchedDepointEnv(cfg, num_envs=1))
