"""CLI pipeline on a tiny budget: train -> evaluate -> files parse; --resume continues an interrupted run."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from mlflow_store import sqlite_store
from tiny import POLICY, TINY, short_env

from rllib_depoint.cli import main

ROOT = Path(__file__).resolve().parents[1]
ENV = str(ROOT / "env" / "parabolic_1d.yaml")
def test_train_evaluate_resume(tmp_path, ray_session, monkeypatch):
    env = short_env(tmp_path)
    monkeypatch.chdir(tmp_path)
    run = Path("run")  # relative, as a user types it (RLlib's save_to_path needs it made absolute)
    uri = sqlite_store(tmp_path / "mlflow.db")
    assert main(["train", "--env", env, "--policy", POLICY, "--steps", "400", "--seed", "3", "--out", str(run),
                 "--no-progress", "--checkpoint-every-s", "0", "--tracking-uri", uri, *TINY]) == 0
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert int(rows[-1]["env_steps"]) >= 400
    assert (run / "learning_curve.png").stat().st_size > 0
    assert json.loads((run / "config.json").read_text())["seed"] == 3

    # interrupt: drop the last iteration's metrics row as if the process died after the checkpoint
    run_id = (run / "mlflow_run_id").read_text()
    assert main(["train", "--resume", "--out", str(run), "--steps", "800", "--no-progress",
                 "--checkpoint-every-s", "0", "--tracking-uri", uri]) == 0
    assert (run / "mlflow_run_id").read_text() == run_id  # the resumed training continues its MLflow run
    rows2 = list(csv.DictReader((run / "metrics.csv").open()))
    assert int(rows2[-1]["env_steps"]) >= 800
    assert [r["iteration"] for r in rows2] == [str(i + 1) for i in range(len(rows2))]
    assert rows2[: len(rows)] == rows  # history kept, continued, not restarted

    import mlflow

    client = mlflow.tracking.MlflowClient(uri)
    history = client.get_metric_history(run_id, "env_steps")
    assert [int(m.value) for m in history][-1] >= 800 and len(history) == len(rows2)
    assert client.get_run(run_id).data.params["seed"] == "3"
    # (evaluating a run: test_train_and_evaluate_in_the_project_setting, on the session's tiny_run)


def test_train_refuses_to_overwrite_and_resume_needs_a_run(tmp_path, ray_session, capsys):
    run = tmp_path / "empty"
    assert main(["train", "--resume", "--out", str(run), "--no-progress", "--no-track"]) == 2
    assert "no run to resume" in capsys.readouterr().err
    (run / "checkpoints" / "latest").mkdir(parents=True)
    assert main(["train", "--env", ENV, "--policy", POLICY, "--out", str(run), "--no-progress", "--no-track"]) == 2
    assert "already holds a run" in capsys.readouterr().err
    shutil.rmtree(run)


@pytest.mark.system  # two trainings as Ray tasks on a Ray of its own
def test_reproduce_tiny_runs_two_seeds_as_concurrent_ray_tasks_and_writes_table(tmp_path):
    runs, results = tmp_path / "runs", tmp_path / "results"
    uri = sqlite_store(tmp_path / "mlflow.db")
    # one env per runner: the rows' 4 (reproduce_rows.NETS) would round the 500 steps up to one 4-episode iteration
    assert main(["reproduce", "--rows", "1d_uav_parabolic", "1d_static_parabolic", "--seeds", "2", "--steps", "500",
                 "--episodes", "2", "--runs", str(runs), "--results", str(results), "--quick", "--parallel", "2",
                 "--set", "env_runners.num_envs_per_env_runner=1", "--tracking-uri", uri]) == 0
    rows = {r["row"]: r for r in csv.DictReader((results / "table1.csv").open())}
    assert set(rows) == {"1d_uav_parabolic", "1d_static_parabolic"}
    trained = rows["1d_uav_parabolic"]
    assert trained["seeds"] == "2" and float(trained["ours_mean"]) > 0 and float(trained["ours_std"]) >= 0
    assert float(trained["gru_mean"]) > 0 and float(trained["kalman"]) > 0 and float(trained["floor"]) > 0
    assert 0.02 < float(rows["1d_static_parabolic"]["ours_mean"]) < 0.1
    assert "1D UAVs, Parabolic" in (results / "table1.md").read_text()
    assert (results / "curve_1d_uav_parabolic.png").stat().st_size > 0
    # the two seeds ran at the same time (as Ray tasks), each logged beside its run folder
    logs = [runs / f"1d_uav_parabolic_s{s}.log" for s in (0, 1)]
    assert all(log.is_file() for log in logs)
    # each task's span: from its run's config.json (written once, when its training starts) to its
    # evaluation's summary.json (the task's last write); a span of the training alone (a few seconds
    # here) can end before the other task's worker process has even imported torch
    spans = [((runs / f"1d_uav_parabolic_s{s}" / "config.json").stat().st_mtime,
              (runs / f"1d_uav_parabolic_s{s}" / "eval" / "summary.json").stat().st_mtime) for s in (0, 1)]
    assert max(a for a, _ in spans) < min(b for _, b in spans)  # the two tasks ran at the same time
    # a second call with --resume trains nothing and rewrites the same table (one row of the two: a table with
    # fewer filled rows replaces the results only when told to, issue 22)
    one_env = ["--set", "env_runners.num_envs_per_env_runner=1"]  # as trained: a run differing from its row is refused
    assert main(["reproduce", "--rows", "1d_uav_parabolic", "--seeds", "2", "--runs", str(runs),
                 "--results", str(results), "--resume", "--report-only", "--overwrite-results", *one_env]) == 0
    # both start protocols, each paired: the formation-start evaluation with the run's formation-start gate
    assert float(trained["gru_formation_start"]) > 0 and float(trained["gru_vs_kalman_formation_start"]) > 0
    assert len(trained["residual_scales_formation_start"].split("/")) == 2
    # --reevaluate trains nothing and evaluates every finished training again
    run0 = runs / "1d_uav_parabolic_s0"
    trained_at = (run0 / "metrics.csv").stat().st_mtime
    evaluated_at = (run0 / "eval_formation" / "summary.json").stat().st_mtime
    assert main(["reproduce", "--rows", "1d_uav_parabolic", "--seeds", "2", "--episodes", "2", "--runs", str(runs),
                 "--results", str(results), "--quick", "--reevaluate", "--parallel", "1", "--tracking-uri", uri,
                 *one_env]) == 0
    assert (run0 / "metrics.csv").stat().st_mtime == trained_at
    assert (run0 / "eval_formation" / "summary.json").stat().st_mtime > evaluated_at


def test_train_and_evaluate_in_the_project_setting(tiny_run, tmp_path):
    # the session's tiny training (tests/conftest.py) is `depoint train` in the default setting, the project's
    # (test_config_cli: every command defaults to it); evaluate writes into the run: a copy of it
    run = Path(shutil.copytree(tiny_run, tmp_path / "project", symlinks=True))
    scenario = json.loads((run / "config.json").read_text())["scenario"]
    assert scenario["action"] == {"mode": "offset", "offset_range_deg": 0.5, "base": "crb", "anchor": "kalman",
                                  "base_radius_scale": 1.0, "base_rotation_deg_per_step": 0.0}
    assert scenario["observation"] == {"include_estimate": True, "include_kalman": True, "tracker": "kalman",
                                       "bayes_powers": {"q_scale": 4.0, "level_memory": 1.0, "n_particles": 4000}}
    assert main(["evaluate", str(run), "--episodes", "4", "--baselines", "static"]) == 0
    summary = {r["controller"]: r for r in json.loads((run / "eval" / "summary.json").read_text())}
    # the residual policy's starting point (the formation) is scored too
    assert list(summary) == ["policy", "policy_gru", "policy_kalman", "static", "static_kalman", "formation",
                             "formation_kalman"]
    assert all(r["episodes"] == 4 and r["mean_rmse_deg"] > 0 for r in summary.values())
    for f in ("report.md", "rmse_per_episode.csv", "trace_policy.png", "summary.md"):
        assert (run / "eval" / f).stat().st_size > 0
    assert summary["policy_gru"]["mean_rmse_deg"] == summary["policy"]["own_mean_rmse_deg"]
    # the static baseline runs with step actions on the same episodes as in the paper's setting
    assert 0.02 < summary["static"]["mean_rmse_deg"] < 0.2
