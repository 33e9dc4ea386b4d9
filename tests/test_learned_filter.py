"""The learned filter (rllib_depoint/learned_filter): it learns, it round-trips, it refuses bad input.

The learning test is the land vehicle (turns and bumps through the tracking loop): the Kalman tracker's
random-acceleration model does not describe that motion, so a filter that learns the motion must beat
it on validation-seed episodes it never trained on.  Short episodes and a tiny budget keep it < 60 s.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rllib_depoint.env import load_scenario
from rllib_depoint.errors import UserInputError
from rllib_depoint.learned_filter.data import collect, feature_names, load_npz, save_npz
from rllib_depoint.learned_filter.model import (
    META_FILE,
    WEIGHTS_FILE,
    LearnedFilter,
    load_filter,
    save_filter,
)
from rllib_depoint.learned_filter.train import TrainSettings, episode_rmse_deg, scored_rows, train_filter


def _land(length: int = 300):
    return load_scenario("rllib_depoint/configs/env/land_1d.yaml", setting="project", **{"episode.length": length})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("filter")
    s = TrainSettings(train_episodes=96, val_episodes=16, hidden=32, batch_episodes=16, max_epochs=6,
                      patience=6, max_minutes=0.6, num_envs=96, seed=0)
    record = train_filter(_land(), out, s, out / "cache", log=lambda *_: None)
    return out, record


def test_trained_filter_beats_the_tracker_on_validation(trained):
    """A real improvement: the selected filter's validation RMSE is well below the Kalman tracker's on the
    same (validation-seed) episodes; and it is what the saved filter measures on them."""
    folder, record = trained
    tr = record["training"]
    assert tr["val_seeds"][0] >= 20_000_000 and tr["train_seeds"][1] < 10_000_000  # validation / training seeds
    assert tr["val_rmse_deg"] < 0.85 * tr["val_tracker_rmse_deg"], tr
    model, _ = load_filter(folder)
    cfg = _land()
    val = collect(cfg, "validation", 16)
    rows = scored_rows(cfg, val["features"].shape[1])
    learned = episode_rmse_deg(val["tracker_deg"] + model.correct_episodes(val["features"]), val["truth_deg"], rows)
    assert learned.mean() == pytest.approx(tr["val_rmse_deg"], rel=1e-5)


def test_zero_output_is_the_tracker():
    """Untrained, the last layer is zero: the filter's estimate is the tracker's."""
    m = LearnedFilter(5, 2)
    y, state = m(torch.randn(3, 7, 5))
    assert torch.count_nonzero(y) == 0 and state.shape == (1, 3, 64)


def test_save_load_round_trips_exactly(tmp_path):
    torch.manual_seed(1)
    m = LearnedFilter(6, 1, hidden=16, feature_mean=np.arange(6.0), feature_std=np.full(6, 2.0), target_scale_deg=0.3)
    for p in m.parameters():
        torch.nn.init.normal_(p)
    save_filter(m, tmp_path / "f", {"note": "test"})
    loaded, meta = load_filter(tmp_path / "f")
    assert meta["note"] == "test" and meta["architecture"]["hidden"] == 16
    for (k, a), (k2, b) in zip(m.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(a, b)
    x = np.random.default_rng(0).standard_normal((2, 9, 6)).astype(np.float32)
    assert np.array_equal(m.correct_episodes(x), loaded.correct_episodes(x))
    assert not any(p.suffix in (".pt", ".pkl") for p in (tmp_path / "f").iterdir())  # no pickle


def test_missing_folder_is_named(tmp_path):
    with pytest.raises(UserInputError, match="nowhere"):
        load_filter(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserInputError, match=WEIGHTS_FILE):
        load_filter(tmp_path / "empty")


def test_weights_of_another_shape_are_refused(tmp_path):
    save_filter(LearnedFilter(6, 1, hidden=16), tmp_path / "a", {})
    save_filter(LearnedFilter(6, 1, hidden=8), tmp_path / "b", {})
    (tmp_path / "b" / META_FILE).write_text((tmp_path / "a" / META_FILE).read_text())  # says hidden 16
    with pytest.raises(UserInputError, match=r"filter\.safetensors.*do not match"):
        load_filter(tmp_path / "b")
    (tmp_path / "a" / WEIGHTS_FILE).write_bytes(b"not a safetensors file")
    with pytest.raises(UserInputError, match="not a safetensors file"):
        load_filter(tmp_path / "a")
    (tmp_path / "a" / META_FILE).write_text(json.dumps({"architecture": {"hidden": 3}}))
    with pytest.raises(UserInputError, match=META_FILE):
        load_filter(tmp_path / "a")


def test_data_file_of_another_shape_is_refused(tmp_path):
    n_features = len(feature_names(2, 1))
    save_npz(tmp_path / "d.npz", {"features": np.zeros((2, 5, n_features + 1), np.float32),
                                  "truth_deg": np.zeros((2, 5, 1), np.float32)})
    with pytest.raises(UserInputError, match=r"d\.npz.*expected \(episodes, steps, 11\)"):
        load_npz(tmp_path / "d.npz", n_features)
    (tmp_path / "junk.npz").write_text("junk")
    with pytest.raises(UserInputError, match="junk.npz"):
        load_npz(tmp_path / "junk.npz", n_features)


def test_cli_evaluate_names_a_missing_folder(tmp_path, capsys):
    from rllib_depoint.cli import main

    assert main(["filter", "evaluate", str(tmp_path / "absent"), "--episodes", "2"]) == 2
    assert "absent" in capsys.readouterr().err
