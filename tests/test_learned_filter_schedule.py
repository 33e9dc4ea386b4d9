"""The learned filter's cosine step-size schedule (``--lr-schedule cosine``): its values, and a training on a
cached synthetic data set that it drives (seconds: no episodes are flown)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rllib_depoint.env import load_scenario
from rllib_depoint.learned_filter.data import feature_names, save_npz
from rllib_depoint.learned_filter.train import TrainSettings, cosine_lr, data_key, train_filter


def test_cosine_lr_runs_from_lr_to_zero():
    lrs = [cosine_lr(2e-3, k, 100) for k in range(0, 101)]
    assert lrs[0] == pytest.approx(2e-3) and lrs[50] == pytest.approx(1e-3) and lrs[100] == pytest.approx(0.0)
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))  # never rises
    assert cosine_lr(2e-3, 500, 100) == pytest.approx(0.0)  # past the end it stays at 0


def _synthetic(cfg, n: int, rng) -> dict:
    """Episodes whose residual (truth - tracker) is 0.01 x the innovation feature: learnable from the inputs."""
    t_len, f = cfg.episode.length + 1, len(feature_names(cfg.geometry.n_uavs, cfg.geometry.dims))
    x = rng.standard_normal((n, t_len, f)).astype(np.float32)
    tracker = rng.standard_normal((n, t_len, 1)).astype(np.float32)
    return {"features": x, "tracker_deg": tracker, "truth_deg": tracker + 0.01 * x[..., :1],
            "episode_seeds": np.arange(n)}


def test_cosine_schedule_trains_and_is_recorded(tmp_path):
    torch.set_num_threads(1)
    cfg = load_scenario("rllib_depoint/configs/env/land_1d.yaml", setting="project", **{"episode.length": 100})
    s = TrainSettings(train_episodes=32, val_episodes=8, hidden=8, batch_episodes=8, max_epochs=10, patience=100,
                      lr_schedule="cosine", lr=2e-2, max_minutes=1.0, seed=0)
    rng = np.random.default_rng(0)
    cache = tmp_path / "cache"
    for split, n, explore in (("training", 32, True), ("validation", 8, False)):
        save_npz(cache / data_key(cfg, split, n, explore, s.random_start_fraction), _synthetic(cfg, n, rng))
    record = train_filter(cfg, tmp_path / "out", s, cache, log=lambda *_: None)
    tr = record["training"]
    assert record["settings"]["lr_schedule"] == "cosine"
    assert tr["history"][-1]["epoch"] == pytest.approx(10.0)  # the whole schedule ran (no early stop)
    untrained = 0.01 * 1.0  # the residual's RMS: the untrained filter outputs 0
    assert tr["val_rmse_deg"] < 0.5 * untrained, tr["history"]
