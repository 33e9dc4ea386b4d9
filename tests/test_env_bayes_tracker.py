"""The env's tracker may be the Bayes filter on the raw powers (``observation.tracker: bayes_powers``) and the
residual's base formation a conical scan (``action.base_radius_scale``, ``action.base_rotation_deg_per_step``):
at a zero residual the env then flies and measures exactly as the ``bayes_scan`` baseline on the same episodes,
the rollout's tracker column is that filter, and the replay chain plans the turning formation as the env flies it;
what cannot be flown is refused naming the field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import with_step_actions
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.bayes_scan import scan_controller
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.measure.chain import ReplayEnv

CONFIGS = Path(__file__).resolve().parents[1] / "rllib_depoint" / "configs" / "env"
FILTER = {"q_scale": 4.0, "level_memory": 1.0, "n_particles": 300}
SCAN = {"rotation_deg_per_step": 11.459, "radius_scale": 3.0}
SHORT = {"episode.length": 40, "reward.start_step": 10}


def scan_scenario(**extra):
    return load_scenario(CONFIGS / "parabolic_2d.yaml", setting="project", n_uavs=2, **{**SHORT,
        "observation.tracker": "bayes_powers", "observation.bayes_powers": FILTER,
        "action.base_rotation_deg_per_step": SCAN["rotation_deg_per_step"],
        "action.base_radius_scale": SCAN["radius_scale"], **extra})


class ZeroResidual:
    """The policy's base alone: the scanning formation around the env's tracker."""

    def initial_positions_deg(self, env):
        return env.base_formation_deg(0)

    def reset(self, env):
        pass

    def act(self, obs, env):
        return np.zeros((env.num_envs, env.n_uavs, env.dims))


def test_a_zero_residual_on_the_scanning_base_measures_as_the_bayes_scan_baseline():
    first = int(seeds.VALIDATION.start)
    env = BatchedDepointEnv(scan_scenario(), num_envs=3)
    mine = run_episodes(env, ZeroResidual(), 3, seed=first, with_crb=False, with_kalman=True)
    base = with_step_actions(load_scenario(CONFIGS / "parabolic_2d.yaml", setting="project", n_uavs=2, **SHORT))
    benv = BatchedDepointEnv(base, num_envs=3)
    theirs = run_episodes(benv, scan_controller(benv, {**FILTER, **SCAN}), 3, seed=first, with_crb=False,
                          with_kalman=False)
    # the rollout's tracker column is the env's own Bayes filter, flown and fed exactly as the baseline's
    np.testing.assert_allclose(mine.kalman_rmse_deg, theirs.own_rmse_deg, rtol=1e-9)
    assert np.all(mine.kalman_rmse_deg < mine.rmse_deg)  # and far better than the per-step match


def test_the_base_formation_turns_about_its_centre_at_the_scaled_radius():
    env = BatchedDepointEnv(scan_scenario(), num_envs=1)
    plain = BatchedDepointEnv(load_scenario(CONFIGS / "parabolic_2d.yaml", setting="project", n_uavs=2), 1)
    f0, f1 = env.base_formation_deg(0), env.base_formation_deg(1)
    r0 = np.linalg.norm(plain.base_formation_deg(0), axis=1)
    np.testing.assert_allclose(np.linalg.norm(f0, axis=1), 3.0 * r0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(f1, axis=1), 3.0 * r0, rtol=1e-12)
    turn = np.degrees(np.arctan2(*f1[0][::-1]) - np.arctan2(*f0[0][::-1]))
    assert abs(abs((turn + 180) % 360 - 180) - 11.459) < 1e-6


def test_the_replay_chain_plans_the_turning_formation_as_the_env_flies_it():
    cfg = scan_scenario()
    sim, replay = BatchedDepointEnv(cfg, 1), ReplayEnv(cfg, 1)
    sim.reset(episode_seeds=np.array([int(seeds.TEST.start)]), positions_deg=sim.base_formation_deg(0))
    replay.start(sim.positions, sim.last_info["powers_db"])
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1, 1, (1, 2, 2))
        planned = replay.planned_positions(a)
        _, _, _, info = sim.step(a)
        np.testing.assert_allclose(planned, info["positions_deg"], atol=1e-12)
        replay.replay(a, info["positions_deg"], info["powers_db"])
        np.testing.assert_allclose(replay.kalman_deg, sim.kalman_deg, atol=1e-12)  # the same Bayes filter


@pytest.mark.parametrize("extra, field", [
    ({"observation.tracker": "bayes_powers", "observation.include_kalman": False, "action.anchor": "match"},
     "observation.tracker"),
    ({"action.base_radius_scale": 2.0, "action.base": "none"}, "action.base_rotation_deg_per_step / base_radius_scale"),
    ({"observation.bayes_powers.n_particles": 10}, "n_particles"),
])
def test_what_cannot_be_flown_is_refused_naming_the_field(extra, field):
    with pytest.raises(UserInputError, match=field.split(" ")[0].replace(".", r"\.")):
        load_scenario(CONFIGS / "parabolic_2d.yaml", setting="project", n_uavs=2, **extra)


def test_a_turning_base_in_1d_is_refused():
    with pytest.raises(UserInputError, match="allowed 0 in 1D"):
        load_scenario(CONFIGS / "parabolic_1d.yaml", setting="project", **{"action.base_rotation_deg_per_step": 5.0})


def test_the_reproduce_row_flies_the_tuned_bayes_scan():
    """The beyond row 2d_2uav_bscan's tracker and base are the bayes_scan record tuned on validation episodes."""
    import json

    from rllib_depoint.experiments.reproduce_rows import BAYES_SCAN_BASE, BEYOND_ROWS

    tuned = json.loads((Path(__file__).resolve().parents[1] / "docs/results/trackers/tracker_params_2d_2uav.json")
                       .read_text())["parabolic_2d"]["trackers"]["bayes_scan"]["params"]
    assert BAYES_SCAN_BASE == {"observation.tracker": "bayes_powers",
                               **{f"observation.bayes_powers.{k}": tuned[k] for k in FILTER},
                               "action.base_rotation_deg_per_step": tuned["rotation_deg_per_step"],
                               "action.base_radius_scale": tuned["radius_scale"]}
    row = BEYOND_ROWS["2d_2uav_bscan"]
    cfg = load_scenario(CONFIGS / f"{row.env}.yaml", setting="project", n_uavs=row.n_uavs, **row.env_overrides)
    assert cfg.observation.tracker == "bayes_powers" and cfg.is_residual() and cfg.geometry.n_uavs == 2


def test_the_bayes_tracker_takes_powers_once_the_probes_have_formed_up():
    """From a start far off the beam the particle filter only predicts until the probes reach the formation about
    its prediction (then latched for the episode); a formation start measures from its first step."""
    env = BatchedDepointEnv(scan_scenario(**{"episode.length": 80}), num_envs=2)
    far = env.base_formation_deg(0) + np.array([4.0, -3.0])
    env.reset(episode_seeds=np.array([int(seeds.TEST.start)] * 2),
              positions_deg=np.stack([far, env.base_formation_deg(0)]))
    assert env._formed.tolist() == [False, True]
    prior_spread = np.sqrt(env._kalman.tracker.prior_angle_var_deg2[0])
    for _ in range(10):  # on the way in: the far env's filter has not narrowed
        env.step(np.zeros((2, 2, 2)))
    assert not env._formed[0] and np.all(np.sqrt(env._kalman.angle_var_deg2[0]) > 0.5 * prior_spread)
    assert np.all(np.sqrt(env._kalman.angle_var_deg2[1]) < 0.3 * prior_spread)
    for _ in range(60):
        env.step(np.zeros((2, 2, 2)))
    assert env._formed.all()
