"""``depoint sweep``: Ray Tune + Optuna over the project's RLlib TD3 algorithm.

The trainable is the ``TD3`` Algorithm class itself (``tune.Tuner(TD3, param_space=<TD3Config>)``): one
trial = one RLlib algorithm, one Tune iteration = ``budget.report_every_steps`` env steps of
``Algorithm.train()`` followed by RLlib's custom evaluation on the validation episodes
(``evaluation.ValidationEvaluation``: metric ``evaluation/<metric>``) and a checkpoint (RLlib's
``save_checkpoint``: modules, optimizers, replay buffer, counters, the trial's MLflow run id).

* search: ``OptunaSearch`` (TPE, seeded; define-by-run space from ``space.DefineByRun``; the base values
  as the first trial when ``defaults_trial``) behind a ``ConcurrencyLimiter``;
* scheduler: ``ASHAScheduler`` on the same metric (time unit: Tune iterations, from the env-step budget);
* output: the Tune experiment folder ``<out>`` (``storage_path`` = its parent) plus ``<out>/sweep.json``
  (the resolved sweep, the tracking URI and the parent MLflow run id) for ``--resume`` and ``--best``;
* resume: ``Tuner.restore(<out>, TD3)``: finished trials stay, unfinished ones continue from their last
  checkpoint, the searcher (Optuna study) and scheduler states come back from the experiment state.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import time
from pathlib import Path
from typing import Any

from ..errors import UserInputError
from .config import SweepConfig, load_sweep
from .evaluation import METRIC_PREFIX, METRICS
from .space import DefineByRun, defaults_point, param_key

SWEEP_FILE = "sweep.json"
TRAIN_ITERATION = "training_iteration"
ENV_STEPS = "num_env_steps_sampled_lifetime"


def tune_metric(sweep: SweepConfig) -> str:
    return METRIC_PREFIX + sweep.metric


def short_name(kind: str, field: str) -> str:
    """Display name of a searched field: policy fields as they are, scenario fields as ``env.<field>``."""
    return field if kind == "policy" else f"env.{field}"


def searched_fields(sweep: SweepConfig) -> list[tuple[str, str]]:
    return [("policy", f) for f in sweep.space.policy] + [("scenario", f) for f in sweep.space.scenario]


def resolve_uri(uri: str | None) -> str:
    """--tracking-uri, $MLFLOW_TRACKING_URI or sqlite:///<abs cwd>/mlflow.db, checked; a relative sqlite
    path made absolute (trials run in other working directories); "none": tracking off."""
    from ..tracking import check_tracking_uri

    uri = uri or os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd().resolve() / 'mlflow.db'}"
    uri = check_tracking_uri(uri)
    if uri.startswith("sqlite:///") and not uri.startswith("sqlite:////"):
        uri = f"sqlite:///{Path(uri[len('sqlite:///'):]).expanduser().resolve()}"
    return uri


# ------------------------------------------------------------------------------------------ the Tuner
def build_param_space(sweep: SweepConfig, tracking: dict[str, Any] | None = None):
    """The trials' ``TD3Config``: the base scenario/policy with the fixed fields, the dotted-field bases in
    ``depoint_overrides`` (the sampled fields are merged in by Tune), validation as RLlib evaluation."""
    from ..env import load_scenario
    from ..policies import load_policy_config, make_algorithm_config
    from ..policies.callbacks import DepointMetricsCallback
    from .evaluation import ValidationEvaluation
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


def read_state(out: Path) -> dict:
    path = Path(out) / SWEEP_FILE
    if not path.is_file():
        raise UserInputError(f"{str(out)!r} holds no sweep (no {SWEEP_FILE}); start one with depoint sweep "
                             f"tune/<sweep>.yaml --out {out}")
    try:
        return json.loads(path.read_text())
    except ValueError as exc:
        raise UserInputError(f"{path}: not a readable sweep state ({exc})") from None


def _common_params(sweep: SweepConfig) -> dict[str, Any]:
    scen, pol = sweep.base_scenario(), sweep.base_policy()
    return {"sweep": sweep.name, "scenario": scen.name, "policy": pol.name, "structure": pol.structure,
            "setting": sweep.setting or "none", "n_uavs": scen.geometry.n_uavs, "dims": scen.geometry.dims,
            "seed": sweep.seed, "steps_per_trial": sweep.budget.steps_per_trial,
            "validation_episodes": sweep.validation.episodes}


def _tracking(sweep: SweepConfig, out: Path, uri: str, parent_run_id: str | None) -> tuple[dict, str | None]:
    if uri.lower() == "none":
        return {}, None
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
    from ..outputs import check_output_target

    check_output_target(out)  # a file above it, a folder one cannot write, a full disk: before Ray starts
    uri = resolve_uri(tracking_uri)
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


# ---------------------------------------------------------------------------------- results / --best
def trial_rows(out: Path) -> list[dict[str, Any]]:
    """One row per trial from the Tune experiment folder (no Ray needed): id, state, searched values,
    iterations, env steps, last/best metric values, wall time, last checkpoint, per-iteration history."""
    import warnings

    from ray.tune import ExperimentAnalysis

    out = Path(out).resolve()
    sweep = SweepConfig.model_validate(read_state(out)["sweep"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ea = ExperimentAnalysis(str(out))
    frames = ea.trial_dataframes
    metric = tune_metric(sweep)
    rows = []
    for trial in ea.trials:
        cfg = trial.config
        ov = cfg.get("depoint_overrides", {})
        values = {short_name(k, f): (ov.get(k) or {}).get(f) for k, f in searched_fields(sweep)}
        df = frames.get(trial.trial_id)
        hist = []
        if df is not None and metric in df:
            cols = [c for c in dict.fromkeys((TRAIN_ITERATION, ENV_STEPS, "time_total_s", metric,
                                              METRIC_PREFIX + METRICS[0], METRIC_PREFIX + METRICS[1], "timestamp"))
                    if c in df]
            hist = df[cols].to_dict("records")
        last = trial.last_result or {}
        ckpt = trial.checkpoint.path if trial.checkpoint is not None else None
        vals = [h[metric] for h in hist if h.get(metric) is not None and math.isfinite(h[metric])]
        rows.append({
            "trial_id": trial.trial_id, "state": trial.status, "values": values,
            "iterations": int(last.get(TRAIN_ITERATION, 0) or 0), "env_steps": int(last.get(ENV_STEPS, 0) or 0),
            "metric": vals[-1] if vals else float("nan"),
            "best_metric": (min(vals) if sweep.mode == "min" else max(vals)) if vals else float("nan"),
            "gru_deg": last.get("evaluation", {}).get(METRICS[0], float("nan")),
            "match_deg": last.get("evaluation", {}).get(METRICS[1], float("nan")),
            "wall_s": float(last.get("time_total_s", float("nan")) or float("nan")),
            "checkpoint": ckpt, "history": hist, "config": cfg,
            "is_defaults": False,
        })
    if sweep.defaults_trial and rows:
        point = {short_name(k, f): v for (k, f), v in zip(searched_fields(sweep), _base_list(sweep))}
        for r in rows:
            if all(_same(r["values"].get(n), v) for n, v in point.items()):
                r["is_defaults"] = True
                break
    return rows


def _base_list(sweep: SweepConfig) -> list[Any]:
    from .config import base_values

    base = base_values(sweep)
    return [base[k][f] for k, f in searched_fields(sweep)]


def _same(a, b) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b or (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and list(a) == list(b))


def best_row(rows: list[dict], sweep: SweepConfig) -> dict | None:
    """The best trial by its final validation metric (what Optuna was told, what ``train`` reproduces),
    among the trials that reached ASHA's first rung (``budget.grace_period_steps``): a trial the sweep's
    time budget cut before it was measured at a budget no other trial was compared at (in the project
    setting, an actor that has not yet learned flies close to the base formation and can look best).
    Without any such trial, every scored trial is eligible."""
    scored = [r for r in rows if math.isfinite(r["metric"])]
    full = [r for r in scored if r["env_steps"] >= sweep.budget.grace_period_steps]
    if not scored:
        return None
    return (min if sweep.mode == "min" else max)(full or scored, key=lambda r: r["metric"])


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return json.dumps(v) if isinstance(v, (list, dict, bool)) or v is None else str(v)


def format_table(rows: list[dict], sweep: SweepConfig) -> str:
    names = [short_name(k, f) for k, f in searched_fields(sweep)]
    head = ["trial", "state", *names, "iter", "env_steps", "val_gru_deg", "val_match_deg", "wall_s"]
    body = [[r["trial_id"] + (" *" if r["is_defaults"] else ""), r["state"], *(_fmt(r["values"].get(n)) for n in names),
             str(r["iterations"]), str(r["env_steps"]), f"{r['gru_deg']:.4f}", f"{r['match_deg']:.4f}",
             f"{r['wall_s']:.0f}"] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)


def train_command(sweep: SweepConfig, row: dict, out: str | None = None) -> str:
    """The ``depoint train`` command that trains the trial's settings again (same seed and env steps)."""
    def rel(p: str) -> str:  # relative to the working directory where that is shorter and below it
        r = os.path.relpath(p)
        return p if r.startswith("..") else r

    cmd = ["depoint", "train", "--env", rel(sweep.scenario), "--policy", rel(sweep.policy)]
    cmd += ["--setting", sweep.setting or "none"]  # always: train's own default is the project's setting
    if sweep.n_uavs:
        cmd += ["--n-uavs", str(sweep.n_uavs)]
    cmd += ["--steps", str(row["env_steps"] or sweep.budget.steps_per_trial), "--seed", str(sweep.seed)]
    ov = row["config"].get("depoint_overrides", {})
    for k, v in {**sweep.fixed.policy, **{f: (ov.get("policy") or {}).get(f) for f in sweep.space.policy}}.items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    for k, v in {**sweep.fixed.scenario,
                 **{f: (ov.get("scenario") or {}).get(f) for f in sweep.space.scenario}}.items():
        cmd += ["--env-set", f"{k}={json.dumps(v)}"]
    cmd += ["--out", out or f"runs/{sweep.name}_best_{row['trial_id']}"]
    return " ".join(shlex.quote(c) for c in cmd)


def print_summary(out: Path) -> dict | None:
    out = Path(out).resolve()
    sweep = SweepConfig.model_validate(read_state(out)["sweep"])
    rows = trial_rows(out)
    print(format_table(rows, sweep))
    best = best_row(rows, sweep)
    if best is None:
        print("no trial has reported the validation metric yet")
        return None
    d = next((r for r in rows if r["is_defaults"]), None)
    vs = f"; the defaults trial {d['trial_id']}: {d['metric']:.4f} deg" if d is not None else ""
    print(f"\nbest trial {best['trial_id']} ({best['state']}, {best['iterations']} iterations, "
          f"{best['env_steps']} env steps, {best['wall_s']:.0f} s): {sweep.metric} = {best['metric']:.4f} deg on "
          f"{sweep.validation.episodes} validation episodes{vs}")
    for n, v in best["values"].items():
        print(f"  {n} = {_fmt(v)}")
    print(f"checkpoint: {best['checkpoint']}")
    print("reproduce it with:\n  " + train_command(sweep, best))
    return best


def export_best(out: Path, dest: Path) -> Path:
    """The best trial's last checkpoint as a ``depoint train`` run folder (config.json, checkpoints/ with
    the project's hash manifest and the safe policy export), so ``depoint evaluate <dest> --split test``
    scores it like any run."""
    import shutil

    from ..experiments import checkpoints
    from ..experiments.train import _write_json
    from ..outputs import fresh_run_folder
    from ..policies import load_inference_policy
    from ..policies.export import export_policy

    out = Path(out).resolve()
    sweep = SweepConfig.model_validate(read_state(out)["sweep"])
    best = best_row(trial_rows(out), sweep)
    if best is None or not best["checkpoint"]:
        raise UserInputError(f"{str(out)!r}: no trial with a checkpoint and a validation metric yet")
    ov = best["config"]["depoint_overrides"]
    scen = sweep.base_scenario(**{f: ov["scenario"][f] for f in sweep.space.scenario})
    pol = sweep.base_policy(**{f: ov["policy"][f] for f in sweep.space.policy})
    dest = Path(dest).resolve()
    fresh_run_folder(dest)
    dest.mkdir(parents=True, exist_ok=True)
    from ..env.config import setting_name

    _write_json(dest / "config.json", {"scenario": scen.model_dump(), "policy": pol.model_dump(),
                                       "setting": setting_name(sweep.setting), "seed": sweep.seed, "steps": best["env_steps"],
                                       "sweep": {"folder": str(out), "trial_id": best["trial_id"],
                                                 "checkpoint": best["checkpoint"]}})
    src = Path(best["checkpoint"])
    policy = load_inference_policy(src)

    def write(p: Path) -> None:
        shutil.copytree(src, p, dirs_exist_ok=True)
        export_policy(policy, p / "policy", scenario=scen, policy_name=pol.name)

    checkpoints.save(dest / "checkpoints", best["iterations"], best["env_steps"], write)
    print(f"wrote {dest}/ (trial {best['trial_id']}); score it once on test episodes with:\n"
          f"  depoint evaluate {os.path.relpath(dest)} --split test")
    return dest

