"""``depoint reproduce``: train and evaluate every Table I row, write docs/results/table1.{md,csv}.

Each (row, seed) is one Ray task (``_train_and_evaluate``: a training, then its evaluation on the test
episodes), at most ``--parallel`` at a time: on one machine they share the local Ray, on a cluster
(``--address``, ``RAY_ADDRESS``, or the whole command submitted as a Ray job) they fan out over its
workers, which need the run folder on shared storage (k8s/ mounts one).  Static rows run the static
baseline in the driver.  The table is rewritten after every finished task; ``--resume`` skips evaluated
seeds and resumes interrupted trainings from their last checkpoint.

The rows are catalogued in ``reproduce_rows.py``; the statistics and tables are written by
``reproduce_results.py``; the checks before anything trains or is written are in ``reproduce_guard.py``.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

from ..env.config import DEFAULT_SETTING, setting_name
from ..errors import UserInputError
from ..mlflow_tracking import absolute_uri, check_tracking_uri, prepare_store
from ..outputs import output_dir
from ..policies import load_policy_config
from .reproduce_guard import check_results, check_runs, filled_rows
from .reproduce_results import _archive_summaries, _row_result, _write_beyond, _write_plots, _write_results
from .reproduce_rows import (
    FORMATION_EVAL,
    NETS,
    QUICK_GATE_EPISODES,
    TABLES,
    Row,
    _policy_file,
    _scenario_file,
    run_name,
)
from .residual_gate import ensure_gate
from .run_folder import GATE_FILE, resolve_run
from .scenario_input import load_checked_scenario
from .train import train_run


def reproduce(rows: list[str] | None, seeds: int, quick: bool, out_runs: Path, results: Path, parallel: int,
              episodes: int, resume: bool, steps: int | None = None, report_only: bool = False,
              address: str | None = None, tracking_uri: str | None = None,
              setting: str | None = DEFAULT_SETTING, table: str = "table1", reevaluate: bool = False,
              overwrite_results: bool = False, policy_overrides: dict | None = None) -> list[dict]:
    """``setting``: the measurement-system setting of every row that does not fix its own (the Fig. 4
    rows run the paper's); None or ``none``: the scenario YAMLs as written.  ``table``: ``table1`` (the
    paper's Table I) or ``beyond`` (the scenarios beyond the paper, docs/results/beyond_paper.md).
    ``reevaluate``: train nothing; every finished training's actor gate is chosen again where its file
    predates the per-start gates, and its test evaluations are run again (e.g. after an evaluation change).
    ``overwrite_results``: write the table even where it has fewer filled rows than the results file it
    replaces (reproduce_guard.py; otherwise refused, nothing written).  ``policy_overrides``: dotted policy
    YAML fields (``--set``) applied to every policy row over the row's own overrides."""
    if table not in TABLES:
        raise UserInputError(f"--table {table!r}: allowed {', '.join(TABLES)}")
    all_rows, stem = TABLES[table]
    unknown = [k for k in (rows or []) if k not in all_rows]
    if unknown:
        raise UserInputError(f"--rows: unknown row(s) {unknown}; allowed: {', '.join(all_rows)}")
    setting = setting or "none"
    selected = [replace(all_rows[k], setting=all_rows[k].setting or setting) for k in (rows or all_rows)]
    if policy_overrides:  # --set: every policy row, over its own fields (the run folders record them)
        selected = [replace(r, overrides={**r.overrides, **policy_overrides}) if r.policy else r for r in selected]
    if quick:  # the actor gate on fewer validation episodes (the full budget's 200 x 2 starts x 3 scales)
        selected = [replace(r, overrides={**r.overrides, "residual_gate.episodes": QUICK_GATE_EPISODES})
                    if r.policy else r for r in selected]
    fixed = sorted({f"{r.key}: {r.setting}" for r in selected if all_rows[r.key].setting})
    print(f"reproduce: {len(selected)} rows, setting {setting_name(setting)}"
          + (f" ({'; '.join(fixed)})" if fixed else ""), flush=True)
    out_runs = out_runs.resolve()
    # every run of the rows trained for its row; with nothing to train, at least one (reproduce_guard.py)
    # (--report-only: where it would replace a results file with filled rows)
    check_runs(out_runs, selected, seeds, reevaluate or (report_only and filled_rows(results / f"{stem}.csv") > 0),
               _scenario_file, _policy_file)
    if not (reevaluate or report_only):
        out_runs.mkdir(parents=True, exist_ok=True)
    jobs = []
    for row in selected:
        if row.policy is None:
            continue
        row_steps = steps or (row.quick_steps if quick else row.steps)
        for s in range(seeds):
            run = out_runs / run_name(row.key, s)
            done = (run / "checkpoints" / "latest").exists()
            if reevaluate:
                if done:
                    jobs.append((row, s, run, row_steps, "evaluate"))
                continue
            if (run / "eval" / "summary.json").is_file():
                continue
            jobs.append((row, s, run, row_steps, done and resume))
    # seed 0 of every row first: a reproduction stopped part-way has every row, not every seed of a few
    jobs.sort(key=lambda j: j[1])
    # 64-64 nets: 6.3 s of CPU per 1000 env steps (benchmarks/bench_net_sizes.py), i.e. ~150 env steps/s
    # per training process on a free core, 256-256: 16.2 s, ~60/s; evaluation ~0.3 s per test episode and
    # seed with the fast 2D matcher (seed 0 adds the baselines).  Round 4 (36 trainings, 2 at a time, the
    # box also running the test suite) took about twice the estimate.
    eval_s = 0.3 * episodes
    # the gate after each training: 3 scales x 2 start protocols on its validation episodes, ~0.08 s each
    # (round 7: 25 s for a 1D run, 150 s for a 2D 4-UAV run at 200 episodes)
    gate_s = 0.08 * 6 * (QUICK_GATE_EPISODES if quick else 200)

    def rate(row) -> float:  # NETS with a quarter update per env step and 4 envs: ~2x the 1.0-update rate
        if row.overrides.get("td3.hidden") != NETS["td3.hidden"]:
            return 60.0
        return 300.0 if row.overrides.get("td3.updates_per_env_step") == 0.25 else 150.0

    est = (sum(j[3] / rate(j[0]) + gate_s for j in jobs if j[4] != "evaluate") / max(1, parallel)
           + eval_s * len(jobs) / max(1, parallel))
    if not report_only:
        what = "evaluations" if reevaluate else "trainings"
        print(f"{len(jobs)} {what} to run, {parallel} at a time; expected about {est / 60:.0f} min")
    static_rows: dict[str, dict] = {}

    def write_table(final: bool = False) -> list[dict]:
        # rewritten after every finished training, so a partial reproduction still leaves its figures
        table = []
        for row in selected:
            if row.policy is None and row.key not in static_rows:
                static_rows[row.key] = _row_result(row, seeds, out_runs, episodes)
            table.append(static_rows.get(row.key) or _row_result(row, seeds, out_runs, episodes))
        try:  # never fewer filled rows than the file it replaces (unless --overwrite-results)
            check_results(table, results / f"{stem}.csv", overwrite_results)
        except UserInputError as exc:
            if final:
                raise
            print(f"reproduce: results not rewritten yet: {exc}", flush=True)
            return table
        if stem == "beyond_paper":  # its plots and run summaries in results/beyond/
            _write_beyond(table, results, quick, episodes)
            _write_plots(selected, seeds, out_runs, results / "beyond")
            _archive_summaries(out_runs, results / "beyond" / "runs")
        else:
            _write_results(table, results, quick, episodes)
            _write_plots(selected, seeds, out_runs, results)
            _archive_summaries(out_runs, results / "runs")
        return table

    if not report_only and jobs:
        # lazy: looked up when called, so tests that stub ray_runtime.ray_session reach this call
        from ..ray_runtime import ray_session

        uri = absolute_uri(check_tracking_uri(tracking_uri))  # Ray workers may run in another folder
        names = set()
        for row in {j[0].key: j[0] for j in jobs}.values():  # every input checked before Ray starts
            names.add(load_checked_scenario(_scenario_file(row.env), row.setting, row.n_uavs,
                                            row.env_overrides).name)
            if row.eval_env is not None:
                load_checked_scenario(_scenario_file(row.eval_env), row.setting, row.n_uavs, row.env_overrides)
            load_policy_config(_policy_file(row.policy), **row.overrides)
        prepare_store(uri, [f"depoint/{n}" for n in sorted(names)])
        with ray_session(num_cpus=max(parallel, 1), address=address):
            _run_on_ray(jobs, parallel, episodes, uri, on_done=write_table)
    return write_table(final=True)


def _train_and_evaluate(row: dict, seed: int, run: str, steps: int, resume: bool | str, episodes: int,
                        with_baselines: bool, tracking_uri: str) -> str:
    """One (row, seed) job: ``depoint train`` then ``depoint evaluate`` in this process (a Ray task),
    its console output in ``<run>.log`` beside the run folder; ``resume="evaluate"``: no training (the
    gate chosen again only where it predates the per-start gates).  Returns the run folder."""
    import contextlib

    run_path = Path(run)
    run_path.parent.mkdir(parents=True, exist_ok=True)
    with (run_path.parent / f"{run_path.name}.log").open("a") as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log):
        r = Row(**row)
        if resume == "evaluate":
            ensure_gate(run_path, resolve_run(run_path)[0])
        else:
            train_run(_scenario_file(r.env), _policy_file(r.policy), run_path, steps, seed, n_uavs=r.n_uavs,
                      resume=bool(resume), progress=False, policy_overrides=dict(r.overrides),
                      env_overrides=dict(r.env_overrides), tracking_uri=tracking_uri, setting=r.setting)
        evaluate_row_run(r, run_path, episodes, with_baselines)
    return run


def evaluate_row_run(r: Row, run_path: Path, episodes: int, with_baselines: bool) -> None:
    """A row's test evaluations of one trained run: ``eval/`` from the row's start (seed 0 with the
    classical baselines, which do not depend on the training seed), and for a gated random-start row also
    ``eval_formation/`` (every condition paired, starts included, in both protocols)."""
    # lazy: pulls matplotlib (evaluate's plots), only once a row's run is evaluated
    from .evaluate import evaluate_policy

    physics = _scenario_file(r.eval_env) if r.eval_env else None
    baselines = ("static", "follow", "kalman") if with_baselines else ()
    with output_dir(run_path / "eval", "evaluate", overwrite=True) as tmp:
        evaluate_policy(run_path, episodes=episodes, out=tmp, baselines=baselines, physics_from=physics,
                        start=r.start)
    if r.start == "random" and (run_path / GATE_FILE).is_file():
        with output_dir(run_path / FORMATION_EVAL, "evaluate", overwrite=True) as tmp:
            evaluate_policy(run_path, episodes=episodes, out=tmp, baselines=(), physics_from=physics,
                            start="formation")


def _run_on_ray(jobs, parallel: int, episodes: int, tracking_uri: str, on_done=None) -> None:
    """Submit the jobs as Ray tasks, ``parallel`` in flight, calling ``on_done`` after each finishes."""
    import ray

    # one CPU each: the trainings set torch to one thread, and the env runs in the training process
    task = ray.remote(num_cpus=1, max_retries=0)(_train_and_evaluate)
    pending, running = list(jobs), {}
    while pending or running:
        while pending and len(running) < parallel:
            row, s, run, steps, resume = pending.pop(0)
            ref = task.remote(asdict(row), s, str(run), steps, resume, episodes, s == 0, tracking_uri)
            running[ref] = run
            print(f"start {run.name}", flush=True)
        done, _ = ray.wait(list(running), num_returns=1)
        run = running.pop(done[0])
        try:
            ray.get(done[0])
            print(f"done  {run.name}", flush=True)
        except Exception as exc:  # a failed job leaves its log; the others go on
            print(f"FAILED {run.name}: {str(exc).splitlines()[-1] if str(exc) else exc!r} (see {run.name}.log)",
                  flush=True)
        if on_done is not None:
            on_done()
