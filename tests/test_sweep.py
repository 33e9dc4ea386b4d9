"""``depoint sweep``: real Ray Tune runs (OptunaSearch behind a ConcurrencyLimiter, ASHA) of the RLlib TD3
algorithm on a tiny budget, the validation metric, the best-trial report and its train command, MLflow
tracking, resume after the driver is SIGKILLed, bad sweep YAML, and the shipped sweeps."""

from __future__ import annotations

import glob
import json
import os
import pickle
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from mlflow_store import sqlite_store
from tiny import short_env

from rllib_depoint.cli import main
from rllib_depoint.policies.config import load_policy_config

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")
METRIC = "evaluation/validation_rmse_deg"
SHIPPED_POLICY = load_policy_config(POLICY)  # the defaults trial's values


def _with(values: list, *more) -> list:
    """``values`` and ``more``, each once, in order: a choice that holds the shipped default (the defaults
    trial must be a point of the space, whatever the policy YAML ships)"""
    return list(dict.fromkeys([*values, *more]))


def _sweep_yaml(folder: Path, trials: int = 3, iterations: int = 3, **extra) -> Path:
    """A tiny sweep: 200-step episodes, tiny nets, 200 warm-up steps, 200 env steps per Tune iteration."""
    data = {
        "name": "tiny",
        "scenario": short_env(folder),
        "policy": POLICY,
        "setting": "project",
        "n_uavs": 2,
        # a quarter TD3 update per env step and 2 GRU epochs: what is tested is the sweep's machinery, not
        # how well its trials learn (the defaults trial's 256-256 nets made the most of this test's time); a
        # 4-episode residual gate for the best trial's train command (the gate has its own tests); one env per
        # runner, so that a Tune iteration is the budget's 200 env steps (the shipped 4 would sample 4 episodes)
        "fixed": {"policy": {"td3.warmup_steps": 200, "td3.batch_size": 64, "td3.updates_per_env_step": 0.25,
                             "estimator.epochs": 2, "residual_gate.episodes": 4,
                             "env_runners.num_envs_per_env_runner": 1}, "scenario": {}},
        "budget": {"steps_per_trial": 200 * iterations, "report_every_steps": 200, "grace_period_steps": 400,
                   "reduction_factor": 2},
        "trials": trials,
        "concurrency": 2,
        "seed": 0,
        "validation": {"episodes": 3},
        "defaults_trial": True,
        "space": {
            "policy": {
                # conditional: the number of layers, then each width (Optuna define-by-run)
                "td3.hidden": {"dist": "layers", "layers": {"low": 1, "high": 2},
                               "width": {"dist": "choice", "values": _with([16, 32], *SHIPPED_POLICY.td3.hidden)}},
                "estimator.hidden": {"dist": "choice", "values": _with([8, 16], SHIPPED_POLICY.estimator.hidden)},
                "td3.actor_lr": {"dist": "loguniform", "low": 1e-4, "high": 1e-3},
            },
            "scenario": {"reward.collision_penalty": {"dist": "uniform", "low": 0.0, "high": 0.5}},
        },
    }
    data.update(extra)
    p = folder / "tiny.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _trials(out: Path, live: bool = False) -> dict[str, list[dict]]:
    """{trial id: its results (result.json lines)}; ``live``: a file being written may end in half a line"""
    res = {}
    for f in glob.glob(str(out / "trial_*" / "result.json")):
        text = [x for x in Path(f).read_text().splitlines() if x.strip()]
        lines = []
        for i, x in enumerate(text):
            try:
                lines.append(json.loads(x))
            except ValueError:
                if not (live and i == len(text) - 1):
                    raise
        res[Path(f).parent.name[len("trial_"):]] = lines
    return res


def _trial_data(out: Path) -> list[tuple[dict, str]]:
    """[(trial, its run metadata as JSON)] from the newest Tune experiment state file."""
    # the newest session's file by the timestamp in its name (a restore rewrites the older ones too)
    files = sorted(glob.glob(str(out / "experiment_state-*.json")))
    if not files:
        return []
    try:
        data = json.loads(Path(files[-1]).read_text())
    except ValueError:  # being rewritten
        return []
    return [(json.loads(trial_json), meta) for trial_json, meta in data["trial_data"]]


def _states(out: Path) -> dict[str, str]:
    """{trial id: status} from the newest Tune experiment state file."""
    return {t["trial_id"]: t["status"] for t, _ in _trial_data(out)}


def _recorded_checkpoints(out: Path) -> dict[str, int]:
    """{trial id: training iteration of its latest checkpoint the driver has written into its experiment state}.

    A checkpoint folder appears on disk before the driver records it (it saves its state every
    TUNE_GLOBAL_CHECKPOINT_S); a driver killed in between restarts that trial from scratch, as Tune
    documents, so only a recorded checkpoint can be resumed from."""
    from ray.tune.utils.serialization import TuneFunctionDecoder

    decoder = TuneFunctionDecoder(allow_cloudpickle=True)  # our own sweep's state file
    recorded = {}
    for t, meta in _trial_data(out):
        latest = decoder.decode(meta)["checkpoint_manager"].latest_checkpoint_result
        if latest is not None:
            recorded[t["trial_id"]] = latest.metrics["training_iteration"]
    return recorded


def _runs(uri: str):
    from mlflow.tracking import MlflowClient

    client = MlflowClient(uri)
    exp = client.get_experiment_by_name("depoint-sweep/tiny")
    runs = client.search_runs([exp.experiment_id], max_results=1000)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs if "mlflow.parentRunId" in r.data.tags]
    return client, parents, children


def test_sweep_runs_trials_and_best_reproduces(tmp_path, ray_session, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # 2 trials, 2 at a time: one wave (a third trial only waited for a free slot, doubling the wall time; a
    # trial the searcher creates after others ended is test_sweep_resume_after_driver_killed's 4th)
    sweep = _sweep_yaml(tmp_path, trials=2, iterations=3)
    out = tmp_path / "sweeps" / "tiny"
    uri = sqlite_store(tmp_path / "mlflow.db")
    t0 = time.time()
    assert main(["sweep", str(sweep), "--out", str(out), "--tracking-uri", uri]) == 0
    wall = time.time() - t0
    console = capsys.readouterr().out

    # the trials ran, as RLlib TD3 trials, 2 at a time, each reporting the validation metric every iteration
    results = _trials(out)
    assert len(results) == 2 and set(_states(out).values()) == {"TERMINATED"}
    for lines in results.values():
        assert lines and all(0 < r["evaluation"]["validation_rmse_deg"] < 10 for r in lines)
        assert all(0 < r["evaluation"]["validation_match_rmse_deg"] < 10 for r in lines)
        assert [r["training_iteration"] for r in lines] == list(range(1, len(lines) + 1))
        assert lines[-1]["num_env_steps_sampled_lifetime"] == 200 * len(lines)
    starts = sorted(min(r["timestamp"] - r["time_total_s"] for r in lines) for lines in results.values())
    ends = sorted(max(r["timestamp"] for r in lines) for lines in results.values())
    assert starts[1] < ends[0], "the first two trials should run concurrently"
    print(f"tiny sweep: {wall:.0f} s wall")

    # the searched values reached the trained algorithm (its checkpointed config and modules); the
    # conditional widths are one list per trial
    from rllib_depoint.policies import load_inference_policy

    configs = {}
    for tid in results:
        params = json.loads((out / f"trial_{tid}" / "params.json").read_text())
        ov = params["depoint_overrides"]
        n = ov["samples"]["td3.hidden.layers"]
        assert ov["policy"]["td3.hidden"] == [ov["samples"][f"td3.hidden.width_{i}"] for i in range(n)]
        ckpt = sorted((out / f"trial_{tid}").glob("checkpoint_*"))[-1]
        with (ckpt / "class_and_ctor_args.pkl").open("rb") as fh:
            used = pickle.load(fh)["ctor_args_and_kwargs"][0][0]  # the TD3Config the trial ran, as a dict
        assert used["hidden"] == ov["policy"]["td3.hidden"]  # resolved into TD3Config.hidden by validate()
        assert used["actor_lr"] == pytest.approx(ov["policy"]["td3.actor_lr"])
        assert used["estimator_config"]["hidden"] == ov["policy"]["estimator.hidden"]
        assert used["num_steps_sampled_before_learning_starts"] == 200  # a fixed field
        scen = used["env_config"]["scenario"]
        assert scen["reward"]["collision_penalty"] == pytest.approx(ov["scenario"]["reward.collision_penalty"])
        assert scen["action"]["mode"] == "offset" and scen["episode"]["length"] == 200  # project setting, base
        actor = load_inference_policy(ckpt).modules[0].actor
        widths = [m.out_features for m in actor.modules() if isinstance(m, torch.nn.Linear)][:-1]
        assert widths == ov["policy"]["td3.hidden"]
        configs[tid] = ov
    # the shipped defaults ran as one of the trials (Optuna points_to_evaluate): the policy YAML's values
    shipped = SHIPPED_POLICY
    assert any(ov["policy"]["td3.hidden"] == list(shipped.td3.hidden)
               and ov["policy"]["estimator.hidden"] == shipped.estimator.hidden
               and ov["policy"]["td3.actor_lr"] == pytest.approx(shipped.td3.actor_lr) for ov in configs.values())

    # the console table: trial, state, the searched parameters, iterations, the metric; no RLlib config keys
    assert "val_gru_deg" in console and "td3.hidden" in console and "env.reward.collision_penalty" in console
    assert "TERMINATED" in console and "num_env_runners" not in console and "best trial" in console

    # MLflow: one parent run, one nested run per trial with only the meaningful parameters, metrics per iteration
    client, parents, children = _runs(uri)
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    assert len(children) == 2 and {r.info.status for r in children} == {"FINISHED"}
    for r in children:
        assert r.data.tags["mlflow.parentRunId"] == parents[0].info.run_id
        assert {"policy.td3.hidden", "policy.td3.actor_lr", "scenario.reward.collision_penalty", "seed",
                "scenario", "policy"} <= set(r.data.params) and len(r.data.params) < 25
        hist = client.get_metric_history(r.info.run_id, "validation_rmse_deg")
        tid = r.data.tags["depoint.trial_id"]
        assert [int(m.step) for m in hist] == [200 * (i + 1) for i in range(len(results[tid]))]

    # --best: the best trial and the exact train command that reproduces it
    assert main(["sweep", "--best", str(out)]) == 0
    best_out = capsys.readouterr().out
    assert "best trial" in best_out and "defaults trial" in best_out
    cmd = next(line.strip() for line in best_out.splitlines() if line.strip().startswith("depoint train"))
    best_id = best_out.split("best trial ", 1)[1].split()[0]
    vals = [lines[-1]["evaluation"]["validation_rmse_deg"] for lines in results.values()]
    assert results[best_id][-1]["evaluation"]["validation_rmse_deg"] == min(vals)
    argv = shlex.split(cmd)
    for flag in ("--setting", "--n-uavs", "--steps", "--set", "--env-set", "--env", "--policy", "--seed"):
        assert flag in argv
    argv[argv.index("--out") + 1] = str(tmp_path / "repro")
    assert main(argv[1:] + ["--no-progress", "--no-track"]) == 0
    run_cfg = json.loads((tmp_path / "repro" / "config.json").read_text())
    ov = configs[best_id]
    assert run_cfg["policy"]["td3"]["hidden"] == ov["policy"]["td3.hidden"]
    assert run_cfg["policy"]["estimator"]["hidden"] == ov["policy"]["estimator.hidden"]
    assert run_cfg["policy"]["td3"]["actor_lr"] == pytest.approx(ov["policy"]["td3.actor_lr"])
    assert run_cfg["policy"]["td3"]["warmup_steps"] == 200
    assert run_cfg["scenario"]["reward"]["collision_penalty"] == pytest.approx(ov["scenario"]["reward.collision_penalty"])
    assert run_cfg["scenario"]["action"]["mode"] == "offset" and run_cfg["steps"] == results[best_id][-1][
        "num_env_steps_sampled_lifetime"]

    # the best trial's checkpoint (an RLlib pickle) is unpickled only when the user says it is trusted
    assert main(["sweep", "--best", str(out), "--export", str(tmp_path / "untrusted_run")]) == 2
    assert not (tmp_path / "untrusted_run").exists()
    # the best trial's checkpoint as a run folder, scored on test episodes by depoint evaluate
    assert main(["sweep", "--best", str(out), "--export", str(tmp_path / "best_run"), "--trust-pickle",
                 "--plots", str(tmp_path / "plots")]) == 0
    assert main(["evaluate", str(tmp_path / "best_run"), "--split", "test", "--episodes", "2",
                 "--baselines", "static"]) == 0
    summary = json.loads((tmp_path / "best_run" / "eval" / "summary.json").read_text())
    assert [r["controller"] for r in summary][:2] == ["policy", "policy_gru"]
    assert (tmp_path / "plots" / "metric_per_trial.png").stat().st_size > 0
    assert (tmp_path / "plots" / "param_importances.png").stat().st_size > 0


def _kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL the driver's process group, then whatever of its session (Ray's daemons) left the group."""
    import psutil

    sid = proc.pid
    os.killpg(sid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.time() + 10
    while time.time() < deadline:
        left = []
        for p in psutil.process_iter():
            try:
                if os.getsid(p.pid) == sid:
                    left.append(p)
            except (ProcessLookupError, PermissionError, psutil.Error):
                continue
        if not left:
            return
        for p in left:
            try:
                p.kill()
            except psutil.Error:
                pass
        time.sleep(0.5)


@pytest.mark.system  # a sweep driver in a subprocess, killed and resumed
def test_sweep_resume_after_driver_killed(tmp_path):
    # 4 trials, 2 at a time: at the kill the 4th has not been created yet, so the resumed session's
    # searcher creates it (Tune must resolve the config's placeholders from the restored param_space)
    sweep = _sweep_yaml(tmp_path, trials=4, iterations=4)
    out = tmp_path / "sweeps" / "tiny"
    uri = sqlite_store(tmp_path / "mlflow.db")
    cmd = [sys.executable, "-m", "rllib_depoint.cli", "sweep"]
    log = (tmp_path / "first.log").open("w")
    proc = subprocess.Popen(cmd + [str(sweep), "--out", str(out), "--tracking-uri", uri], cwd=tmp_path,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        # kill once one trial has finished and another is running with a checkpoint the driver recorded
        deadline, killed_at = time.time() + 420, None  # generous: the 2 cores are shared
        while time.time() < deadline and proc.poll() is None:
            states = _states(out)
            done = [t for t, s in states.items() if s == "TERMINATED"]
            running = [t for t, s in states.items() if s == "RUNNING"] if done else []
            # ... and not finished: the state file is up to TUNE_GLOBAL_CHECKPOINT_S old, so a trial it
            # shows RUNNING may have ended since; the trial's own result.json is written as it goes
            recorded = _recorded_checkpoints(out) if running else {}
            lines = _trials(out, live=True)
            running = [t for t in running if recorded.get(t, 0) > 0 and len(lines.get(t, [])) < 4]
            if done and running:
                killed_at = (done, running, {t: len(v) for t, v in lines.items()})
                break
            time.sleep(0.2)
    finally:
        _kill_session(proc)
    assert killed_at is not None, (tmp_path / "first.log").read_text()[-3000:]
    done, running, lines_before = killed_at

    resumed = subprocess.run(cmd + ["--resume", str(out)], cwd=tmp_path, capture_output=True, text=True,
                             timeout=360, start_new_session=True)
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    states = _states(out)
    assert len(states) == 4 and set(states.values()) == {"TERMINATED"}
    results = _trials(out)
    # the kill left a trial for the resumed session to create (as it does whenever only one had ended)
    assert len(lines_before) < 4 or len(done) > 1
    for t in done:  # finished trials were not rerun
        assert len(results[t]) == lines_before[t]
        assert all(r["iterations_since_restore"] == i + 1 for i, r in enumerate(results[t]))
    # the running trials continued from their checkpoints (iterations go on, not start again at 1)
    restored = [t for t in running if any(r["iterations_since_restore"] < r["training_iteration"] for r in results[t])]
    assert restored, {t: [(r["training_iteration"], r["iterations_since_restore"]) for r in results[t]] for t in running}
    for t in restored:
        # to the end of its budget (4), or to ASHA's stop: at its rung (2), or at 3 when the trial had reached
        # the rung before the kill but the restored scheduler state had not recorded it (ASHA decides at the first
        # result at or past a milestone it has not recorded for the trial); env steps went on from the
        # checkpoint, not from 0
        last = results[t][-1]["training_iteration"]
        assert last in (2, 3, 4)
        assert results[t][-1]["num_env_steps_sampled_lifetime"] == 200 * last

    # the Optuna searcher state came back: the study of the resumed session (its searcher-state file, named
    # by the session's start) is the killed one's, continued: the trials told before the kill are in it with
    # the same values, and every trial is complete
    states_files = sorted(glob.glob(str(out / "searcher-state-*.pkl")))
    first, last = states_files[0], states_files[-1]
    with open(first, "rb") as fh:
        before = pickle.load(fh)["_ot_study"].trials
    with open(last, "rb") as fh:
        after = pickle.load(fh)["_ot_study"].trials
    assert first != last and len(after) == 4 and all(t.state.name == "COMPLETE" for t in after)
    told = [t for t in before if t.state.name == "COMPLETE"]
    assert told and all(after[t.number].value == t.value and after[t.number].params == t.params for t in told)

    # MLflow: a resumed trial continued its own run; nothing is left RUNNING
    client, parents, children = _runs(uri)
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    assert not [r for r in children if r.info.status == "RUNNING"]
    for t in restored:
        mine = [r for r in children if r.data.tags.get("depoint.trial_id") == t]
        assert len(mine) == 1 and mine[0].info.status == "FINISHED"
        steps = [int(m.step) for m in client.get_metric_history(mine[0].info.run_id, "validation_rmse_deg")]
        assert steps == sorted(set(steps)) and steps[-1] == 200 * results[t][-1]["training_iteration"]


BAD = [
    ({"trails": 3}, "trails", "allowed fields"),
    ({"budget": {"steps_per_trial": 600, "report_every_steps": 200, "grace_period_steps": 400,
                 "reduction_factr": 2}}, "reduction_factr", "allowed fields"),
    ({"space": {"policy": {"td3.actor_lr": {"dist": "loguniform", "low": 1e-3, "high": 1e-3}}}},
     "space.policy.td3.actor_lr", "empty range"),
    ({"space": {"policy": {"td3.actor_lr": {"dist": "uniform", "low": 1e-3, "high": 1e-4}}}},
     "space.policy.td3.actor_lr", "inverted range"),
    ({"space": {"policy": {"td3.actor_lr": {"dist": "normal", "low": 1e-4, "high": 1e-3}}}},
     "space.policy.td3.actor_lr", "'uniform', 'loguniform', 'int', 'choice', 'layers'"),
    ({"space": {"policy": {"td3.actorlr": {"dist": "uniform", "low": 1e-4, "high": 1e-3}}}},
     "td3.actorlr", "allowed fields: actor_lr"),
    ({"space": {"scenario": {"reward.colision_penalty": {"dist": "uniform", "low": 0, "high": 1}}}},
     "reward.colision_penalty", "allowed fields: collision_penalty"),
    ({"space": {"policy": {"td3.actor_lr": {"dist": "uniform", "low": 0.0, "high": 1e-3}}}},
     "td3.actor_lr", "greater than 0"),
    ({"space": {"policy": {"estimator.hidden": {"dist": "choice", "values": [8, 16]}}}},
     "estimator.hidden", "not among the choices"),
    ({"space": {}}, "space", "search space is empty"),
    ({"setting": "lab"}, "setting", "allowed: paper, project, none"),
]


@pytest.mark.parametrize("change,names,says", BAD)
def test_bad_sweep_yaml_exits_2_before_ray(tmp_path, capsys, monkeypatch, change, names, says):
    import rllib_depoint.ray_runtime as ray_runtime

    def no_ray(*a, **k):
        raise AssertionError("Ray must not start for a bad sweep file")

    monkeypatch.setattr(ray_runtime, "ray_session", no_ray)
    sweep = _sweep_yaml(tmp_path, **change)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--tracking-uri", "none"]) == 2
    err = capsys.readouterr().err
    assert names in err and says in err, err
    assert not out.exists()


def test_sweep_cli_usage_errors(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "missing.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["sweep", "--resume", str(tmp_path)]) == 2
    assert "holds no sweep" in capsys.readouterr().err
    assert main(["sweep"]) == 2
    assert "exactly one of" in capsys.readouterr().err
    scen = (tmp_path / "s.yaml")
    scen.write_text(yaml.safe_dump({"name": "x", "scenario": "nowhere.yaml", "policy": POLICY, "trials": 1,
                                    "budget": {"steps_per_trial": 200, "report_every_steps": 200,
                                               "grace_period_steps": 200},
                                    "space": {"policy": {"td3.tau": {"dist": "uniform", "low": 0.001, "high": 0.01}}}}))
    assert main(["sweep", str(scen), "--tracking-uri", "none"]) == 2
    assert "scenario: file" in capsys.readouterr().err


SHIPPED = sorted((ROOT / "tune").glob("*.yaml"))


def test_the_three_sweeps_are_shipped():
    assert {"network", "reward", "paper_2d"} <= {p.stem for p in SHIPPED}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_sweep_validates(path):
    import optuna

    from rllib_depoint.tune import load_sweep
    from rllib_depoint.tune.space import ROOT_KEY, DefineByRun, defaults_point

    sweep = load_sweep(path)
    assert sweep.metric.startswith("validation_") and sweep.metric.endswith("_deg")
    assert sweep.budget.grace_period_steps > sweep.base_policy().td3.warmup_steps  # ASHA never judges warm-up
    # a few define-by-run samples resolve into valid policies and scenarios
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    if sweep.defaults_trial:
        study.enqueue_trial(defaults_point(sweep))
    space = DefineByRun(sweep)
    for _ in range(4):
        trial = study.ask()
        combined = space(trial) or {}
        sampled = {"policy": {}, "scenario": {}}
        for key, value in {**trial.params, **combined}.items():
            root, kind, field = key.split("/", 2)
            assert root == ROOT_KEY
            if kind in sampled:
                sampled[kind][field] = value
        sweep.base_policy(**sampled["policy"])
        sweep.base_scenario(**sampled["scenario"])
        study.tell(trial, 1.0)


def test_trial_runs_end_with_their_trials(tmp_path):
    """The driver-side Tune callback closes each trial's MLflow run: FINISHED on completion and for the trials
    the sweep's time budget stops (Tune ends those with the experiment, without on_trial_complete), FAILED
    on an error; a paused trial (an interrupted sweep) is left for tidy_sweep_runs / --resume."""
    from types import SimpleNamespace

    from mlflow.tracking import MlflowClient

    from rllib_depoint.tune.tracking import RUN_ID_KEY, TrialRunsCallback, experiment_id

    uri = sqlite_store(tmp_path / "mlflow.db")
    client = MlflowClient(uri)
    exp = experiment_id(uri, "depoint-sweep/unit")
    ids = [client.create_run(exp).info.run_id for _ in range(4)]
    trials = [SimpleNamespace(status=s, last_result={RUN_ID_KEY: i, "training_iteration": n})
              for s, i, n in zip(["TERMINATED", "TERMINATED", "ERROR", "PAUSED"], ids, [10, 3, 2, 4])]
    cb = TrialRunsCallback(uri, iterations=10)
    cb.on_trial_complete(0, trials, trials[0])
    cb.on_trial_error(0, trials, trials[2])
    cb.on_experiment_end(trials)  # trial 1: stopped by the time budget
    runs = {i: client.get_run(i) for i in ids}
    assert [runs[i].info.status for i in ids] == ["FINISHED", "FINISHED", "FAILED", "RUNNING"]
    assert "depoint.stopped_early" not in runs[ids[0]].data.tags
    assert "time budget" in runs[ids[1]].data.tags["depoint.stopped_early"]


def test_best_trial_is_chosen_among_trials_that_reached_the_first_rung():
    from rllib_depoint.tune.config import load_sweep
    from rllib_depoint.tune.sweep import best_row

    sweep = load_sweep(ROOT / "tune" / "reward.yaml")  # grace period 8000 env steps
    rows = [{"trial_id": "cut", "metric": 0.0300, "env_steps": 4000},  # the time budget stopped it early
            {"trial_id": "full", "metric": 0.0364, "env_steps": 20000},
            {"trial_id": "rung", "metric": 0.0366, "env_steps": 8000},
            {"trial_id": "nan", "metric": float("nan"), "env_steps": 20000}]
    assert best_row(rows, sweep)["trial_id"] == "full"
    assert best_row(rows[:1], sweep)["trial_id"] == "cut"  # nothing reached the rung: every scored trial counts
    assert best_row(rows[3:], sweep) is None
