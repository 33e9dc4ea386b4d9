"""The scenarios beyond the paper (issue 10) in the env: the shipped YAMLs, the moving frame of a pass,
real-UAV limits in the env, the ESA's current steering in the matcher and the observation, vehicle-driven
de-pointing, and the paper's random streams left as they were."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.batched import STREAMS
from rllib_depoint.env.config import SETTINGS, with_step_actions
from rllib_depoint.errors import ConfigError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.controllers import FollowController, KalmanController, StaticController
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.physics.estimator import PatternMatcher
from rllib_depoint.physics.measurement import ProbeNoise
from rllib_depoint.physics.uav import metres_to_deg

REPO = Path(__file__).resolve().parents[1]
BEYOND = ["leo_550_dish", "esa_scan_2d", "real_uav_1d", "ship_2d", "land_1d"]


def _env(name, num_envs=4, **over):
    return BatchedDepointEnv(load_scenario(REPO / "env" / f"{name}.yaml", **over), num_envs=num_envs)


@pytest.mark.parametrize("name", BEYOND)
def test_beyond_scenarios_are_shipped_and_switch_their_physics_on(name):
    cfg = load_scenario(REPO / "env" / f"{name}.yaml")
    assert cfg.name == name
    env = BatchedDepointEnv(load_scenario(REPO / "env" / f"{name}.yaml", **SETTINGS["project"],
                                          **{"episode.length": 60}), num_envs=2)
    assert env.scenario.beyond is not None
    obs = env.reset(episode_seeds=seeds.TEST.seeds(2))
    for _ in range(5):
        obs, reward, _, _ = env.step(np.zeros((2, env.n_uavs, env.dims)))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))


def test_paper_scenarios_build_none_of_it():
    for name in ("parabolic_1d", "parabolic_2d", "ula_1d", "ura_2d"):
        env = _env(name, 2)
        assert env.scenario.beyond is None and env._beyond is None and env.pattern is env.scenario.pattern


def test_new_streams_leave_the_papers_draws_as_they_were():
    assert {k: STREAMS[k] for k in ("starts", "motion", "noise", "position", "level")} == \
        {"starts": 0, "motion": 1, "noise": 2, "position": 3, "level": 4}
    drawn = {}
    original = ProbeNoise.measure_db_from_normals
    for label, uav in [("paper", None), ("real", "env")]:
        cfg = load_scenario(REPO / "env" / "real_uav_1d.yaml", **{"episode.length": 60})
        if uav is None:
            cfg = cfg.model_copy(update={"uav": None})
        env = BatchedDepointEnv(with_step_actions(cfg), num_envs=3)
        record = []

        def spy(self, gain_db, normals, record=record):
            record.append(np.array(normals))
            return original(self, gain_db, normals)

        ProbeNoise.measure_db_from_normals = spy
        try:
            env.reset(episode_seeds=seeds.TEST.seeds(3))
            dep = [env.depointing_deg.copy()]
            starts = env.positions.copy()
            for _ in range(30):
                env.step(np.zeros((3, env.n_uavs, env.dims)))
                dep.append(env.depointing_deg.copy())
        finally:
            ProbeNoise.measure_db_from_normals = original
        drawn[label] = (np.array(dep), np.array(record), starts, env)
    # the same de-pointing trajectory and probe noise with the real-UAV physics switched on
    np.testing.assert_array_equal(drawn["paper"][0], drawn["real"][0])
    np.testing.assert_array_equal(drawn["paper"][1], drawn["real"][1])
    # the UAVs start where they did, displaced only by the gust of the first step
    env = drawn["real"][3]
    np.testing.assert_allclose(drawn["real"][2] - env._beyond.gust_deg[:, 0], drawn["paper"][2], atol=1e-12)


def test_real_uavs_never_exceed_their_speed_and_acceleration_in_the_env():
    cfg = load_scenario(REPO / "env" / "real_uav_1d.yaml", **SETTINGS["project"], **{"episode.length": 300})
    env = BatchedDepointEnv(cfg, num_envs=16)
    u = cfg.uav
    v_max, a_max = metres_to_deg(u.max_speed_m_s, u.range_m), metres_to_deg(u.max_accel_m_s2, u.range_m)
    rng = np.random.default_rng(0)
    env.reset(episode_seeds=seeds.TEST.seeds(16))  # random starts: the UAVs first fly into formation
    vel = [env._beyond.velocity.copy()]
    for t in range(299):
        env.step(rng.uniform(-1, 1, (16, env.n_uavs, env.dims)) * (t % 3 == 0))  # jerky residuals
        vel.append(env._beyond.velocity.copy())
    vel = np.array(vel)
    speed = np.linalg.norm(vel, axis=-1)
    accel = np.linalg.norm(np.diff(vel, axis=0), axis=-1) / cfg.motion.step_s
    assert speed.max() <= v_max * (1 + 1e-9) and accel.max() <= a_max * (1 + 1e-9)
    assert accel.max() > 0.99 * a_max  # the acceleration limit binds
    # the collision rule is the 1 m separation at 50 m
    assert env._collision_deg == pytest.approx(metres_to_deg(1.0, 50.0))
    assert env._position_error_deg == pytest.approx(metres_to_deg(0.02, 50.0))


def test_without_gusts_the_reported_motion_is_the_uavs_own():
    cfg = load_scenario(REPO / "env" / "real_uav_1d.yaml", **{"episode.length": 100, "uav.gust": None})
    env = BatchedDepointEnv(cfg, num_envs=4)
    ctl = FollowController(env)
    env.reset(episode_seeds=seeds.TEST.seeds(4), positions_deg=np.array([[-3.0], [3.0]]))
    ctl.reset(env)
    for _ in range(60):
        before = env.positions.copy()
        env.step(ctl.act(None, env))
        np.testing.assert_allclose(env.positions - before, env._beyond.velocity * 0.1, atol=1e-12)


def test_leo_pass_uavs_hold_their_offsets_from_the_moving_commanded_direction():
    env = _env("leo_550_dish", 4, **{"episode.length": 200})
    phys = env.scenario.beyond
    assert phys.frame.rate_deg_s.max() == pytest.approx(0.7595, rel=1e-3)  # the 550 km zenith rate
    static = StaticController(env)
    env.reset(episode_seeds=seeds.TEST.seeds(4), positions_deg=static.formation)
    for _ in range(150):
        env.step(static.act(None, env))
        # zero requests: the formation is held relative to the commanded direction ...
        np.testing.assert_allclose(env.positions, np.broadcast_to(static.formation, env.positions.shape), atol=1e-9)
    # ... because every UAV flies the track itself, at the pass's angular rate
    speed = np.linalg.norm(env._beyond.velocity, axis=-1)
    np.testing.assert_allclose(speed, phys.frame.rate_deg_s[149], rtol=1e-9)
    assert speed.max() < phys.uav.max_speed_deg_s


def test_a_pass_too_fast_for_the_uavs_is_refused():
    with pytest.raises(ConfigError, match="uav.max_speed_m_s"):
        _env("leo_550_dish", 1, **{"uav.max_speed_m_s": 2.0})  # 0.57 deg/s at 200 m < 0.76 deg/s
    with pytest.raises(ConfigError, match="geometry.max_step_deg"):
        _env("leo_550_dish", 1, **{"uav": None, "geometry.max_step_deg": 0.05})
    # the paper's perfect control with a track: the physical step stays within max_step_deg per axis
    env = _env("leo_550_dish", 2, **{"uav": None, "episode.length": 100})
    env.reset(episode_seeds=seeds.TEST.seeds(2))
    for _ in range(50):
        k = env._beyond.k
        before = env.positions.copy()
        env.step(np.ones((2, env.n_uavs, env.dims)))
        physical = env.positions - before + env.scenario.beyond.frame.step_deg[k]
        assert np.abs(physical).max() <= env.cfg.geometry.max_step_deg + 1e-12


def test_esa_scan_observes_and_matches_the_current_steering():
    over = {"episode.length": 100, "noise.peak_snr_db": 90.0}
    env = _env("esa_scan_2d", 2, **over)
    phys = env.scenario.beyond
    lay = env.layout
    obs = env.reset(episode_seeds=seeds.TEST.seeds(2))
    steps = [0]
    for _ in range(99):
        obs, *_ = env.step(np.zeros((2, env.n_uavs, env.dims)))
        steps.append(env._beyond.k)
        # the observation's evaluation angle is the current steering, and so is the pattern
        np.testing.assert_allclose(obs[:, -1, lay.eval_angle], np.broadcast_to(phys.steering_deg[env._beyond.k], (2, 2)),
                                   atol=1e-5)
        assert env.pattern is phys.views[env._beyond.k]
    # 100 steps of 0.1 s at 1 deg/s: from -50 to -40 deg (the 1000-step episode scans to +50)
    assert phys.steering_deg[0, 0] == pytest.approx(-50.0) and phys.steering_deg[-1, 0] == pytest.approx(-40.0)
    full = load_scenario(REPO / "env" / "esa_scan_2d.yaml")
    from rllib_depoint.env.beyond import track_vectors
    from rllib_depoint.physics.orbit import aut_azel_deg

    assert aut_azel_deg(track_vectors(full)[0])[-1, 0] == pytest.approx(50.0)
    # at -50 deg scan the broadside pattern is 1.56x too narrow along the scan: a match against the
    # current steering finds the de-pointing, one against the broadside reference does not
    phys = BatchedDepointEnv(full, num_envs=1).scenario.beyond  # the whole scan
    view = phys.views[0]
    rng = np.random.default_rng(1)
    true = rng.uniform(-0.6, 0.6, (64, 2))
    pos = np.broadcast_to(np.array([[-1.2, 0.0], [0.6, 1.0], [0.6, -1.0]]), (64, 3, 2))  # around the commanded
    powers = view.gain_db(pos, true[:, None, :])
    m = BatchedDepointEnv(full, num_envs=1).scenario.matcher
    assert phys.steering_deg[len(phys.views) // 2] == pytest.approx([0.0, 0.0], abs=1e-9)  # broadside
    current = PatternMatcher(view, search_halfwidth_deg=1.0, search_range_deg=5.0)
    broadside = PatternMatcher(phys.views[len(phys.views) // 2], search_halfwidth_deg=1.0, search_range_deg=5.0)
    assert m.pattern is phys.views[len(phys.views) // 2]
    err_now = np.linalg.norm(current.estimate(pos, powers, pos.mean(axis=1)) - true, axis=-1)
    err_fixed = np.linalg.norm(broadside.estimate(pos, powers, pos.mean(axis=1)) - true, axis=-1)
    assert err_now.max() <= 0.05 * np.sqrt(2) / 2 + 1e-9  # the grid point next to the truth
    assert np.median(err_fixed) > 5 * np.median(err_now) and np.median(err_fixed) > 0.1


def test_esa_classical_controllers_use_the_current_pattern():
    env = _env("esa_scan_2d", 2, **{"episode.length": 60})
    ctl = KalmanController(env)
    stats = run_episodes(env, ctl, 2)
    assert np.all(np.isfinite(stats.rmse_deg)) and np.all(stats.crb_rmse_deg > 0)


def test_ship_de_pointing_is_the_vehicle_trajectory_and_pairs_by_episode_seed():
    env = _env("ship_2d", 3, **{"episode.length": 80})
    env.reset(episode_seeds=seeds.TEST.seeds(3))
    traj = env._beyond.vehicle_deg
    for k in range(1, 40):
        env.step(np.zeros((3, env.n_uavs, env.dims)))
        np.testing.assert_array_equal(env.depointing_deg, traj[:, k])
    narrow = _env("ship_2d", 1, **{"episode.length": 80})
    narrow.reset(episode_seeds=seeds.TEST.seeds(1, offset=2))
    np.testing.assert_array_equal(narrow._beyond.vehicle_deg[0], traj[2])
    assert not np.allclose(traj[0], traj[1])
    # the tracker's model is the random-acceleration one, moment-matched to the ship's de-pointing
    motion = env.scenario.motion
    assert motion.rms_deg == pytest.approx(np.sqrt(np.mean(traj**2)), rel=0.3)


def test_land_vehicle_de_pointing_is_heavy_tailed():
    env = _env("land_1d", 32, **{"episode.length": 600})
    env.reset(episode_seeds=seeds.TEST.seeds(32))
    x = env._beyond.vehicle_deg[..., 0].ravel()
    kurtosis = np.mean(x**4) / np.mean(x**2) ** 2
    assert kurtosis > 3.5  # a Gaussian process would give 3
