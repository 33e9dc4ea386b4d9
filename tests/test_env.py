"""The multi-agent de-pointing env: PettingZoo/gymnasium API conformance, hypothesis properties of the
batched core, the reward of eq. (5)-(7), the observation layout, scenario validation, RLlib registration."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test, parallel_seed_test

from rllib_depoint.env import (
    MULTI_AGENT_ENV,
    TEAM_ENV,
    BatchedDepointEnv,
    DepointParallelEnv,
    DepointTeamEnv,
    load_scenario,
    obs_layout,
    pair_collisions,
    register_envs,
)
from rllib_depoint.env.beyond import has_beyond
from rllib_depoint.env.config import max_collision_distance_deg
from rllib_depoint.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
SCENARIO_FILES = sorted((REPO / "env").glob("*.yaml"))
SCENARIOS = [p.stem for p in SCENARIO_FILES]
#: the paper's perfect-control scenarios: the properties below assume its kinematics (the scenarios beyond
#: the paper fly real UAVs along a track: tests/test_beyond_env.py)
PAPER_SCENARIOS = [p.stem for p in SCENARIO_FILES if not has_beyond(load_scenario(p))]
SHORT = {"episode.length": 60}

PROPERTY_SETTINGS = settings(max_examples=20, deadline=None, database=None, derandomize=True,
                             suppress_health_check=[HealthCheck.too_slow])


def short_cfg(name: str, **overrides):
    over = dict(SHORT)
    if name.endswith("_2d"):  # a smaller window keeps the 2D search cheap; the properties do not depend on it
        over["estimator.search_halfwidth_deg"] = 0.5
    over.update(overrides)
    return load_scenario(REPO / "env" / f"{name}.yaml", **over)


def test_the_paper_scenarios_are_shipped():
    assert {"parabolic_1d", "parabolic_2d", "ula_1d"} <= set(SCENARIOS)


# ------------------------------------------------------------------------------------ API conformance
@pytest.mark.parametrize("name", SCENARIOS)
def test_pettingzoo_parallel_api(name):
    env = DepointParallelEnv(short_cfg(name), seed=0)
    parallel_api_test(env, num_cycles=100)  # more cycles than steps: the episode's truncation is exercised


@pytest.mark.parametrize("name", SCENARIOS)
def test_pettingzoo_parallel_seed(name):
    cfg = short_cfg(name)
    parallel_seed_test(lambda: DepointParallelEnv(cfg), num_cycles=100)


@pytest.mark.parametrize("n_uavs", [2, 5, 8])
def test_pettingzoo_parallel_api_agent_counts(n_uavs):
    env = DepointParallelEnv(short_cfg("parabolic_1d"), seed=1, n_uavs=n_uavs)
    assert env.possible_agents == [f"uav_{i}" for i in range(n_uavs)]
    parallel_api_test(env, num_cycles=70)


@pytest.mark.filterwarnings("ignore:.*render.*")
@pytest.mark.parametrize("name", SCENARIOS)
def test_gymnasium_check_env_on_team_env(name):
    env = DepointTeamEnv(short_cfg(name), seed=0)
    n, d = env.cfg.geometry.n_uavs, env.cfg.geometry.dims
    assert env.action_space.shape == (n * d,)
    check_env(env, skip_render_check=True)


def test_parallel_env_episode_ends_by_truncation_only():
    env = DepointParallelEnv(short_cfg("parabolic_1d"), seed=0)
    obs, infos = env.reset(seed=3)
    assert set(obs) == set(env.possible_agents) and set(infos) == set(env.possible_agents)
    for t in range(60):
        obs, rew, term, trunc, info = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert not any(term.values())
        assert all(v == (t == 59) for v in trunc.values())
        assert len(set(rew.values())) == 1  # the team reward is shared
        assert info["uav_0"]["step"] == t
    assert env.agents == []


def test_team_env_and_parallel_env_agree():
    cfg = short_cfg("parabolic_2d")
    team, par = DepointTeamEnv(cfg), DepointParallelEnv(cfg)
    o1, _ = team.reset(seed=9)
    o2, _ = par.reset(seed=9)
    np.testing.assert_array_equal(o1, o2["uav_0"])
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        o1, r1, _, _, i1 = team.step(a.ravel())
        o2, r2, _, _, i2 = par.step({f"uav_{k}": a[k] for k in range(3)})
        np.testing.assert_array_equal(o1, o2["uav_2"])
        assert r1 == r2["uav_0"]
        np.testing.assert_array_equal(i1["estimate_deg"], i2["uav_1"]["estimate_deg"])


# --------------------------------------------------------------------------------- batched properties
def _brute_force_pairs(positions, distance):
    out = []
    for env_pos in positions:
        out.append(sum(math.dist(p, q) < distance for p, q in itertools.combinations(env_pos.tolist(), 2)))
    return np.asarray(out)


episode_params = st.fixed_dictionaries({
    "name": st.sampled_from(PAPER_SCENARIOS),
    "n_uavs": st.integers(2, 5),
    "num_envs": st.integers(1, 4),
    "seed": st.integers(0, 2**31 - 1),
    "area": st.sampled_from([0.6, 2.0, 5.0]),
    "collision": st.sampled_from([0.1, 0.5, 1.5]),
    "start_step": st.integers(0, 59),
    "actions": st.sampled_from(["random", "large", "wall", "zero"]),
})


def _actions(kind, rng, shape):
    if kind == "random":
        return rng.uniform(-1.0, 1.0, shape)
    if kind == "large":  # outside the action box: clipped to [-1, 1]
        return rng.uniform(-5.0, 5.0, shape)
    if kind == "wall":  # everybody pushes into the same corner: wall clipping and collisions
        return np.ones(shape)
    return np.zeros(shape)


def _run_episode(p, record_actions_seed=0):
    # the schema rejects a collision distance no formation fits into the area, and a search window wider
    # than the area (tests/test_config_schema.py): draw those within what the area allows
    base = short_cfg(p["name"], n_uavs=p["n_uavs"])
    fits = max_collision_distance_deg(base.geometry.dims, p["n_uavs"], p["area"])
    cfg = short_cfg(p["name"], n_uavs=p["n_uavs"], **{
        "geometry.area_halfwidth_deg": p["area"], "geometry.collision_distance_deg": min(p["collision"], fits),
        "estimator.search_halfwidth_deg": min(base.estimator.search_halfwidth_deg, p["area"]),
        "reward.start_step": p["start_step"]})
    env = BatchedDepointEnv(cfg, num_envs=p["num_envs"], seed=p["seed"])
    obs = env.reset()
    rng = np.random.default_rng(record_actions_seed)
    steps = []
    shape = (env.num_envs, env.n_uavs, env.dims)
    for _ in range(env.episode_length):
        before = env.positions.copy()
        act = _actions(p["actions"], rng, shape)
        obs, reward, truncated, info = env.step(act)
        steps.append(dict(before=before, act=act, obs=obs, reward=reward, truncated=truncated, info=info))
    return env, steps


@PROPERTY_SETTINGS
@given(episode_params)
def test_batched_env_properties(p):
    env, steps = _run_episode(p)
    cfg = env.cfg
    area, cd = cfg.geometry.area_halfwidth_deg, cfg.geometry.collision_distance_deg
    start, penalty = cfg.reward.start_step, cfg.reward.collision_penalty
    lay = env.layout
    for t, s in enumerate(steps):
        info, reward, obs = s["info"], s["reward"], s["obs"]
        pos = info["positions_deg"]
        # positions stay inside the test area, and perfect control reaches the (clipped) commanded point
        assert np.all(np.abs(pos) <= area)
        expected = np.clip(s["before"] + np.clip(s["act"], -1, 1) * cfg.geometry.max_step_deg, -area, area)
        np.testing.assert_array_equal(pos, expected)
        # M counts the pairs closer than the collision distance
        m = pair_collisions(pos, cd)
        np.testing.assert_array_equal(m, _brute_force_pairs(pos, cd))
        np.testing.assert_array_equal(info["collisions"], m)
        # the reward, eq. (5)-(7)
        assert np.all(reward <= 0.0)
        assert np.all(info["step"] == t)
        err = np.linalg.norm(info["estimate_deg"] - info["depointing_deg"], axis=-1)
        np.testing.assert_allclose(info["error_deg"], err, rtol=1e-12, atol=1e-15)
        if t < start:
            assert np.all(reward == 0.0)
        else:
            np.testing.assert_array_equal(reward, -info["error_deg"] - penalty * info["collisions"])
        # no NaN or inf anywhere
        assert obs.dtype == np.float32 and obs.shape == (env.num_envs,) + env.obs_shape
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
        for key, value in info.items():
            assert np.all(np.isfinite(value)), key
        # the newest observation row holds this step's positions and powers
        np.testing.assert_array_equal(obs[:, -1, lay.positions], pos.reshape(env.num_envs, -1).astype(np.float32))
        np.testing.assert_array_equal(obs[:, -1, lay.powers], info["powers_db"].astype(np.float32))
        if t > 0:
            np.testing.assert_array_equal(obs[:, :-1], steps[t - 1]["obs"][:, 1:])
        # episodes end by truncation after `length` steps, never before
        assert np.all(s["truncated"] == (t == cfg.episode.length - 1))
    if p["actions"] == "wall" and 2 * area < 0.9 * len(steps) * cfg.geometry.max_step_deg:
        # every UAV has had the time to reach the corner: all pairs collide
        n = env.n_uavs
        assert np.all(steps[-1]["info"]["collisions"] == n * (n - 1) // 2)


@PROPERTY_SETTINGS
@given(episode_params)
def test_same_seed_same_episode(p):
    _, a = _run_episode(p)
    _, b = _run_episode(p)
    for sa, sb in zip(a, b):
        np.testing.assert_array_equal(sa["obs"], sb["obs"])
        np.testing.assert_array_equal(sa["reward"], sb["reward"])
        for key in sa["info"]:
            np.testing.assert_array_equal(sa["info"][key], sb["info"][key])
    # and another seed gives another episode
    _, c = _run_episode({**p, "seed": p["seed"] + 1})
    assert not np.array_equal(a[-1]["info"]["depointing_deg"], c[-1]["info"]["depointing_deg"])


@PROPERTY_SETTINGS
# No subnormal floats: torch (imported by other tests in the same process) switches the CPU to
# flush-denormals-to-zero, under which numpy and math.dist disagree on distances of ~1e-310 deg.
@given(positions=st.lists(st.tuples(st.floats(-5, 5, allow_subnormal=False), st.floats(-5, 5, allow_subnormal=False)),
                          min_size=2, max_size=8),
       distance=st.floats(0.0, 3.0, allow_subnormal=False), dims=st.sampled_from([1, 2]))
def test_pair_collisions_equals_brute_force(positions, distance, dims):
    pos = np.asarray(positions)[None, :, :dims]
    # a pair exactly at the threshold is decided by the last bit of two different distance formulas
    assume(all(abs(math.dist(p, q) - distance) > 1e-12 for p, q in itertools.combinations(pos[0].tolist(), 2)))
    np.testing.assert_array_equal(pair_collisions(pos, distance), _brute_force_pairs(pos, distance))


def test_pair_collisions_coincident_and_batched():
    pos = np.zeros((3, 4, 2))
    pos[1] = [[0, 0], [0.05, 0], [1, 1], [1, 1.09]]
    pos[2] = [[0, 0], [1, 0], [2, 0], [3, 0]]
    np.testing.assert_array_equal(pair_collisions(pos, 0.1), [6, 2, 0])
    np.testing.assert_array_equal(pair_collisions(pos, 0.0), [0, 0, 0])  # strictly closer than


# --------------------------------------------------------------------------- reward and observations
@pytest.mark.parametrize("name", SCENARIOS)
def test_reward_is_minus_error_minus_penalty_times_m(name):
    cfg = short_cfg(name, **{"geometry.collision_distance_deg": 0.5})
    env = BatchedDepointEnv(cfg, num_envs=6, seed=4)
    n, d = env.n_uavs, env.dims
    # UAVs start close together so that M > 0 happens
    start = np.zeros((6, n, d))
    start[:, :, 0] = np.linspace(-0.3, 0.3, n)
    env.reset(positions_deg=start)
    rng = np.random.default_rng(0)
    saw_collisions = saw_active = False
    for t in range(env.episode_length):
        _, reward, _, info = env.step(rng.uniform(-0.3, 0.3, (6, n, d)))
        m = info["collisions"]
        if t < cfg.reward.start_step:
            np.testing.assert_array_equal(reward, 0.0)
        else:
            saw_active = True
            np.testing.assert_allclose(reward, -info["error_deg"] - 0.1 * m, rtol=0, atol=1e-15)
            saw_collisions |= bool(np.any(m > 0))
    assert saw_active and saw_collisions


def test_default_reward_starts_at_step_50():
    cfg = load_scenario(REPO / "env" / "parabolic_1d.yaml", **{"episode.length": 60})
    assert cfg.reward.start_step == 50 and cfg.reward.collision_penalty == 0.1
    env = BatchedDepointEnv(cfg, num_envs=3, seed=0)
    env.reset()
    rewards = np.array([env.step(np.zeros((3, 2, 1)))[1] for _ in range(60)])
    assert np.all(rewards[:50] == 0.0)
    assert np.all(rewards[50:] < 0.0)


@pytest.mark.parametrize("name", SCENARIOS)
def test_obs_layout(name):
    cfg = short_cfg(name, n_uavs=3)
    lay = obs_layout(cfg)
    n, d = 3, cfg.geometry.dims
    esa = cfg.aut.kind in ("ula", "ura")
    assert (lay.n_uavs, lay.dims, lay.history) == (n, d, 5)
    assert lay.positions == slice(0, n * d) and lay.powers == slice(n * d, n * d + n)
    assert lay.width == n * d + n + (d if esa else 0)
    assert (lay.eval_angle is not None) == esa
    env = BatchedDepointEnv(cfg, num_envs=2, seed=0)
    assert env.obs_shape == (lay.history, lay.width)
    obs0 = env.reset()
    # the history is filled with the reset row
    assert np.all(obs0 == obs0[:, -1:, :])
    obs, _, _, info = env.step(np.full((2, n, d), 0.5))
    pos = info["positions_deg"]
    # positions are UAV-major: [uav0 axis0, uav0 axis1, uav1 axis0, ...]
    for k in range(n):
        np.testing.assert_array_equal(obs[:, -1, lay.positions][:, k * d:(k + 1) * d], pos[:, k].astype(np.float32))
    np.testing.assert_array_equal(obs[:, -1, lay.powers], info["powers_db"].astype(np.float32))
    if esa and cfg.track is None:
        ev = np.atleast_1d(np.asarray(cfg.aut.evaluation_angle_deg, float))
        np.testing.assert_array_equal(obs[:, :, lay.eval_angle], np.broadcast_to(ev, (2, 5, d)).astype(np.float32))
    elif esa:  # a scanned array (issue 10): the current steering
        ev = env.scenario.beyond.steering_deg[1]
        np.testing.assert_array_equal(obs[:, -1, lay.eval_angle], np.broadcast_to(ev, (2, d)).astype(np.float32))
    # the powers are the probes' measurements of the true pattern (of the current step), near the noiseless gain
    true = env.pattern.gain_db(pos, info["depointing_deg"][:, None, :])
    near_beam = true > -10.0
    assert np.all(np.abs(info["powers_db"] - true)[near_beam] < 5.0)


def test_reset_places_uavs_uniformly_or_as_told():
    cfg = short_cfg("parabolic_2d")
    env = BatchedDepointEnv(cfg, num_envs=2000, seed=0)
    env.reset()
    p = env.positions
    assert np.all(np.abs(p) <= 5.0)
    assert p.min() < -4.9 and p.max() > 4.9 and abs(p.mean()) < 0.1
    form = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 7.0]])  # the last one is outside: clipped
    env.reset(positions_deg=form)
    np.testing.assert_array_equal(env.positions[0], [[-1.0, 0.0], [1.0, 0.0], [0.0, 5.0]])


def test_step_before_reset_and_after_truncation_raises():
    env = BatchedDepointEnv(short_cfg("parabolic_1d", **{"episode.length": 3, "reward.start_step": 0}))
    with pytest.raises(RuntimeError):
        env.step(np.zeros((1, 2, 1)))
    env.reset()
    for _ in range(3):
        env.step(np.zeros((1, 2, 1)))
    with pytest.raises(RuntimeError):
        env.step(np.zeros((1, 2, 1)))


def test_position_error_and_extra_noise_options():
    cfg = short_cfg("parabolic_1d", **{"noise.position_error_deg": 0.05, "noise.extra_sigma_db": 0.3})
    env = BatchedDepointEnv(cfg, num_envs=50, seed=0)
    env.reset(positions_deg=np.array([[-1.4], [1.4]]))
    errs = [env.step(np.zeros((50, 2, 1)))[3]["error_deg"] for _ in range(60)]
    assert np.all(np.isfinite(errs))
    base = BatchedDepointEnv(short_cfg("parabolic_1d"), num_envs=50, seed=0)
    base.reset(positions_deg=np.array([[-1.4], [1.4]]))
    errs0 = [base.step(np.zeros((50, 2, 1)))[3]["error_deg"] for _ in range(60)]
    assert np.sqrt(np.mean(np.square(errs))) > np.sqrt(np.mean(np.square(errs0)))


# ------------------------------------------------------------------------------------ scenario files
@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.name)
def test_shipped_scenarios_validate_and_run(path):
    cfg = load_scenario(path)
    assert cfg.name == path.stem
    assert cfg.episode.length == 1000 and cfg.reward.start_step == 50
    assert 2 <= cfg.geometry.n_uavs <= 8
    env = BatchedDepointEnv(load_scenario(path, **SHORT), num_envs=2, seed=0)
    env.reset()
    obs, reward, _, _ = env.step(np.zeros((2, env.n_uavs, env.dims)))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.name)
def test_shipped_scenarios_accept_every_n_uavs(path):
    for n in range(2, 9):
        assert load_scenario(path, n_uavs=n).geometry.n_uavs == n


def _write_bad(tmp_path, mutate) -> Path:
    data = yaml.safe_load((REPO / "env" / "parabolic_1d.yaml").read_text())
    mutate(data)
    out = tmp_path / "bad.yaml"
    out.write_text(yaml.safe_dump(data))
    return out


def _config_error(source, **overrides) -> str:
    with pytest.raises(ConfigError) as exc:
        load_scenario(source, **overrides)
    return str(exc.value)


def test_bad_aut_kind_names_the_field_and_the_allowed_kinds(tmp_path):
    path = _write_bad(tmp_path, lambda d: d["aut"].update(kind="foo"))
    msg = _config_error(path)
    assert str(path) in msg and "aut" in msg and "kind" in msg and "'foo'" in msg
    for kind in ("parabolic", "ula", "ura", "measured"):
        assert f"'{kind}'" in msg


def test_too_many_uavs_names_the_field_and_the_limit(tmp_path):
    path = _write_bad(tmp_path, lambda d: d["geometry"].update(n_uavs=9))
    msg = _config_error(path)
    assert "geometry.n_uavs" in msg and "8" in msg and "9" in msg
    assert "geometry.n_uavs" in _config_error(REPO / "env" / "parabolic_1d.yaml", n_uavs=1)


@pytest.mark.parametrize("section, key", [("geometry", "n_uav"), ("noise", "snr_db"), (None, "rewards")])
def test_unknown_key_names_it_and_the_allowed_fields(tmp_path, section, key):
    def mutate(d):
        (d[section] if section else d)[key] = 1

    msg = _config_error(_write_bad(tmp_path, mutate))
    where = f"{section}.{key}" if section else key
    assert where in msg and "not permitted" in msg and "allowed fields" in msg
    expected = {"geometry": "n_uavs", "noise": "peak_snr_db", None: "reward"}[section]
    assert expected in msg.split("allowed fields")[1]


def test_other_bad_fields(tmp_path):
    msg = _config_error(REPO / "env" / "parabolic_1d.yaml", **{"estimator.prior": "last"})
    assert "estimator.prior" in msg and "'centre'" in msg and "'previous'" in msg
    msg = _config_error(REPO / "env" / "ula_1d.yaml", dims=2)
    assert "geometry.dims" in msg and "ura" in msg
    msg = _config_error(REPO / "env" / "parabolic_1d.yaml", **{"reward.start_step": 1000})
    assert "start_step" in msg and "episode.length" in msg
    msg = _config_error(REPO / "env" / "parabolic_1d.yaml", **{"aut.taper_p": 9})
    assert "taper_p" in msg and "4" in msg
    assert "does not exist" in _config_error(tmp_path / "missing.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    assert "mapping" in _config_error(tmp_path / "list.yaml")
    (tmp_path / "broken.yaml").write_text("aut: [unclosed\n")
    assert "not valid YAML" in _config_error(tmp_path / "broken.yaml")


def test_config_error_is_a_value_error():
    with pytest.raises(ValueError):
        load_scenario({"geometry": {"n_uavs": 0}})


# ------------------------------------------------------------------------------------------- RLlib
def _creator(name):
    from ray.tune.registry import ENV_CREATOR, _global_registry

    register_envs()
    return _global_registry.get(ENV_CREATOR, name)


def test_rllib_multi_agent_env_from_the_registry():
    from ray.rllib.env.env_context import EnvContext
    from ray.rllib.env.multi_agent_env import MultiAgentEnv

    register_envs()  # idempotent
    make = _creator(MULTI_AGENT_ENV)
    scenario = short_cfg("parabolic_1d").model_dump()
    env = make(EnvContext({"scenario": scenario, "seed": 5, "n_uavs": 3}, worker_index=0))
    assert isinstance(env, MultiAgentEnv)
    agents = ["uav_0", "uav_1", "uav_2"]
    assert sorted(env.possible_agents) == agents
    obs, infos = env.reset(seed=1)
    assert sorted(obs) == agents and obs["uav_0"].shape == (5, 3 * 1 + 3)
    for t in range(60):
        obs, rew, term, trunc, infos = env.step({a: np.array([0.1], np.float32) for a in agents})
        assert sorted(rew) == agents and len(set(rew.values())) == 1
        assert trunc["__all__"] == (t == 59) and not term["__all__"]
    # the seed and worker index give reproducible, distinct streams
    a = make(EnvContext({"scenario": scenario, "seed": 5}, worker_index=1)).reset()[0]["uav_0"]
    b = make(EnvContext({"scenario": scenario, "seed": 5}, worker_index=1)).reset()[0]["uav_0"]
    c = make(EnvContext({"scenario": scenario, "seed": 5}, worker_index=2)).reset()[0]["uav_0"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_rllib_team_env_from_the_registry():
    from ray.rllib.env.env_context import EnvContext

    make = _creator(TEAM_ENV)
    env = make(EnvContext({"scenario": str(REPO / "env" / "ula_1d.yaml"), "seed": 0}, worker_index=0))
    assert isinstance(env, DepointTeamEnv)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5, 2 + 2 + 1)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert reward == 0.0 and not terminated and not truncated
