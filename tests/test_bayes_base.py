"""The learned filter on the Bayes base (learned_filter.bayes_base): its episodes are the Bayes filter's own
(the recorded base equals the bayes_powers tracker flown alone), an untrained filter is that tracker, the
gate keeps the best validation checkpoint, and the base is kept in filter.json."""

import json

import numpy as np
import pytest

from rllib_depoint.env import load_scenario
from rllib_depoint.env.config import with_step_actions
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation.tracker_baselines import score_tracker
from rllib_depoint.learned_filter.baseline import RULE, validation_gate
from rllib_depoint.learned_filter.bayes_base import BayesBase, base_of, base_tracker, feature_names
from rllib_depoint.learned_filter.bayes_evaluate import evaluate_bayes_filter
from rllib_depoint.learned_filter.data import collect
from rllib_depoint.learned_filter.model import LearnedFilter, load_filter
from rllib_depoint.learned_filter.train import (
    TrainSettings,
    data_key,
    episode_rmse_deg,
    scored_rows,
    train_filter,
)

PARAMS = {"q_scale": 4.0, "level_memory": 1.0, "n_particles": 200}


@pytest.fixture(scope="module")
def cfg():
    return with_step_actions(load_scenario("rllib_depoint/configs/env/parabolic_2d.yaml", setting="project",
                                           n_uavs=2, **{"episode.length": 40, "reward.start_step": 10}))


def test_recorded_base_is_the_bayes_tracker_flown_alone(cfg):
    base = BayesBase(PARAMS)
    data = collect(cfg, "test", 3, make_controller=base.make_controller)
    assert data["features"].shape == (3, 41, len(feature_names(2, 2)))
    assert np.all(np.isfinite(data["features"]))
    rows = scored_rows(cfg, 41)
    recorded = episode_rmse_deg(data["tracker_deg"], data["truth_deg"], rows)
    alone = score_tracker(cfg, "bayes_powers", PARAMS, 3, split="test")
    np.testing.assert_allclose(recorded, alone, rtol=1e-5)  # float32 records


def test_training_on_the_bayes_base_keeps_the_gate_and_the_base(cfg, tmp_path):
    base = BayesBase(PARAMS)
    s = TrainSettings(train_episodes=6, val_episodes=3, max_epochs=2, patience=2, num_envs=6,
                      random_start_fraction=0.0, hidden=8)
    record = train_filter(cfg, tmp_path / "f", s, tmp_path / "cache", log=lambda *a: None, base=base)
    t = record["training"]
    assert t["val_rmse_deg"] <= t["val_tracker_rmse_deg"] + 1e-9  # the gate: never worse than the base
    assert record["base_tracker"] == {"name": "bayes_powers", "params": PARAMS}
    model, meta = load_filter(tmp_path / "f")
    assert base_of(meta) == base and meta["features"] == feature_names(2, 2)
    # an untrained filter outputs 0: the base tracker
    zero = LearnedFilter(len(feature_names(2, 2)), 2).correct_episodes(np.ones((2, 5, len(feature_names(2, 2))),
                                                                               np.float32))
    assert np.all(zero == 0)
    # evaluated on test episodes beside stored scores of the same episodes: its base equals the stored column
    scores = {"bayes_powers": {"params": PARAMS, "per_episode_rmse_deg": list(
        score_tracker(cfg, "bayes_powers", PARAMS, 2, split="test"))},
        "kalman_scaled": {"params": {"q_scale": 0.25}, "per_episode_rmse_deg": [9.0, 9.0]}}
    (tmp_path / "scores.json").write_text(json.dumps(scores))
    r = evaluate_bayes_filter(tmp_path / "f", model, meta, base, 2, "test", tmp_path / "scores.json",
                              cache_dir=tmp_path / "cache")
    assert r["base_matches_stored_scores_max_abs_deg"] < 1e-5
    assert r["strongest_classical"] in ("kalman", "kalman_scaled") and r["model_based_limit"] == "bayes_powers"
    assert r["vs_base"]["ratio"] <= 1 + 1e-6 or t["best_epoch"] > 0  # the untrained checkpoint is the base
    assert "gated" not in r  # no gate given: the filter's own output only
    # with its validation gate: the measurement as delivered is the learned filter's or its base's, as chosen
    gate = validation_gate(tmp_path / "f", model, meta, base, cfg, tmp_path / "cache")
    r = evaluate_bayes_filter(tmp_path / "f", model, meta, base, 2, "test", tmp_path / "scores.json",
                              cache_dir=tmp_path / "cache", gate=gate)
    chosen = "learned_filter" if gate["use_learned"] else "bayes_powers"
    assert r["gated"]["mean_rmse_deg"] == pytest.approx(r["mean_rmse_deg"][chosen])
    assert r["gate"]["rule"] == RULE and r["gated"]["use_learned"] == gate["use_learned"]
    # its cached data are the Bayes base's, apart from the Kalman base's
    assert data_key(cfg, "training", 6, True, 0.0, base) != data_key(cfg, "training", 6, True, 0.0)
    assert any("bayes_powers" in p.name for p in (tmp_path / "cache").iterdir())


def test_base_choice_is_checked(tmp_path):
    assert base_tracker("kalman") is None and base_of({}) is None
    with pytest.raises(UserInputError, match="base-tracker"):
        base_tracker("ukf")
    (tmp_path / "p.json").write_text('{"other": {}}')
    with pytest.raises(UserInputError, match="bayes_powers"):
        base_tracker("bayes_powers", tmp_path / "p.json", "parabolic_2d")


def test_scan_base_records_the_scanning_bayes_filter(cfg):
    from rllib_depoint.env import BatchedDepointEnv
    from rllib_depoint.evaluation.bayes_scan import ScanningBayesController
    from rllib_depoint.evaluation.rollout import run_episodes

    base = BayesBase(PARAMS, rotation_deg_per_step=11.0)
    assert base.name == "bayes_scan" and base.record()["params"]["rotation_deg_per_step"] == 11.0
    assert "radius_scale" not in base.record()["params"]  # the CRB pair's: records as before the radius
    assert base_of({"base_tracker": base.record()}) == base
    wide = BayesBase(PARAMS, rotation_deg_per_step=11.0, radius_scale=3.0)
    assert wide.record()["params"]["radius_scale"] == 3.0 and base_of({"base_tracker": wide.record()}) == wide
    data = collect(cfg, "test", 2, make_controller=base.make_controller)
    recorded = episode_rmse_deg(data["tracker_deg"], data["truth_deg"], scored_rows(cfg, 41))
    env = BatchedDepointEnv(cfg, num_envs=2)
    alone = run_episodes(env, ScanningBayesController(env, PARAMS, 11.0), 2, seed=10_000_000, with_crb=False,
                         with_kalman=False).own_rmse_deg
    np.testing.assert_allclose(recorded, alone, rtol=1e-5)


def test_cli_refuses_a_wrong_base_and_writes_nothing(tmp_path, capsys):
    from rllib_depoint.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["filter", "train", "--env", "parabolic_2d", "--out", str(tmp_path / "f"), "--base-tracker", "ukf"])
    assert exc.value.code == 2
    (tmp_path / "p.json").write_text('{"parabolic_2d": {"trackers": {}}}')
    assert main(["filter", "train", "--env", "parabolic_2d", "--n-uavs", "2", "--out", str(tmp_path / "f"),
                 "--base-tracker", "bayes_scan", "--base-params", str(tmp_path / "p.json")]) == 2
    assert "bayes_scan" in capsys.readouterr().err and not (tmp_path / "f").exists()
    # the scan on a 1D scenario: refused before any data is flown, naming the bases allowed there
    assert main(["filter", "train", "--env", "parabolic_1d", "--out", str(tmp_path / "f"), "--cache",
                 str(tmp_path / "cache"), "--base-tracker", "bayes_scan"]) == 2
    err = capsys.readouterr().err
    assert "is 1D (allowed there: kalman, bayes_powers)" in err
    assert not (tmp_path / "f").exists() and not (tmp_path / "cache").exists()
