"""MLflow tracking of a sweep: one parent run per sweep, one nested run per trial.

* The driver (``depoint sweep``) opens the parent run (experiment ``depoint-sweep/<name>``; its id is kept
  in ``<out>/sweep.json`` so ``--resume`` continues it) and passes an absolute tracking URI into the trials
  through ``TD3Config.depoint_tracking`` (a trial's working directory is not the driver's, so a relative
  ``sqlite:///mlflow.db`` would land elsewhere).
* Inside each trial, ``TrialTracking`` (an RLlib callback) opens the trial's run on its first
  ``on_train_result`` -- after a restore, so a trial resumed from its checkpoint finds its run id in the
  algorithm state (``TD3.tracking_state``, part of every checkpoint) and continues that run -- and logs
  the iteration's metrics at step = env steps.  Params: the searched fields (``policy.<field>``,
  ``scenario.<field>``), the scenario, policy, setting, n_uavs and seed, nothing of RLlib's config.
* The driver's ``TrialRunsCallback`` (a Tune callback) closes a trial's run with the trial's end:
  FINISHED when it completed or was stopped early by ASHA or the sweep's time budget (tag
  ``depoint.stopped_early``), FAILED on an error.
  A trial that was running when the driver was killed is continued by ``--resume``; a run whose process
  is gone and that no resume continues is marked KILLED by ``tidy_sweep_runs`` (resume start and sweep
  end) with the host/PID tags of ``rllib_depoint.tracking`` (the same as ``depoint runs tidy``).

MLflow's client API is used (no fluent "active run"), so nothing depends on process-global state inside
a Ray worker.
"""

from __future__ import annotations

import math
import os
import socket
import time
from typing import Any

from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.tune import Callback

from ..mlflow_tracking import TAG_HOST, TAG_PID, TAG_PID_START, _process_start

TAG_SWEEP = "depoint.sweep"
TAG_SWEEP_DIR = "depoint.sweep_dir"
TAG_TRIAL = "depoint.trial_id"
TAG_PARENT = "mlflow.parentRunId"  # MLflow's own nesting tag
RUN_ID_KEY = "depoint_mlflow_run_id"  # the trial's run id in its results (read by TrialRunsCallback)
#: per-iteration metrics of a trial run (flattened result keys -> MLflow names)
RESULT_METRICS = {
    "evaluation/validation_rmse_deg": "validation_rmse_deg",
    "evaluation/validation_match_rmse_deg": "validation_match_rmse_deg",
    "evaluation/validation_collisions": "validation_collisions",
    "env_runners/depointing_rmse_deg": "train_depointing_rmse_deg",
    "env_runners/gru_rmse_deg": "train_gru_rmse_deg",
    "env_runners/team_return_mean": "train_episode_return_mean",  # the team's return (not N times it)
    "env_runners/collisions": "train_collisions",
    "td3/gru_heldout_rmse_deg": "gru_heldout_rmse_deg",
    "num_env_steps_sampled_lifetime": "env_steps",
    "time_total_s": "time_total_s",
}


def _client(uri: str):
    os.environ.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")
    from mlflow.tracking import MlflowClient

    return MlflowClient(uri)


def _process_tags() -> dict[str, str]:
    pid = os.getpid()
    return {TAG_HOST: socket.gethostname(), TAG_PID: str(pid), TAG_PID_START: str(_process_start(pid) or time.time())}


def _get(result: dict, path: str):
    cur: Any = result
    for part in path.split("/"):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def experiment_id(uri: str, name: str) -> str:
    client = _client(uri)
    exp = client.get_experiment_by_name(name)
    return exp.experiment_id if exp is not None else client.create_experiment(name)


def open_parent_run(uri: str, sweep_name: str, out_dir: str, params: dict[str, Any],
                    run_id: str | None = None) -> tuple[str, str]:
    """(experiment id, parent run id): a new parent run, or the given one set RUNNING again (resume)."""
    client = _client(uri)
    exp_id = experiment_id(uri, f"depoint-sweep/{sweep_name}")
    if run_id is None:
        run = client.create_run(exp_id, run_name=os.path.basename(out_dir),
                                tags={TAG_SWEEP: sweep_name, TAG_SWEEP_DIR: out_dir, **_process_tags()})
        run_id = run.info.run_id
        from mlflow.entities import Param

        client.log_batch(run_id, params=[Param(k, str(v)[:500]) for k, v in params.items()])
    else:
        client.update_run(run_id, status="RUNNING")
        for k, v in _process_tags().items():
            client.set_tag(run_id, k, v)
    return exp_id, run_id


def close_run(uri: str, run_id: str, status: str = "FINISHED") -> None:
    _client(uri).set_terminated(run_id, status=status)


def tidy_sweep_runs(uri: str, parent_run_id: str) -> list[str]:
    """Mark KILLED this sweep's RUNNING trial runs whose process is gone (this host only); returns ids."""
    client = _client(uri)
    parent = client.get_run(parent_run_id)
    host = socket.gethostname()
    done = []
    runs = client.search_runs([parent.info.experiment_id],
                              f"tags.`{TAG_PARENT}` = '{parent_run_id}' and attributes.status = 'RUNNING'",
                              max_results=10_000)
    for run in runs:
        tags = run.data.tags
        if tags.get(TAG_HOST) != host or TAG_PID not in tags:
            continue
        started = _process_start(int(tags[TAG_PID]))
        if started is not None and abs(started - float(tags.get(TAG_PID_START, "nan"))) < 1.0:
            continue  # still running
        client.set_terminated(run.info.run_id, status="KILLED")
        client.set_tag(run.info.run_id, "depoint.tidied", f"trial process {tags[TAG_PID]} on {host} is gone")
        done.append(run.info.run_id)
    return done


def _trial_id(algorithm) -> str:
    """The Tune trial id (RLlib turns the trial's config dict into an AlgorithmConfig and drops Tune's trial
    info on the way, so ``Trainable.trial_id`` says "default"; the trial folder is ``trial_<id>``)."""
    storage = getattr(algorithm, "_storage", None)
    name = getattr(storage, "trial_dir_name", None) or "trial"
    return name[len("trial_"):] if name.startswith("trial_") else name


class TrialTracking(RLlibCallback):
    """RLlib callback of a sweep trial: its MLflow run, continued across restores (see module doc)."""

    def __init__(self):
        super().__init__()
        self._client = None
        self._run_id: str | None = None
        self._logged_up_to = -1

    def _open(self, algorithm, settings: dict) -> None:
        from mlflow.entities import Param

        client = _client(settings["uri"])
        run_id = algorithm.tracking_state.get("mlflow_run_id")
        if run_id is None:
            trial_id = trial_name = _trial_id(algorithm)
            run = client.create_run(settings["experiment_id"], run_name=str(trial_name),
                                    tags={TAG_PARENT: settings["parent_run_id"], TAG_SWEEP: settings["sweep"],
                                          TAG_TRIAL: str(trial_id), **_process_tags()})
            run_id = run.info.run_id
            ov = algorithm.config.depoint_overrides
            params = dict(settings.get("params", {}))
            for kind in ("policy", "scenario"):
                for field in settings.get("searched", {}).get(kind, []):
                    params[f"{kind}.{field}"] = (ov.get(kind) or {}).get(field)
            client.log_batch(run_id, params=[Param(k, str(v)[:500]) for k, v in params.items()])
            algorithm.tracking_state["mlflow_run_id"] = run_id
        else:  # restored from a checkpoint: the same run, RUNNING again, without re-logging its steps
            client.update_run(run_id, status="RUNNING")
            for k, v in _process_tags().items():
                client.set_tag(run_id, k, v)
            history = client.get_metric_history(run_id, "env_steps")
            self._logged_up_to = max((int(m.step) for m in history), default=-1)
        self._client, self._run_id = client, run_id

    def on_train_result(self, *, algorithm, metrics_logger=None, result: dict, **kwargs) -> None:
        settings = getattr(algorithm.config, "depoint_tracking", None)
        if not settings:
            return
        if self._run_id is None or algorithm.tracking_state.get("mlflow_run_id") != self._run_id:
            self._open(algorithm, settings)
        result[RUN_ID_KEY] = self._run_id
        step = int(_get(result, "num_env_steps_sampled_lifetime") or 0)
        if step <= self._logged_up_to:
            return
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        metrics = []
        for path, name in RESULT_METRICS.items():
            value = _get(result, path)
            if isinstance(value, (int, float)) and math.isfinite(float(value)):
                metrics.append(Metric(name, float(value), now, step))
        if metrics:
            self._client.log_batch(self._run_id, metrics=metrics)
        self._logged_up_to = step


class TrialRunsCallback(Callback):
    """Tune callback (driver side): ends each trial's MLflow run with the trial's own end."""

    def __init__(self, uri: str, iterations: int):
        self.uri = uri
        self.iterations = int(iterations)
        self._closed: set[str] = set()

    def _end(self, trial, status: str) -> None:
        run_id = (trial.last_result or {}).get(RUN_ID_KEY)
        if not run_id or run_id in self._closed:
            return
        self._closed.add(run_id)
        client = _client(self.uri)
        iters = int((trial.last_result or {}).get("training_iteration", 0))
        if status == "FINISHED" and iters < self.iterations:
            client.set_tag(run_id, "depoint.stopped_early",
                           f"after {iters} of {self.iterations} iterations (ASHA, or the sweep's time budget)")
        client.set_terminated(run_id, status=status)

    def on_trial_complete(self, iteration, trials, trial, **info):
        self._end(trial, "FINISHED")

    def on_trial_error(self, iteration, trials, trial, **info):
        self._end(trial, "FAILED")

    def on_experiment_end(self, trials, **info):
        # the trials the sweep's time budget stopped end with the experiment, without on_trial_complete
        for trial in trials:
            if trial.status == "TERMINATED":
                self._end(trial, "FINISHED")
