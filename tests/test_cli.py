"""CLI smoke tests that need no training: baselines, reports, bad input -> exit code 2, nothing half-written."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.cli import main
from rllib_depoint.evaluation.rollout import episode_rmse
from rllib_depoint.experiments.report import measurement_statistics

ROOT = Path(__file__).resolve().parents[1]
SCEN = str(ROOT / "env" / "parabolic_1d.yaml")
POL = str(ROOT / "policies" / "centralized.yaml")


def test_baseline_writes_rows_report_and_plots(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["baseline", "--env", SCEN, "--controller", "static", "follow", "--episodes", "4", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "baseline.csv").open()))
    assert [r["condition"].split()[1] for r in rows] == ["static", "static", "follow", "follow"]
    assert [r["condition"].endswith("Kalman filter on its match") for r in rows] == [False, True, False, True]
    assert all(0 < float(r["mean_rmse_deg"]) < 0.2 for r in rows)
    # the filter on a controller's matches improves on the matches themselves (same episodes)
    assert float(rows[1]["mean_rmse_deg"]) < float(rows[0]["mean_rmse_deg"])
    assert float(rows[3]["mean_rmse_deg"]) < float(rows[2]["mean_rmse_deg"])
    limits = json.loads((out / "limits.json").read_text())
    assert 0 < limits["kalman_floor_deg"] < limits["one_step_crb_deg"]
    for f in ("baseline.md", "error_cdf.png", "trace_static.png", "follow/report.md", "follow/report_trace.png"):
        assert (out / f).stat().st_size > 0
    assert "avg RMSE" in capsys.readouterr().out
    assert "Test episodes: 4;" in (out / "follow" / "report.md").read_text()  # the default split, named


def test_a_validation_report_says_so(tmp_path):
    out = tmp_path / "v"
    assert main(["baseline", "--env", SCEN, "--controller", "follow", "--episodes", "2", "--split", "validation",
                 "--out", str(out)]) == 0
    assert "Validation episodes: 2;" in (out / "follow" / "report.md").read_text()


@pytest.mark.parametrize("argv, needle", [
    (["baseline", "--env", "missing.yaml"], "does not exist"),
    (["baseline", "--env", SCEN, "--controller", "teleport"], "invalid choice"),
    (["baseline", "--env", SCEN, "--episodes", "0"], "positive integer"),
    (["baseline", "--env", SCEN, "--n-uavs", "9"], "n_uavs"),
    (["train", "--env", SCEN], "--policy"),
    (["train", "--set", "nokey"], "KEY=VALUE"),
    (["train", "--env", SCEN, "--policy", POL, "--env-set", "action.mode=jump"],
     "'offset'"),
    (["train", "--env", SCEN, "--policy", POL, "--setting", "none", "--env-set", "action.mode=offset"],
     "observation.include_estimate"),  # the YAML as written (the project setting observes the estimate)
    (["train", "--env", SCEN, "--policy", POL, "--env-set", "observation.include_estimate=false"],
     "observation.include_estimate"),  # the default (project) setting's offset actions need the estimate
    (["train", "--env", SCEN, "--policy", POL, "--setting", "best"], "invalid choice"),
    (["evaluate", "no/such/run"], "does not exist"),
    (["reproduce", "--rows", "nonsense", "--quick"], "allowed"),
])
def test_bad_input_exits_2_with_a_clear_message(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_bad_yaml_field_names_field_and_allowed_values(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("aut:\n  kind: horn\n")
    out = tmp_path / "never"
    assert main(["baseline", "--env", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "aut" in err and "'parabolic'" in err and "'ula'" in err
    assert not out.exists() and not list(tmp_path.glob(".never*"))


def test_episode_rmse_and_statistics_hand_computed():
    # two episodes, four steps, rewarded from step 2 on
    errors = np.array([[9.0, 9.0], [9.0, 9.0], [0.1, 0.3], [0.3, 0.4]])
    rmse = episode_rmse(errors, np.arange(4), start_step=2)
    assert np.allclose(rmse, [np.sqrt((0.01 + 0.09) / 2), np.sqrt((0.09 + 0.16) / 2)])
    trace = {"steps": np.arange(4),
             "true_deg": np.array([[[0.0], [0.0], [0.3], [0.6]]]),
             "estimate_deg": np.array([[[5.0], [5.0], [0.1], [0.65]]])}
    s = measurement_statistics(trace, start_step=2)
    assert s["peak_error_deg"] == pytest.approx(0.2)
    assert s["rms_error_deg"] == pytest.approx(np.sqrt((0.04 + 0.0025) / 2))
    assert s["time_over_0p2deg"] == 1.0 and s["detected_over_0p2deg"] == 0.5
    assert s["time_over_0p5deg"] == 0.5 and s["detected_over_0p5deg"] == 1.0
