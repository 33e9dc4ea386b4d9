"""``depoint evaluate --baselines bayes_scan``: the Bayes filter on the raw powers in its scanning formation
as a column, tuned on validation episodes (the bayes_powers filter first, then the rotation), kept in
tracker_params.json, scored on the same test episodes as kalman; refused with exit 2 where it cannot fly.

The policy is a tiny untrained export (built without Ray): only the baseline columns matter here.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.cli import main
from rllib_depoint.env import load_scenario
from rllib_depoint.env.config import with_step_actions
from rllib_depoint.evaluation.bayes_scan import (
    RADIUS_KEY,
    ROTATION_KEY,
    scan_candidates,
    scan_label,
    scan_mismatch,
)
from rllib_depoint.evaluation.conditions import EVALUATE_BASELINES
from rllib_depoint.evaluation.tracker_baselines import TRACKER_PARAMS_FILE, score_tracker

CONFIGS = Path(__file__).resolve().parents[1] / "rllib_depoint" / "configs" / "env"


def scenario(name: str, n_uavs: int | None = None, length: int = 30, start: int = 10):
    extra = {} if n_uavs is None else {"n_uavs": n_uavs}
    return load_scenario(CONFIGS / f"{name}.yaml", setting="project", **extra,
                         **{"episode.length": length, "reward.start_step": start})


def export(folder: Path, cfg) -> Path:
    """A real (untrained, tiny) policy export of ``cfg``, built without Ray."""
    from rllib_depoint.env import obs_layout
    from rllib_depoint.policies.config import EstimatorSettings
    from rllib_depoint.policies.export import ActingModule, export_policy
    from rllib_depoint.policies.inference import InferencePolicy

    lay = obs_layout(cfg)
    mc = {"layout": lay.to_dict(), "hidden": [8], "estimator": EstimatorSettings(hidden=4).model_dump(),
          "action_dim": lay.n_uavs * lay.dims, "input_index": None}
    policy = InferencePolicy([ActingModule(mc)], lay.n_uavs, lay.dims)
    policy.structure = "centralized"
    return export_policy(policy, folder, scenario=cfg)


def per_episode(out: Path) -> dict[str, np.ndarray]:
    with (out / "rmse_per_episode.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_bayes_scan_is_a_column_on_the_kalman_episodes(tmp_path, capsys):
    cfg = scenario("parabolic_2d", n_uavs=2, length=20, start=5)
    policy = export(tmp_path / "policy", cfg)
    out = tmp_path / "eval"
    assert main(["evaluate", str(policy), "--episodes", "2", "--baselines", "kalman", "bayes_scan",
                 "--tune-episodes", "2", "--out", str(out)]) == 0
    rows = {r["controller"]: r for r in json.loads((out / "summary.json").read_text())}
    assert {"kalman_filtered", "bayes_scan_filtered"} <= set(rows)
    scores = per_episode(out)
    # the same test episodes: each column is what that estimator measures on the test split's first episodes
    step_cfg = with_step_actions(cfg)
    record = json.loads((out / TRACKER_PARAMS_FILE).read_text())[cfg.name]["trackers"]
    np.testing.assert_allclose(scores["kalman_filtered"], score_tracker(step_cfg, "kalman", None, 2, "test"),
                               atol=2e-6)
    scan = record["bayes_scan"]
    np.testing.assert_allclose(scores["bayes_scan_filtered"],
                               score_tracker(step_cfg, "bayes_scan", scan["params"], 2, "test"), atol=2e-6)
    # tuned on validation episodes: the Bayes filter's own grid first, then every rotation and radius with its
    # parameters
    assert scan["filter_params_from"] == "bayes_powers" and scan["validation_episodes"] == 2
    filt = {k: v for k, v in scan["params"].items() if k not in (ROTATION_KEY, RADIUS_KEY)}
    assert filt == record["bayes_powers"]["params"]
    assert [c["params"] for c in scan["candidates"]] == scan_candidates(filt)
    assert scan["validation_mean_rmse_deg"] == min(c["mean_rmse_deg"] for c in scan["candidates"])
    val = score_tracker(step_cfg, "bayes_scan", scan["params"], 2, "validation")
    assert val.mean() == pytest.approx(scan["validation_mean_rmse_deg"], abs=2e-6)
    assert f"formation {scan_label(scan['params'])} (" in rows["bayes_scan"]["condition"]


def test_a_scenario_the_scan_cannot_fly_exits_2_naming_the_allowed_ones(tmp_path, capsys):
    cfg = scenario("parabolic_1d", n_uavs=2, length=20, start=5)
    assert scan_mismatch(cfg) is not None
    policy = export(tmp_path / "policy", cfg)
    out = tmp_path / "eval"
    assert main(["evaluate", str(policy), "--episodes", "2", "--baselines", "kalman_scaled", "bayes_scan",
                 "--tune-episodes", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--baselines bayes_scan" in err and "needs geometry.dims 2" in err
    assert "parabolic_2d" in err  # an allowed scenario is named
    assert not out.exists()  # nothing half-written, nothing tuned first


def test_the_choices_come_from_the_registries():
    from rllib_depoint.physics.trackers.registry import LIMITS, NAMES

    assert set(EVALUATE_BASELINES) == {"static", "follow", *NAMES, "bayes_scan", *LIMITS}
