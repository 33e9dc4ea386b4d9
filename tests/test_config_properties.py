"""Property test over the scenario schema (issue 13): any scenario the schema accepts -- values drawn over
each field's whole allowed range, the cross-field limits included -- builds its physics and an env that
steps without NaN or inf, with rewards <= 0 and the estimate inside the test area."""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import MotionConfig, max_collision_distance_deg
from rllib_depoint.env.scenario import _formation_cached
from rllib_depoint.errors import ConfigError
from rllib_depoint.physics import crb

frac = st.floats(0.0, 1.0, allow_nan=False)
pos_frac = st.floats(0.01, 1.0, allow_nan=False)


@st.composite
def scenarios(draw):
    kind = draw(st.sampled_from(["parabolic", "ula"]))
    dims = 1 if kind == "ula" else draw(st.sampled_from([1, 2]))
    n = draw(st.integers(2, 8 if dims == 1 else 4))
    area = draw(st.floats(0.2, 30.0))
    ov = {"geometry.dims": dims, "geometry.n_uavs": n, "geometry.area_halfwidth_deg": area,
          "geometry.max_step_deg": min(5.0, 2 * area) * draw(pos_frac),
          "geometry.collision_distance_deg": min(10.0, max_collision_distance_deg(dims, n, area)) * draw(frac),
          "noise.peak_snr_db": draw(st.floats(-20, 100)), "noise.n_samples": draw(st.integers(1, 10_000)),
          "noise.extra_sigma_db": draw(st.floats(0, 20)), "noise.position_error_deg": draw(st.floats(0, 1)),
          "estimator.prior": draw(st.sampled_from(["centre", "previous", "nominal"])),
          "estimator.gain_offset": draw(st.sampled_from(["unknown", "calibrated"])),
          "estimator.calibration_error_db": draw(st.floats(0, 10)),
          "reward.start_step": draw(st.integers(0, 19)), "reward.collision_penalty": draw(st.floats(0, 100)),
          "episode.length": 20, "episode.history": draw(st.integers(1, 10))}
    # the 2D window is kept small (the matcher's cost grows with its square), 1D over the whole area
    ov["estimator.search_halfwidth_deg"] = min(area, 1.0 if dims == 2 else 30.0) * draw(pos_frac)
    if draw(st.booleans()):
        ov["estimator.prior_limit_deg"] = area * draw(pos_frac)
    damping = draw(st.floats(0.01, 10))
    step = draw(st.floats(0.01, 10))
    limit = MotionConfig(damping=damping).stability_limit()
    ov.update({"motion.damping": damping, "motion.step_s": step, "motion.rms_deg": draw(st.floats(0, 10)),
               "motion.natural_freq_hz": min(10.0, 0.999 * limit / step) * draw(pos_frac)})
    if kind == "parabolic":
        ov.update({"aut.diameter_m": draw(st.floats(0.05, 30)), "aut.frequency_hz": draw(st.floats(1e8, 3e11)),
                   "aut.taper_p": draw(st.integers(0, 4))})
    else:
        reach = max(0.0, 60.0 - area - 0.5)
        ov.update({"aut.kind": "ula", "aut.n_elements": draw(st.integers(2, 64)),
                   "aut.spacing_wl": draw(st.floats(0.1, 1.0)), "aut.element_exponent_q": draw(st.floats(0, 10)),
                   "aut.evaluation_angle_deg": reach * draw(st.floats(-1, 1))})
    return ov, draw(st.sampled_from([None, "paper", "project"])), draw(st.integers(0, 2**31 - 1))


@settings(max_examples=15, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(scenarios())
def test_any_accepted_scenario_steps_finite(case):
    # the property is the env's, not the CRB formation optimiser's convergence: a crowded formation that
    # does not converge would run Nelder-Mead to its cap for minutes (any iterate is a valid, clipped
    # formation); the cap is lowered here and the formations it gave are not kept for other tests
    try:
        with mock.patch.object(crb, "NM_MAXITER_PER_COORD", 25):
            _check_steps_finite(case)
    finally:
        _formation_cached.cache_clear()


def _check_steps_finite(case):
    overrides, setting, seed = case
    base = {"aut": {"kind": overrides.pop("aut.kind", "parabolic")}, "name": "prop"}
    try:
        cfg = load_scenario(base, setting=setting, **overrides)
        env = BatchedDepointEnv(cfg, num_envs=2, seed=seed)
    except ConfigError:
        assume(False)  # a combination the schema or the physics rejects (named, exit 2): not this property
        return
    obs = env.reset()
    assert np.all(np.isfinite(obs))
    rng = np.random.default_rng(seed)
    area = cfg.geometry.area_halfwidth_deg
    for _ in range(cfg.episode.length):
        obs, reward, truncated, info = env.step(rng.uniform(-1, 1, (2, env.n_uavs, env.dims)))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward)) and np.all(reward <= 0.0)
        for key, value in info.items():
            assert np.all(np.isfinite(np.asarray(value, dtype=float))), key
        assert np.all(np.abs(info["estimate_deg"]) <= area + 1e-9)
        assert np.all(np.abs(info["positions_deg"]) <= area + 1e-9)
    assert math.isfinite(float(np.mean(reward)))
