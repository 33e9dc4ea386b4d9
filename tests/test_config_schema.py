"""Schema hardening (issue 13, "Bad input"): no infinities or NaN, bounded sizes, physically impossible
combinations rejected with the field and its allowed range, physics errors while building a scenario
turned into the same ConfigError, all before Ray starts (CLI exit 2)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.cli import main
from rllib_depoint.env import load_scenario
from rllib_depoint.env.config import DISH_U3, MotionConfig, ParabolicAUT, max_collision_distance_deg
from rllib_depoint.env.scenario import build_scenario
from rllib_depoint.errors import ConfigError
from rllib_depoint.physics.motion import DepointingMotion
from rllib_depoint.physics.patterns import ParabolicDish
from rllib_depoint.policies import load_policy_config

ROOT = Path(__file__).resolve().parents[1]
P1D, P2D, ULA, URA = (str(ROOT / "env" / f"{n}.yaml") for n in ("parabolic_1d", "parabolic_2d", "ula_1d", "ura_2d"))

#: (scenario, dotted overrides, text the message must hold: the field and the allowed range or values)
BAD_SCENARIOS = [
    # infinities and NaN in float fields
    (P1D, {"noise.peak_snr_db": float("inf")}, "noise.peak_snr_db: Input should be a finite number"),
    (P1D, {"noise.extra_sigma_db": float("inf")}, "noise.extra_sigma_db: Input should be a finite number"),
    (P1D, {"geometry.area_halfwidth_deg": float("nan")}, "geometry.area_halfwidth_deg: Input should be a finite"),
    (P1D, {"motion.rms_deg": float("-inf")}, "motion.rms_deg: Input should be a finite number"),
    (P1D, {"aut.diameter_m": float("inf")}, "aut.diameter_m: Input should be a finite number"),
    (URA, {"aut.evaluation_angle_deg": [0.0, float("nan")]}, "aut.evaluation_angle_deg.1: Input should be a finite"),
    (P1D, {"estimator.prior_limit_deg": float("inf")}, "estimator.prior_limit_deg: Input should be a finite"),
    # bounded sizes
    (P1D, {"noise.extra_sigma_db": 50}, "less than or equal to 20"),
    (P1D, {"noise.n_samples": 10**6}, "noise.n_samples: Input should be less than or equal to 10000"),
    (P1D, {"noise.position_error_deg": 3}, "noise.position_error_deg: Input should be less than or equal to 1"),
    (P1D, {"episode.length": 10**7}, "episode.length: Input should be less than or equal to 100000"),
    (P1D, {"episode.history": 1000}, "episode.history: Input should be less than or equal to 100"),
    (P1D, {"geometry.area_halfwidth_deg": 90}, "geometry.area_halfwidth_deg: Input should be less than or equal to 30"),
    (P1D, {"aut.frequency_hz": 1e15}, "aut.frequency_hz: Input should be less than or equal to 300000000000"),
    (ULA, {"aut.element_exponent_q": 100}, "aut.element_exponent_q: Input should be less than or equal to 10"),
    (ULA, {"aut.taylor_sidelobe_db": -5}, "aut.taylor_sidelobe_db: Input should be less than or equal to -15"),
    (URA, {"aut.evaluation_angle_deg": [0.0, 80.0]}, "less than or equal to 60"),
    (P1D, {"reward.collision_penalty": 1e9}, "reward.collision_penalty: Input should be less than or equal to 100"),
    # physically impossible combinations
    (P1D, {"geometry.area_halfwidth_deg": 4, "geometry.collision_distance_deg": 9}, "allowed [0, 8]"),
    (P1D, {"geometry.collision_distance_deg": 10.5}, "geometry.collision_distance_deg: Input should be less"),
    (P1D, {"geometry.n_uavs": 6, "geometry.collision_distance_deg": 2.5}, "allowed [0, 2]"),
    (P2D, {"geometry.n_uavs": 4, "geometry.area_halfwidth_deg": 4, "geometry.collision_distance_deg": 9},
     "no formation of 4 UAVs fits into the 2D test area (half-width 4 deg) that far apart, so every step would "
     "collide: allowed [0, 8]"),
    (P1D, {"geometry.area_halfwidth_deg": 1.0}, "estimator.search_halfwidth_deg 1.5: the search window is wider"),
    (P1D, {"estimator.search_halfwidth_deg": 5.5}, "allowed (0, 5]"),
    (P1D, {"estimator.prior_limit_deg": 6}, "estimator.prior_limit_deg 6 lies outside the test area"),
    (P1D, {"geometry.area_halfwidth_deg": 0.04, "estimator.search_halfwidth_deg": 0.04,
           "geometry.collision_distance_deg": 0.01}, "geometry.max_step_deg 0.1 is larger than the test area"),
    (P2D, {"estimator.search_halfwidth_deg": 8, "geometry.area_halfwidth_deg": 10}, "103041 candidates"),
    (P1D, {"action.mode": "offset", "observation.include_estimate": True, "action.offset_range_deg": 9,
           "geometry.area_halfwidth_deg": 4}, "action.offset_range_deg 9 is larger than the test area"),
    (ULA, {"aut.evaluation_angle_deg": 56}, "outside the array's scan range +-60 deg: allowed |evaluation_angle_deg| <= 54.5"),
    (ULA, {"aut.evaluation_angle_deg": -58}, "aut.evaluation_angle_deg -58"),
    (URA, {"aut.evaluation_angle_deg": [45.0, 40.0]}, "outside the array's scan range 60 deg"),
    (P1D, {"aut.diameter_m": 0.01}, "pattern never drops 3 dB, beyond the modelled 30 deg: allowed aut.diameter_m >= 0.0267"),
    (P1D, {"aut.frequency_hz": 5e8, "aut.diameter_m": 0.3}, "never drops 3 dB"),
    (P1D, {"aut.diameter_m": 25, "aut.frequency_hz": 2e11}, "allowed a half-power beamwidth >= 0.1 deg"),
    (P1D, {"motion.natural_freq_hz": 2.0}, "allowed natural_freq_hz * step_s < 0.1967"),
    (P1D, {"motion.damping": 10, "motion.natural_freq_hz": 0.5}, "motion: natural_freq_hz * step_s = 0.05"),
    (P1D, {"motion.step_s": 4, "motion.natural_freq_hz": 0.1, "motion.damping": 0.01}, "unstable"),
    # the earlier cross-section checks still name their fields
    (P1D, {"action.mode": "offset"}, "observation.include_estimate"),
    (P1D, {"reward.start_step": 2000, "episode.length": 1000}, "reward.start_step must be smaller than episode.length"),
]


@pytest.mark.parametrize("source, overrides, needle", BAD_SCENARIOS,
                         ids=[f"{Path(s).stem}-{'+'.join(o)}" for s, o, _ in BAD_SCENARIOS])
def test_bad_scenario_names_the_field_and_the_allowed_range(source, overrides, needle):
    with pytest.raises(ConfigError) as exc:
        load_scenario(source, **overrides)
    assert needle in str(exc.value), str(exc.value)
    assert "Value error," not in str(exc.value)


BAD_POLICIES = [
    ({"td3.hidden": [100_000]}, "td3.hidden.0: Input should be less than or equal to 4096"),
    ({"td3.hidden": [64] * 20}, "td3.hidden: List should have at most 8 items"),
    ({"td3.hidden": []}, "td3.hidden: List should have at least 1 item"),
    ({"td3.actor_lr": 5.0}, "td3.actor_lr: Input should be less than or equal to 1"),
    ({"td3.critic_lr": float("inf")}, "td3.critic_lr: Input should be a finite number"),
    ({"td3.gamma": float("nan")}, "td3.gamma: Input should be a finite number"),
    ({"td3.batch_size": 10**7}, "td3.batch_size: Input should be less than or equal to 65536"),
    ({"td3.buffer_capacity": 10**9}, "td3.buffer_capacity: Input should be less than or equal to 10000000"),
    ({"td3.exploration_noise": 3.0}, "td3.exploration_noise: Input should be less than or equal to 1"),
    ({"td3.target_noise": -0.1}, "td3.target_noise: Input should be greater than or equal to 0"),
    ({"td3.updates_per_env_step": float("inf")}, "td3.updates_per_env_step: Input should be a finite number"),
    ({"estimator.hidden": 10**5}, "estimator.hidden: Input should be less than or equal to 1024"),
    ({"estimator.lr": 2.0}, "estimator.lr: Input should be less than or equal to 1"),
    ({"estimator.epochs": 10**5}, "estimator.epochs: Input should be less than or equal to 1000"),
    ({"estimator.batch_size": 0}, "estimator.batch_size: Input should be greater than or equal to 1"),
    ({"residual_gate.scales": [1.5]}, "residual_gate.scales.0: Input should be less than or equal to 1"),
    ({"residual_gate.scales": []}, "residual_gate.scales: List should have at least 1 item"),
    ({"residual_gate.episodes": 0}, "residual_gate.episodes: Input should be greater than or equal to 1"),
]


@pytest.mark.parametrize("overrides, needle", BAD_POLICIES, ids=[next(iter(o)) for o, _ in BAD_POLICIES])
def test_bad_policy_names_the_field_and_the_allowed_range(overrides, needle):
    with pytest.raises(ConfigError) as exc:
        load_policy_config(ROOT / "policies" / "centralized.yaml", **overrides)
    assert needle in str(exc.value), str(exc.value)


@pytest.mark.parametrize("p", range(5))
def test_dish_beamwidth_table_matches_the_pattern(p):
    dish = ParabolicDish(diameter_m=0.6, frequency_hz=14.25e9, taper_p=p)
    assert ParabolicAUT(taper_p=p).hpbw_deg() == pytest.approx(dish.hpbw_deg(), rel=2e-4)
    # the brief's rule of thumb, (58.9 + 13.8 p) lambda/D, is right for p <= 1 and high by up to 10% above
    assert 2 * math.degrees(DISH_U3[p] / math.pi) == pytest.approx(58.9 + 13.8 * p, rel=0.1)
    # where the schema says a dish never drops 3 dB, the pattern itself does not within +-90 deg
    tiny = ParabolicAUT(diameter_m=0.95 * DISH_U3[p] * dish.wavelength_m / math.pi, taper_p=p)
    assert tiny.hpbw_deg() is None
    pattern = ParabolicDish(diameter_m=tiny.diameter_m, taper_p=p, reference_extent_deg=1.0)
    assert pattern.off_axis_gain_db(np.array([90.0]))[0] > -3.0103


@pytest.mark.parametrize("damping", [0.05, 0.5, 1.0, 3.0])
def test_motion_stability_limit_is_the_discretisation_s(damping):
    limit = MotionConfig(damping=damping).stability_limit()
    ok = MotionConfig(step_s=1.0, natural_freq_hz=0.98 * limit, damping=damping)
    motion = DepointingMotion(step_s=1.0, natural_freq_hz=ok.natural_freq_hz, damping=damping, rms_deg=0.6)
    assert np.max(np.abs(np.linalg.eigvals(motion.transition_matrix))) < 1.0
    with pytest.raises(ValueError, match="unstable"):
        MotionConfig(step_s=1.0, natural_freq_hz=1.02 * limit, damping=damping)
    # just past the limit the semi-implicit Euler step diverges: the schema's limit is the real one
    w_dt = 2 * math.pi * 1.02 * limit
    a = np.array([[1 - w_dt**2, 1 - 2 * damping * w_dt], [-w_dt**2, 1 - 2 * damping * w_dt]])
    assert np.max(np.abs(np.linalg.eigvals(a))) > 1.0
    assert limit < 1 / math.pi


@pytest.mark.parametrize("dims, n", [(1, 2), (1, 5), (2, 2), (2, 3), (2, 4), (2, 8)])
def test_collision_limit_is_where_the_formation_still_fits(dims, n):
    fits = max_collision_distance_deg(dims, n, 1.0)
    path = P1D if dims == 1 else P2D
    over = {"geometry.area_halfwidth_deg": 1.0, "estimator.search_halfwidth_deg": 1.0, "geometry.n_uavs": n}
    load_scenario(path, **over, **{"geometry.collision_distance_deg": fits * 0.999})
    with pytest.raises(ConfigError, match="geometry.collision_distance_deg"):
        load_scenario(path, **over, **{"geometry.collision_distance_deg": fits * 1.001})
    if dims == 2 and n == 4:
        assert fits == pytest.approx(2.0)  # the square's corners


def test_build_errors_become_config_errors(tmp_path):
    flat = tmp_path / "flat.csv"
    flat.write_text("angle_deg,gain_db\n" + "".join(f"{a},{-0.001 * abs(a)}\n" for a in range(-20, 21)))
    scen = tmp_path / "measured.yaml"
    scen.write_text(f"name: flat\naut:\n  kind: measured\n  path: {flat.name}\n")
    with pytest.raises(ConfigError, match="pattern file never drops 3 dB"):
        build_scenario(load_scenario(scen))
    # an array too small to form a beam
    with pytest.raises(ConfigError, match="aut: the ULA pattern never drops 3 dB"):
        build_scenario(load_scenario(ULA, **{"aut.n_elements": 2, "aut.spacing_wl": 0.1,
                                             "aut.element_exponent_q": 0.0}))
    # a ValueError raised by the physics itself (here: motion built past the schema) names the section
    from rllib_depoint.env.scenario import _as_config_error

    cfg = load_scenario(P1D)
    with pytest.raises(ConfigError, match="motion: natural_freq_hz"):
        with _as_config_error(cfg):
            DepointingMotion(step_s=1.0, natural_freq_hz=1.0)


def test_cli_rejects_impossible_scenarios_before_ray_starts(tmp_path, capsys, monkeypatch):
    # Ray may already run in this test session (other tests' fixture): the check is that the CLI never
    # reaches its Ray session, whatever the order the tests run in
    import rllib_depoint.ray_runtime as ray_runtime

    started = []

    def no_ray(*a, **k):
        started.append(a)
        raise AssertionError("the CLI started Ray for a scenario it should have refused")

    monkeypatch.setattr(ray_runtime, "ray_session", no_ray)
    out = tmp_path / "never"
    code = main(["train", "--env", P1D, "--policy", "centralized", "--env-set", "motion.natural_freq_hz=3",
                 "--out", str(out), "--no-track"])
    assert code == 2
    err = capsys.readouterr().err
    assert "natural_freq_hz * step_s" in err and "allowed" in err
    assert not out.exists() and not started
    # JSON's Infinity through --env-set reaches the schema, which refuses it
    assert main(["train", "--env", P1D, "--policy", "centralized", "--env-set", "noise.peak_snr_db=Infinity",
                 "--out", str(out), "--no-track"]) == 2
    assert "finite number" in capsys.readouterr().err
    assert main(["train", "--env", P1D, "--policy", "centralized", "--set", "td3.hidden=[100000]",
                 "--out", str(out), "--no-track"]) == 2
    assert "4096" in capsys.readouterr().err and not out.exists() and not started
