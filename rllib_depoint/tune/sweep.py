"""``depoint sweep``: Ray Tune + Optuna over the project's RLlib TD3 algorithm.

The trainable is the ``TD3`` Algorithm class itself (``tune.Tuner(TD3, param_space=<TD3Config>)``): one
trial = one RLlib algorithm, one Tune iteration = ``budget.report_every_steps`` env steps of
``Algorithm.train()`` followed by RLlib's custom evaluation on the validation episodes
(``evaluation.ValidationEvaluation``: metric ``evaluation/<metric>``) and a checkpoint (RLlib's
``save_checkpoint``: modules, optimizers, replay buffer, counters, the trial's MLflow run id).

* search: ``OptunaSearch`` (TPE, seeded; define-by-run space from ``space.DefineByRun``; the base values
  as the first trial when ``defaults_trial``) behind a ``ConcurrencyLimiter``;
* scheduler: ``ASHAScheduler`` on the same metric (time unit: Tune iterations, from the env-step budget);
* results (the trial table, the best trial, ``--export``): tune/results.py;
* output: the Tune experiment folder ``<out>`` (``storage_path`` = its parent) plus ``<out>/sweep.json``
  (the resolved sweep, the tracking URI and the parent MLflow run id) for ``--resume`` and ``--best``;
* resume: ``Tuner.restore(<out>, TD3)``: finished trials stay, unfinished ones continue from their last
  checkpoint, the searcher (Optuna study) and scheduler states come back from the experiment state.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from ..env import load_scenario
from ..errors import UserInputError
from ..mlflow_tracking import absolute_uri, check_tracking_uri
from ..outputs import check_output_target
from .config import SweepConfig, load_sweep
from .evaluation import METRIC_PREFIX, METRICS, ValidationEvaluation
from .results import (  # noqa: F401  (the results' names, importable from here as before the split)
    ENV_STEPS,
    SWEEP_FILE,
    TRAIN_ITERATION,
    best_row,
    export_best,
    format_table,
    print_summary,
    read_state,
    searched_fields,
    short_name,
    train_command,
    trial_rows,
    tune_metric,
)
from .space import DefineByRun, defaults_point, param_key


# ------------------------------------------------------------------------------------------ the Tuner
def build_param_space(sweep: SweepConfig, tracking: dict[str, Any] | None = None):
    """The trials' ``TD3Config``: the base scenario/policy with the fixed fields, the dotted-field bases in
    ``depoint_overrides`` (the sampled fields are merged in by Tune), validation as RLlib evaluation."""
    # lazy: RLlib's algorithm and callback stack (~170 modules over Ray Tune): `sweep --best` needs none
    from ..policies import load_policy_config, make_algorithm_config
    from ..policies.callbacks import DepointMetricsCallback
    from .tracking import TrialTracking

    cfg = make_algorithm_config(sweep.base_scenario(), sweep.base_policy(), seed=sweep.seed,
                                env_steps_per_iteration=sweep.budget.report_every_steps)
    cfg.depoint_overrides = {
        "scenario_base": load_scenario(sweep.scenario).model_dump(),
        "policy_base": load_policy_config(sweep.policy).model_dump(),
        "n_uavs": sweep.n_uavs,
        "scenario": sweep.scenario_overrides(),
        "policy": dict(sweep.fixed.policy),
    }
    # every trial is scored from the base scenario's reward start, whatever reward.start_step it samples
    validation = ValidationEvaluation(sweep.validation.episodes, score_from_step=sweep.base_scenario().reward.start_step)
    cfg.evaluation(evaluation_interval=1, custom_evaluation_function=validation)
    cfg.callbacks(callbacks_class=[DepointMetricsCallback, TrialTracking])
    cfg.depoint_tracking = dict(tracking or {})
    return cfg


def _trial_dirname(trial) -> str:
    return f"trial_{trial.trial_id}"


def reporter(sweep: SweepConfig):
    """The console table: trial, state, the searched parameters, iterations, env steps, the metrics."""
    from ray.tune import CLIReporter

    params = {param_key(kind, f): short_name(kind, f) for kind, f in searched_fields(sweep)}
    metrics = {TRAIN_ITERATION: "iter", ENV_STEPS: "env_steps", METRIC_PREFIX + METRICS[0]: "val_gru_deg",
               METRIC_PREFIX + METRICS[1]: "val_match_deg", "time_total_s": "time_s"}
    return CLIReporter(metric_columns=metrics, parameter_columns=params, metric=tune_metric(sweep),
                       mode=sweep.mode, sort_by_metric=False, max_report_frequency=60, max_column_length=24,
                       max_progress_rows=60, print_intermediate_tables=True)


def make_tuner(sweep: SweepConfig, out: Path, tracking: dict[str, Any] | None, uri: str):
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search import ConcurrencyLimiter
    from ray.tune.search.optuna import OptunaSearch

    # lazy: RLlib's algorithm stack, as in build_param_space
    from ..policies import TD3
    from .tracking import TrialRunsCallback

    metric, b = tune_metric(sweep), sweep.budget
    searcher = OptunaSearch(space=DefineByRun(sweep), metric=metric, mode=sweep.mode, seed=sweep.seed,
                            points_to_evaluate=[defaults_point(sweep)] if sweep.defaults_trial else None)
    scheduler = ASHAScheduler(time_attr=TRAIN_ITERATION, metric=metric, mode=sweep.mode, max_t=b.iterations,
                              grace_period=min(b.grace_iterations, b.iterations), reduction_factor=b.reduction_factor)
    callbacks = [TrialRunsCallback(uri, b.iterations)] if tracking else []
    return tune.Tuner(
        TD3,
        param_space=build_param_space(sweep, tracking),
        tune_config=tune.TuneConfig(
            search_alg=ConcurrencyLimiter(searcher, max_concurrent=sweep.concurrency), scheduler=scheduler,
            num_samples=sweep.trials, trial_dirname_creator=_trial_dirname, reuse_actors=False,
            time_budget_s=b.time_budget_s),
        run_config=tune.RunConfig(
            name=out.name, storage_path=str(out.parent), stop={TRAIN_ITERATION: b.iterations},
            checkpoint_config=tune.CheckpointConfig(checkpoint_frequency=1, num_to_keep=2, checkpoint_at_end=True),
            progress_reporter=reporter(sweep), callbacks=callbacks, verbose=1,
            failure_config=tune.FailureConfig(max_failures=0)),
    )


# ------------------------------------------------------------------------------------- run / resume
def _write_state(out: Path, state: dict) -> None:
    tmp = out / (SWEEP_FILE + ".tmp")
    tmp.write_text(json.dumps(state, indent=2, default=str))
    tmp.replace(out / SWEEP_FILE)


def _common_params(sweep: SweepConfig) -> dict[str, Any]:
    scen, pol = sweep.base_scenario(), sweep.base_policy()
    return {"sweep": sweep.name, "scenario": scen.name, "policy": pol.name, "structure": pol.structure,
            "setting": sweep.setting or "none", "n_uavs": scen.geometry.n_uavs, "dims": scen.geometry.dims,
            "seed": sweep.seed, "steps_per_trial": sweep.budget.steps_per_trial,
            "validation_episodes": sweep.validation.episodes}


def _tracking(sweep: SweepConfig, out: Path, uri: str, parent_run_id: str | None) -> tuple[dict, str | None]:
    if uri.lower() == "none":
        return {}, None
    # lazy: RLlib's callback stack (tune.tracking), only with a tracking URI
    from .tracking import open_parent_run

    params = {**_common_params(sweep), "metric": sweep.metric, "trials": sweep.trials,
              "concurrency": sweep.concurrency,
              **{f"space.{short_name(k, f)}": json.dumps((sweep.space.policy if k == "policy" else
                                                          sweep.space.scenario)[f].model_dump())
                 for k, f in searched_fields(sweep)}}
    exp_id, parent = open_parent_run(uri, sweep.name, str(out), params, run_id=parent_run_id)
    return {"uri": uri, "experiment_id": exp_id, "parent_run_id": parent, "sweep": sweep.name,
            "params": _common_params(sweep),
            "searched": {"policy": list(sweep.space.policy), "scenario": list(sweep.space.scenario)}}, parent


def _finish(sweep: SweepConfig, out: Path, state: dict, grid_ok: bool) -> None:
    uri, parent = state.get("tracking_uri"), state.get("parent_run_id")
    rows = trial_rows(out)
    unfinished = [r["trial_id"] for r in rows if r["state"] not in ("TERMINATED", "ERROR")]
    if unfinished:  # stopped (SIGINT/SIGTERM) before every trial ended: resumable
        print(f"sweep stopped with {len(unfinished)} unfinished trial(s); continue it with "
              f"depoint sweep --resume {out}", flush=True)
    if parent:
        # lazy: RLlib's callback stack (tune.tracking), only with a parent run
        from .tracking import close_run, tidy_sweep_runs

        tidy_sweep_runs(uri, parent)  # the stopped trials' runs: KILLED (a resume continues them)
        best = best_row(rows, sweep)
        if best is not None:
            from mlflow.tracking import MlflowClient

            client = MlflowClient(uri)
            client.log_metric(parent, f"best_{sweep.metric}", best["metric"])
            client.set_tag(parent, "depoint.best_trial", best["trial_id"])
        close_run(uri, parent, "KILLED" if unfinished else "FINISHED" if grid_ok else "FAILED")


def _tune_env() -> None:
    # the legacy console output, so the CLIReporter table is used (Tune's new output ignores reporters)
    os.environ["RAY_AIR_NEW_OUTPUT"] = "0"
    # experiment state (which trials finished) saved every 5 s instead of >= 10 s: a driver killed right
    # after a trial finished resumes with that trial finished, instead of restoring it once more
    os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "5")


def run_sweep(sweep_path: str, out: Path | None = None, trials: int | None = None, concurrent: int | None = None,
              tracking_uri: str | None = None) -> Path:
    """Validate, then run a new sweep into ``out`` (default runs/sweeps/<name>); returns the folder."""
    sweep = load_sweep(sweep_path, trials=trials, concurrency=concurrent)  # ConfigError before Ray starts
    out = Path(out or f"runs/sweeps/{sweep.name}").resolve()
    if out.exists() and not out.is_dir():
        raise UserInputError(f"--out {str(out)!r} is a file, not a folder: choose a folder path")
    if out.exists() and any(out.iterdir()):
        raise UserInputError(f"--out {str(out)!r} already holds files (a sweep?): continue it with "
                             f"depoint sweep --resume {out}, or choose another --out")

    check_output_target(out)  # a file above it, a folder one cannot write, a full disk: before Ray starts
    uri = absolute_uri(check_tracking_uri(tracking_uri))  # absolute: trials run in other working directories
    # lazy: looked up when called, so tests that stub ray_runtime.ray_session reach this call
    from ..ray_runtime import ray_session

    out.mkdir(parents=True, exist_ok=True)
    state = {"sweep": sweep.model_dump(), "sweep_file": str(Path(sweep_path).resolve()), "tracking_uri": uri,
             "parent_run_id": None, "started": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    tracking, parent = _tracking(sweep, out, uri, None)
    state["parent_run_id"] = parent
    _write_state(out, state)
    print(f"sweep {sweep.name}: setting {sweep.setting or 'none'}, {sweep.trials} trials, {sweep.concurrency} at a time, up to "
          f"{sweep.budget.steps_per_trial} env steps each; metric {sweep.metric} ({sweep.mode}) on "
          f"{sweep.validation.episodes} validation episodes; folder {out}", flush=True)
    _tune_env()
    with ray_session(num_cpus=max(2, sweep.concurrency)):
        grid = make_tuner(sweep, out, tracking, uri).fit()
    _finish(sweep, out, state, not grid.errors)
    print_summary(out)
    return out


def resume_sweep(out: Path) -> Path:
    """Continue a sweep whose driver was stopped or killed (``Tuner.restore``)."""
    from ray import tune

    # lazy: RLlib's algorithm stack; ray_session looked up when called (tests stub it)
    from ..policies import TD3
    from ..ray_runtime import ray_session

    out = Path(out).resolve()
    state = read_state(out)
    sweep = SweepConfig.model_validate(state["sweep"])
    if not tune.Tuner.can_restore(str(out)):
        raise UserInputError(f"{str(out)!r} holds no Tune experiment state yet (the driver stopped before its "
                             f"first trial): start the sweep again in a new --out")
    uri = state["tracking_uri"]
    tracking: dict[str, Any] = {}
    if state.get("parent_run_id"):
        # lazy: RLlib's callback stack (tune.tracking), only with a parent run
        from .tracking import tidy_sweep_runs

        tidy_sweep_runs(uri, state["parent_run_id"])  # runs of the killed trial processes: KILLED until resumed
        tracking, _ = _tracking(sweep, out, uri, state["parent_run_id"])
    print(f"sweep {sweep.name}: resuming {out}", flush=True)
    _tune_env()
    with ray_session(num_cpus=max(2, sweep.concurrency)):
        # the same param_space again: Tune stores the config's objects (the RLModule spec's classes, the
        # callbacks) as placeholders and resolves them from it; without it a trial the searcher creates in
        # the resumed session gets the bare placeholders ("`module` (('__ref_ph', ...)) must be type")
        grid = tune.Tuner.restore(str(out), trainable=TD3, param_space=build_param_space(sweep, tracking),
                                  resume_unfinished=True, resume_errored=True).fit()
    _finish(sweep, out, state, not grid.errors)
    print_summary(out)
    return out
