"""Optional observation columns."""

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario, obs_layout


@pytest.mark.parametrize("scenario", ["env/parabolic_1d.yaml", "env/ula_1d.yaml", "env/parabolic_2d.yaml"])
def test_include_estimate_appends_the_matched_estimate(scenario):
    base = load_scenario(scenario, **{"episode.length": 60})
    cfg = load_scenario(scenario, **{"episode.length": 60, "observation.include_estimate": True})
    lay, lay0 = obs_layout(cfg), obs_layout(base)
    assert lay.width == lay0.width + cfg.geometry.dims and lay.estimate == slice(lay0.width, lay.width)
    env, env0 = BatchedDepointEnv(cfg, num_envs=3, seed=1), BatchedDepointEnv(base, num_envs=3, seed=1)
    obs, obs0 = env.reset(), env0.reset()
    for _ in range(5):
        a = np.full((3, cfg.geometry.n_uavs, cfg.geometry.dims), 0.3)
        obs, _, _, info = env.step(a)
        obs0, _, _, _ = env0.step(a)
    # same dynamics; the extra columns are this step's matched estimate
    np.testing.assert_array_equal(obs[..., : lay0.width], obs0)
    np.testing.assert_allclose(obs[:, -1, lay.estimate], info["estimate_deg"], rtol=1e-6)
