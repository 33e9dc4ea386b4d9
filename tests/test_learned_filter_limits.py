"""``depoint filter evaluate --scores`` reads the model-based limits (vehicle_imm, ship_oscillators) flown on
the same test episodes and reports the learned filter against them, apart from the strongest classical."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rllib_depoint.errors import UserInputError
from rllib_depoint.learned_filter.evaluate import format_result, paired, stored_limits


def test_limits_are_read_only_from_test_scores_with_enough_episodes(tmp_path):
    path = tmp_path / "scores.json"
    path.write_text(json.dumps({"kalman": {"params": {}, "per_episode_rmse_deg": [0.03] * 4},
                                "vehicle_imm": {"per_episode_rmse_deg": [0.01, 0.02, 0.01, 0.02]},
                                "ship_oscillators": {"per_episode_rmse_deg": [0.05]}}))
    got = stored_limits(path, 3, "test")
    assert list(got) == ["vehicle_imm"]  # kalman is no limit; the ship's has too few episodes
    np.testing.assert_array_equal(got["vehicle_imm"], [0.01, 0.02, 0.01])
    assert stored_limits(path, 3, "validation") == {}  # the scores are test episodes'
    assert stored_limits(None, 3, "test") == {}


def test_a_broken_scores_file_is_named(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(UserInputError, match="bad.json"):
        stored_limits(path, 3, "test")


def test_format_shows_the_ratio_to_the_limit():
    learned, lim = np.array([0.011, 0.012]), np.array([0.010, 0.010])
    r = {"scenario": "land_1d", "n_uavs": 2, "episodes": 2, "split": "test", "first_episode_seed": 10_000_000,
         "mean_rmse_deg": {"learned_filter": 0.0115, "kalman": 0.03}, "vs": {"kalman": paired(learned, learned * 3)},
         "strongest_classical": "kalman", "vs_strongest": paired(learned, learned * 3),
         "vs_limit": {"vehicle_imm": {"mean_rmse_deg": 0.01, **paired(learned, lim)}}}
    text = format_result(r)
    assert "model-based limit vehicle_imm: 0.01000; learned / limit = 1.150" in text


def test_comparison_where_the_reference_holds_lock():
    from rllib_depoint.learned_filter.evaluate import where_reference_holds

    learned = np.array([0.04, 0.05, 0.06, 0.05])
    reference = np.array([0.03, 0.04, 5.0, 0.06])  # episode 2: lost lock
    r = where_reference_holds(learned, reference, lost_deg=0.2)
    assert r["held"] == 3 and r["learned_held_deg"] == pytest.approx(0.14 / 3)
    assert r["reference_held_deg"] == pytest.approx(0.13 / 3) and r["learned_lower"] == 2
    assert r["diff_deg"] == pytest.approx((0.01 + 0.01 - 0.01) / 3)
