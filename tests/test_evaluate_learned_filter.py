"""``depoint evaluate --learned-filter DIR``: a trained learned filter as a column beside the classical
baselines, on the same test episodes, flown in its base's formation, behind its validation gate; a bad or
foreign filter folder exits 2 naming the field, nothing written.

The filter is trained on the land vehicle (whose motion the Kalman tracker's model does not describe, so
a little training beats it on validation) on a tiny budget; the policy is an untrained export (no Ray).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
from test_evaluate_bayes_scan import export, per_episode, scenario

from rllib_depoint.cli import main
from rllib_depoint.learned_filter.baseline import GATE_FILE
from rllib_depoint.learned_filter.data import collect, feature_names, filter_scenario
from rllib_depoint.learned_filter.model import META_FILE, LearnedFilter, load_filter, save_filter
from rllib_depoint.learned_filter.train import TrainSettings, episode_rmse_deg, scored_rows

LENGTH, START = 300, 50


def _land():
    return scenario("land_1d", length=LENGTH, start=START)


@pytest.fixture(scope="module")
def trained(land_filter):
    """The session's tiny land-vehicle filter (conftest.land_filter, trained on ``_land()``)."""
    return land_filter


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return export(tmp_path_factory.mktemp("policy") / "policy", _land())


def _evaluate(policy, folder, out, episodes=4):
    return main(["evaluate", str(policy), "--episodes", str(episodes), "--baselines", "kalman",
                 "--learned-filter", str(folder), "--out", str(out)])


def test_a_trained_filter_is_a_gated_column_on_the_kalman_episodes(trained, policy, tmp_path, capsys, monkeypatch):
    out = tmp_path / "eval"
    assert _evaluate(policy, trained, out) == 0
    printed = capsys.readouterr().out
    gate = json.loads((trained / GATE_FILE).read_text())
    # the gate: chosen on the filter's own validation episodes (those training selected it on), paired
    _, meta = load_filter(trained)
    assert gate["split"] == "validation" and gate["validation_episodes"] == meta["training"]["val_episodes"]
    assert gate["learned_mean_rmse_deg"] == pytest.approx(meta["training"]["val_rmse_deg"], rel=1e-5)
    assert gate["use_learned"] and gate["diff_deg"] < -gate["paired_se_deg"]
    assert "learned filter gate: learned filter used" in printed
    assert json.loads((out / GATE_FILE).read_text())["use_learned"]
    assert "learned filter gate: learned filter used" in (out / "summary.md").read_text()
    rows = {r["controller"]: r for r in json.loads((out / "summary.json").read_text())}
    assert "gate: learned" in rows["learned_filter"]["condition"]
    scores = per_episode(out)
    # its base's formation on the same episodes: the formation's matches are the Kalman controller's exactly
    np.testing.assert_array_equal(scores["learned_filter"], scores["kalman"])
    # the column applied step by step is the filter over whole episodes on the test split's first episodes
    model, _ = load_filter(trained)
    data = collect(_land(), "test", 4)
    rows_scored = scored_rows(_land(), data["features"].shape[1])
    offline = episode_rmse_deg(data["tracker_deg"] + model.correct_episodes(data["features"]), data["truth_deg"],
                               rows_scored)
    np.testing.assert_allclose(scores["learned_filter_filtered"], offline, atol=2e-6)  # the CSV: 6 decimals
    np.testing.assert_allclose(scores["kalman_filtered"],
                               episode_rmse_deg(data["tracker_deg"], data["truth_deg"], rows_scored), atol=2e-6)
    # the gate is kept with the filter: a later evaluation reads it, the test episodes never choose it
    from rllib_depoint.learned_filter import baseline

    def no_regating(*a, **k):
        raise AssertionError("gated again")

    monkeypatch.setattr(baseline, "_validation_data", no_regating)
    step_cfg = filter_scenario(_land())
    assert baseline.validation_gate(trained, *baseline.load_checked_filter(trained, step_cfg), step_cfg) == gate


def _fake_filter(folder: Path, cfg, scale: float = 0.0, val_episodes: int = 6) -> Path:
    """A filter folder like training's (untrained weights; ``scale`` randomises the output layer: a filter
    worse than its base)."""
    names = feature_names(cfg.geometry.n_uavs, cfg.geometry.dims)
    torch.manual_seed(3)
    model = LearnedFilter(len(names), cfg.geometry.dims, hidden=8, target_scale_deg=0.05)
    if scale:
        torch.nn.init.normal_(model.head[-1].weight, std=scale)
    meta = {"scenario": filter_scenario(cfg).model_dump(mode="json"), "features": names,
            "settings": asdict(TrainSettings(val_episodes=val_episodes, num_envs=val_episodes)),
            "base_tracker": {"name": "kalman"}, "training": {"val_episodes": val_episodes}}
    save_filter(model, folder, meta)
    return folder


def test_a_filter_that_does_not_beat_its_base_on_validation_reports_the_base(policy, tmp_path, capsys):
    folder = _fake_filter(tmp_path / "worse", _land(), scale=1.0)
    out = tmp_path / "eval"
    assert _evaluate(policy, folder, out) == 0
    gate = json.loads((folder / GATE_FILE).read_text())
    assert not gate["use_learned"] and gate["diff_deg"] > 0
    assert "its base kalman reported" in capsys.readouterr().out
    scores = per_episode(out)
    np.testing.assert_allclose(scores["learned_filter_filtered"], scores["kalman_filtered"], atol=2e-6)
    rows = {r["controller"]: r for r in json.loads((out / "summary.json").read_text())}
    assert "gated off" in rows["learned_filter_filtered"]["condition"]


def _corrupt_json(folder: Path) -> None:
    (folder / META_FILE).write_text("{not json")


def _drop_val_episodes(folder: Path) -> None:
    meta = json.loads((folder / META_FILE).read_text())
    del meta["training"]["val_episodes"]
    (folder / META_FILE).write_text(json.dumps(meta))


@pytest.mark.parametrize("case, expected", [
    ("missing", "does not exist"),
    ("no_weights", "no filter.safetensors"),
    ("corrupt_json", "filter.json: not a learned filter record"),
    ("no_val_episodes", "training.val_episodes"),
    ("other_scenario", "field scenario."),
    ("corrupt_gate", "gate_validation.json is not a gate record"),
])
def test_a_bad_filter_folder_exits_2_naming_the_field(policy, tmp_path, capsys, case, expected):
    folder = tmp_path / "f"
    if case != "missing":
        _fake_filter(folder, scenario("parabolic_1d", n_uavs=2, length=LENGTH, start=START)
                     if case == "other_scenario" else _land())
    if case == "no_weights":
        (folder / "filter.safetensors").unlink()
    elif case == "corrupt_json":
        _corrupt_json(folder)
    elif case == "no_val_episodes":
        _drop_val_episodes(folder)
    elif case == "corrupt_gate":
        (folder / GATE_FILE).write_text("{half")
    out = tmp_path / "eval"
    assert _evaluate(policy, folder, out, episodes=2) == 2
    err = capsys.readouterr().err
    assert "--learned-filter" in err and expected in err, err
    assert not out.exists()  # nothing half-written
    assert case == "corrupt_gate" or not (folder / GATE_FILE).exists()


def test_a_filter_on_the_scanning_bayes_base_flies_that_formation(tmp_path, capsys):
    """A filter on the bayes_scan base (filter.json's base_tracker) flies the Bayes filter's rotating
    formation; gated off (an untrained filter does not beat its base), its column is that base's estimate on
    the same test episodes: the bayes_scan column with the filter's base parameters."""
    from rllib_depoint.env.config import with_step_actions
    from rllib_depoint.evaluation.tracker_baselines import score_tracker
    from rllib_depoint.learned_filter.bayes_base import BayesBase

    cfg = scenario("parabolic_2d", n_uavs=2, length=30, start=10)
    base = BayesBase({"q_scale": 4.0, "level_memory": 1.0, "n_particles": 300}, rotation_deg_per_step=11.459)
    names = base.feature_names(cfg.geometry.n_uavs, cfg.geometry.dims)
    meta = {"scenario": filter_scenario(cfg).model_dump(mode="json"), "features": names,
            "settings": asdict(TrainSettings(val_episodes=2, num_envs=2)), "base_tracker": base.record(),
            "training": {"val_episodes": 2}}
    folder = tmp_path / "scan_filter"
    save_filter(LearnedFilter(len(names), 2, hidden=8), folder, meta)
    policy = export(tmp_path / "policy", cfg)
    out = tmp_path / "eval"
    assert main(["evaluate", str(policy), "--episodes", "2", "--baselines", "static", "--learned-filter", str(folder),
                 "--out", str(out)]) == 0
    assert "its base bayes_scan reported" in capsys.readouterr().out
    scores = per_episode(out)
    np.testing.assert_allclose(scores["learned_filter_filtered"],
                               score_tracker(with_step_actions(cfg), "bayes_scan", base.record()["params"], 2, "test"),
                               atol=2e-6)
