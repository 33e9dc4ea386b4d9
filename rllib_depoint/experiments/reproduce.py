"""``depoint reproduce``: train and evaluate every Table I row, write docs/results/table1.{md,csv}.

Each (row, seed) is one Ray task (``_train_and_evaluate``: a training, then its evaluation on the test
episodes), at most ``--parallel`` at a time: on one machine they share the local Ray, on a cluster
(``--address``, ``RAY_ADDRESS``, or the whole command submitted as a Ray job) they fan out over its
workers, which need the run folder on shared storage (k8s/ mounts one).  Static rows run the static
baseline in the driver.  The table is rewritten after every finished task; ``--resume`` skips evaluated
seeds and resumes interrupted trainings from their last checkpoint.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..env.config import DEFAULT_SETTING, SETTINGS
from ..errors import UserInputError
from ..resources import resolve
from .reproduce_guard import check_results, check_runs, filled_rows
from .run_folder import GATE_FILE


def _scenario_file(name: str) -> str:
    return str(resolve(name, "scenario"))  # the checkout's env/ or the installed package's copy


def _policy_file(name: str) -> str:
    return str(resolve(name, "policy"))


@dataclass(frozen=True)
class Row:
    key: str
    condition: str
    env: str
    policy: str | None  # None: static sensors
    n_uavs: int
    paper_mean: float
    paper_min: float
    paper_max: float
    steps: int = 25_000  # full budget per seed, sized so all rows x 3 seeds fit ~2.5 h on 2 cores
    quick_steps: int = 6_000
    overrides: dict = field(default_factory=dict)  # policy YAML fields (dotted)
    env_overrides: dict = field(default_factory=dict)  # scenario YAML fields (dotted), over the setting
    #: the row's measurement-system setting; None: the command's --setting (default: the project's)
    setting: str | None = None
    #: evaluate on this scenario's beyond-the-paper physics (its uav, track, motion) instead of the
    #: trained one's (``evaluate_policy(physics_from=...)``); None: the trained scenario
    eval_env: str | None = None
    #: where the policy's UAVs start in the evaluation (``evaluate_policy(start=...)``): random (the paper's)
    #: or formation (where the classical controllers start)
    start: str = "random"


#: This project's setting for the Table I rows (docs/results/README.md says why): actions place each UAV
#: relative to the Kalman tracker's prediction, and the policy's GRU refines the tracker's estimate.  The
#: paper's own setting (step actions, GRU on raw powers) is kept for the Fig. 4 ablation rows.
PROJECT_SETTING = SETTINGS["project"]
PAPER_SETTING = SETTINGS["paper"]


#: The Table I rows' networks and budgets (tune/network.yaml, docs/results/sweeps.md): every network the
#: sweep tried measured the 1D dish within 0.0237-0.0247 deg on its validation episodes (the GRU refines a
#: Kalman tracker that is near the floor already), and 64-64 with a 32-unit GRU costs 6.3 s of CPU per 1000
#: env steps against 16.2 s for Fujimoto's 256-256 (benchmarks/bench_net_sizes.py): the reproduction trains
#: the small nets, 12k env steps in 1D and 15k in 2D (the sweep's trials reached their validation level
#: within 8k-20k), so that all rows x 3 seeds fit about an hour on 2 cores
NETS = {"td3.hidden": [64, 64], "estimator.hidden": 32}
STEPS_1D, STEPS_2D = 12_000, 15_000
#: Fig. 4 (the paper's setting, where the policy must learn to track and the GRU to measure from raw powers)
#: keeps round 1's budget and Fujimoto's nets: the sweep that found the small nets as accurate ran in the
#: project's setting only, and round 4 trained Fig. 4 with them for 30k steps: the GRU did not learn
#: (0.29 deg over 3 seeds against round 1's 0.047 deg; docs/results/README.md)
STEPS_FIG4 = 40_000
#: ``--quick``: validation episodes per candidate of the actor gate (the policy YAMLs' 200 otherwise)
QUICK_GATE_EPISODES = 20


def _t1(key, condition, env, policy, n_uavs, paper_mean, paper_min, paper_max, steps=STEPS_2D, overrides=None,
        **kw) -> Row:
    return Row(key, condition, env, policy, n_uavs, paper_mean, paper_min, paper_max, steps,
               overrides={**NETS, **(overrides or {})} if policy else {}, **kw)


TABLE1 = [
    _t1("1d_uav_parabolic", "1D UAVs, Parabolic", "parabolic_1d", "centralized", 2, 0.039, 0.036, 0.124, STEPS_1D),
    _t1("1d_static_parabolic", "1D Static Parabolic", "parabolic_1d", None, 2, 0.054, 0.0459, 0.059),
    _t1("1d_uav_ula", "1D UAVs ULA", "ula_1d", "centralized", 2, 0.060, 0.029, 0.164, STEPS_1D),
    _t1("1d_static_ula", "1D Static ULA", "ula_1d", None, 2, 0.108, 0.048, 0.426),
    _t1("2d_2uav_rate", "2D 2UAVs (Δθ)", "parabolic_2d", "centralized", 2, 0.373, 0.204, 0.684),
    # the same row with a calibrated reference level (estimator.gain_offset): with an unknown level, 2 powers
    # cannot fix a 2D de-pointing in one step (3 unknowns), a calibrated level makes the step determined
    _t1("2d_2uav_rate_cal", "2D 2UAVs (Δθ), calibrated level", "parabolic_2d", "centralized", 2, 0.373, 0.204,
        0.684, env_overrides={"estimator.gain_offset": "calibrated"}),
    _t1("2d_3uav_rate", "2D 3UAVs (Δθ)", "parabolic_2d", "centralized", 3, 0.057, 0.047, 0.377),
    _t1("2d_3uav_norate", "2D 3UAVs (no Δθ)", "parabolic_2d", "centralized", 3, 0.069, 0.049, 0.176,
        overrides={"estimator.use_rate": False}),
    _t1("2d_4uav_rate", "2D 4UAVs (Δθ)", "parabolic_2d", "centralized", 4, 0.588, 0.468, 0.737),
    _t1("2d_3uav_dec", "2D 3UAVs Dec* (Δθ)", "parabolic_2d", "ctde_joint", 3, 0.105, 0.092, 0.213),
    _t1("2d_4uav_dec", "2D 4UAVs Dec* (Δθ)", "parabolic_2d", "ctde_joint", 4, 0.071, 0.065, 0.149),
    _t1("2d_4uav_dec_local", "2D 4UAVs Dec* (Δθ, ŝi)", "parabolic_2d", "ctde_local", 4, 0.060, 0.049, 0.115),
    # Fig. 4's ablation (not a Table I row in the paper), in the paper's own setting: the 1D dish with
    # and without the GRU estimator
    Row("1d_uav_parabolic_paper", "1D UAVs, Parabolic, paper setting (Fig. 4)", "parabolic_1d", "centralized",
        2, 0.039, 0.036, 0.124, STEPS_FIG4, setting="paper"),
    Row("1d_uav_parabolic_nogru", "1D UAVs, Parabolic, paper setting, no GRU (Fig. 4)", "parabolic_1d",
        "centralized", 2, float("nan"), float("nan"), float("nan"), STEPS_FIG4, overrides={"estimator.kind": "none"},
        setting="paper"),
]
ROWS = {r.key: r for r in TABLE1}

#: The second table (issue 10, docs/results/beyond_paper.md): the scenarios beyond the paper, each trained
#: in the project setting and evaluated beside static sensors, the follow and Kalman controllers (flying
#: under the same UAV limits) and the CRB; plus the Table I 1D dish policy, trained on the paper's perfect
#: control, evaluated with real UAVs.  No paper figures: the paper leaves these cases as future work.
_NAN = float("nan")
BEYOND = [
    Row("leo_550_dish", "LEO 550 km zenith pass, 2D dish, 3 UAVs at 200 m", "leo_550_dish", "centralized", 3,
        _NAN, _NAN, _NAN, 15_000),
    Row("esa_scan_2d", "ESA 24x24 scanned -50..+50 deg, 3 UAVs at 50 m", "esa_scan_2d", "centralized", 3,
        _NAN, _NAN, _NAN, 15_000),
    Row("real_uav_1d", "Real UAVs (limits, RTK, gusts, 1 m), 1D dish, retrained", "real_uav_1d", "centralized", 2,
        _NAN, _NAN, _NAN, 15_000),
    Row("real_uav_1d_perfect", "Real UAVs, 1D dish: policy trained on perfect control", "parabolic_1d",
        "centralized", 2, _NAN, _NAN, _NAN, 15_000, eval_env="real_uav_1d"),
    Row("ship_2d", "Ship, sea state 5, 2D dish, 3 UAVs", "ship_2d", "centralized", 3, _NAN, _NAN, _NAN, 15_000),
    Row("land_1d", "Land vehicle (turns, bumps), 1D dish", "land_1d", "centralized", 2, _NAN, _NAN, _NAN, 15_000),
]
#: every condition of the beyond table starts in the CRB formation around the commanded direction: a real test
#: forms up before the pass, and speed-limited UAVs on a moving track take much of an episode to acquire
#: from the paper's random starts (the policies still train from them)
BEYOND = [replace(r, start="formation") for r in BEYOND]
BEYOND_ROWS = {r.key: r for r in BEYOND}
#: --table: the row list, and the file stem its table is written to
TABLES = {"table1": (ROWS, "table1"), "beyond": (BEYOND_ROWS, "beyond_paper")}


def reproduce(rows: list[str] | None, seeds: int, quick: bool, out_runs: Path, results: Path, parallel: int,
              episodes: int, resume: bool, steps: int | None = None, report_only: bool = False,
              address: str | None = None, tracking_uri: str | None = None,
              setting: str | None = DEFAULT_SETTING, table: str = "table1", reevaluate: bool = False,
              overwrite_results: bool = False) -> list[dict]:
    """``setting``: the measurement-system setting of every row that does not fix its own (the Fig. 4
    rows run the paper's); None or ``none``: the scenario YAMLs as written.  ``table``: ``table1`` (the
    paper's Table I) or ``beyond`` (the scenarios beyond the paper, docs/results/beyond_paper.md).
    ``reevaluate``: train nothing; every finished training's actor gate is chosen again where its file
    predates the per-start gates, and its test evaluations are run again (e.g. after an evaluation change).
    ``overwrite_results``: write the table even where it has fewer filled rows than the results file it
    replaces (reproduce_guard.py; otherwise refused, nothing written)."""
    from ..env.config import setting_name

    if table not in TABLES:
        raise UserInputError(f"--table {table!r}: allowed {', '.join(TABLES)}")
    all_rows, stem = TABLES[table]
    unknown = [k for k in (rows or []) if k not in all_rows]
    if unknown:
        raise UserInputError(f"--rows: unknown row(s) {unknown}; allowed: {', '.join(all_rows)}")
    setting = setting or "none"
    selected = [replace(all_rows[k], setting=all_rows[k].setting or setting) for k in (rows or all_rows)]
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
            run = out_runs / f"{row.key}_s{s}"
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

    def rate(row) -> float:
        return 150.0 if row.overrides.get("td3.hidden") == NETS["td3.hidden"] else 60.0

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
        from ..config_cli import load_checked_scenario
        from ..policies import load_policy_config
        from ..ray_runtime import ray_session
        from ..tracking import check_tracking_uri
        from ..tracking.mlflow_tracking import absolute_uri, prepare_store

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

    from .train import train_run

    run_path = Path(run)
    run_path.parent.mkdir(parents=True, exist_ok=True)
    with (run_path.parent / f"{run_path.name}.log").open("a") as log, contextlib.redirect_stdout(log), \
            contextlib.redirect_stderr(log):
        r = Row(**row)
        if resume == "evaluate":
            from .residual_gate import ensure_gate
            from .run_folder import resolve_run

            ensure_gate(run_path, resolve_run(run_path)[0])
        else:
            train_run(_scenario_file(r.env), _policy_file(r.policy), run_path, steps, seed, n_uavs=r.n_uavs,
                      resume=bool(resume), progress=False, policy_overrides=dict(r.overrides),
                      env_overrides=dict(r.env_overrides), tracking_uri=tracking_uri, setting=r.setting)
        evaluate_row_run(r, run_path, episodes, with_baselines)
    return run


#: the second evaluation of a random-start row: the policy (and its zero residual) from the classical
#: controllers' formation start, with the run's formation-start gate; the Kalman controller starts there
#: in ``eval/`` already, on the same test episodes
FORMATION_EVAL = "eval_formation"


def evaluate_row_run(r: Row, run_path: Path, episodes: int, with_baselines: bool) -> None:
    """A row's test evaluations of one trained run: ``eval/`` from the row's start (seed 0 with the
    classical baselines, which do not depend on the training seed), and for a gated random-start row also
    ``eval_formation/`` (every condition paired, starts included, in both protocols)."""
    from ..outputs import output_dir
    from .evaluate import evaluate_policy
    from .run_folder import GATE_FILE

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


#: the table's columns (table1.csv); RMSE in degrees; ``*_std`` the sample std across seeds, ``*_ci95`` the
#: half-width of the 95% interval of the mean over seeds
TABLE_COLUMNS = ["row", "condition", "paper_mean", "paper_min_max", "seeds",
                 "ours_mean", "ours_std", "ours_ci95", "ours_min", "ours_max",
                 "gru_mean", "gru_std", "gru_ci95", "policy_kalman_mean", "policy_kalman_std",
                 "kalman", "follow", "follow_kalman", "static", "static_kalman", "formation", "crb", "floor",
                 "gru_vs_kalman", "formation_kalman", "gru_vs_same_start", "residual_scales",
                 # the formation-start protocol (eval_formation/): the policy from where the Kalman controller starts
                 "gru_formation_start", "gru_formation_start_std", "policy_kalman_formation_start",
                 "gru_vs_kalman_formation_start", "residual_scales_formation_start"]


def _row_result(row: Row, seeds: int, out_runs: Path, episodes: int) -> dict:
    res = {k: float("nan") for k in TABLE_COLUMNS}
    res.update(row=row.key, condition=row.condition, paper_mean=row.paper_mean,
               paper_min_max=f"{row.paper_min} / {row.paper_max}", seeds=0)
    if row.policy is None:
        from ..env import BatchedDepointEnv, load_scenario
        from ..env.config import with_step_actions
        from ..evaluation import seeds as seed_ranges
        from ..evaluation.compare import compare, limits
        from ..evaluation.conditions import classical_conditions

        cfg = with_step_actions(load_scenario(_scenario_file(row.env), setting=row.setting, n_uavs=row.n_uavs,
                                              **row.env_overrides))
        env = BatchedDepointEnv(cfg, num_envs=min(100, episodes))
        rows, _, _ = compare(classical_conditions(env, ("static",)), episodes, seed_ranges.TEST.start)
        by = {r["controller"]: r for r in rows}
        st = by["static"]
        res.update(ours_mean=st["mean_rmse_deg"], ours_min=st["min_rmse_deg"], ours_max=st["max_rmse_deg"],
                   static=st["mean_rmse_deg"], static_kalman=by["static_kalman"]["mean_rmse_deg"],
                   crb=st["crb_rmse_deg"], floor=limits(env)["kalman_floor_deg"])
        return res
    per_seed, floors, scales, formation_seeds, formation_scales = [], [], [], [], []
    for s in range(seeds):
        f = out_runs / f"{row.key}_s{s}" / "eval" / "summary.json"
        if f.is_file():
            per_seed.append({r["controller"]: r for r in json.loads(f.read_text())})
            gate = f.parent.parent / GATE_FILE
            record = json.loads(gate.read_text()) if gate.is_file() else None
            scales.append(_gate_scale(record, row.start))
            ff = f.parent.parent / FORMATION_EVAL / "summary.json"
            if ff.is_file():
                formation_seeds.append({r["controller"]: r for r in json.loads(ff.read_text())})
                formation_scales.append(_gate_scale(record, "formation"))
            lim = f.with_name("limits.json")
            if lim.is_file():
                floors.append(json.loads(lim.read_text())["kalman_floor_deg"])
    if not per_seed:
        return res

    def col(key: str) -> np.ndarray:
        return np.array([p[key]["mean_rmse_deg"] for p in per_seed if key in p])

    means, gru, pk = col("policy"), col("policy_gru"), col("policy_kalman")
    res.update(ours_mean=float(means.mean()), ours_std=seed_std(means), ours_ci95=ci95_halfwidth(means),
               ours_min=float(min(p["policy"]["min_rmse_deg"] for p in per_seed)),
               ours_max=float(max(p["policy"]["max_rmse_deg"] for p in per_seed)),
               gru_mean=_mean(gru), gru_std=seed_std(gru), gru_ci95=ci95_halfwidth(gru),
               policy_kalman_mean=_mean(pk), policy_kalman_std=seed_std(pk),
               kalman=_baseline(per_seed, "kalman_filtered"), follow=_baseline(per_seed, "follow"),
               follow_kalman=_baseline(per_seed, "follow_kalman"), static=_baseline(per_seed, "static"),
               static_kalman=_baseline(per_seed, "static_kalman"), formation=_baseline(per_seed, "formation"),
               crb=float(np.mean([p["policy"]["crb_rmse_deg"] for p in per_seed])),
               floor=_mean(np.array(floors)), seeds=len(per_seed),
               # the actor gate's choice per seed (residual_gate.py; – where none applies or was chosen)
               residual_scales="/".join(scales) if any(x != "–" for x in scales) else "–")
    # the learned measurement against the strongest classical one on the same episodes (< 1: it wins)
    best_classical = np.nanmin([res["kalman"], res["policy_kalman_mean"]])
    res["gru_vs_kalman"] = res["gru_mean"] / best_classical if best_classical == best_classical else float("nan")
    # ... and against the classical measurement from the policy's own (random) starts: the Kalman
    # controller's formation flown as the zero residual from those starts, scored by the Kalman filter (the
    # Kalman controller itself starts in formation on the nominal direction, which a random start is not)
    res["formation_kalman"] = _baseline(per_seed, "formation_kalman")
    same = np.nanmin([res["formation_kalman"], res["policy_kalman_mean"]])
    res["gru_vs_same_start"] = res["gru_mean"] / same if same == same else float("nan")
    if formation_seeds:  # both protocols paired in everything, the starts included
        def fcol(key: str) -> np.ndarray:
            return np.array([p[key]["mean_rmse_deg"] for p in formation_seeds if key in p])

        gf = fcol("policy_gru") if "policy_gru" in formation_seeds[0] else fcol("policy_kalman")
        res.update(gru_formation_start=_mean(gf), gru_formation_start_std=seed_std(gf),
                   policy_kalman_formation_start=_mean(fcol("policy_kalman")),
                   residual_scales_formation_start="/".join(formation_scales))
        best_f = np.nanmin([res["kalman"], res["policy_kalman_formation_start"]])
        res["gru_vs_kalman_formation_start"] = res["gru_formation_start"] / best_f if best_f == best_f else float("nan")
    return res


def _gate_scale(record: dict | None, start: str) -> str:
    """The gate's choice for a start protocol as the table prints it: the residual scale, and K where the
    tracker's estimate was kept as the measurement (G: the GRU's); – where none was chosen."""
    if record is None:
        return "–"
    chosen = record.get("by_start", {}).get(start, record)
    return f"{chosen['scale']:g}" + {"kalman": "K", "gru": "G"}.get(chosen.get("measurement"), "")


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if np.size(values) else float("nan")


def seed_std(values: np.ndarray) -> float:
    """Sample standard deviation across seeds (ddof=1: with 3 seeds ddof=0 understates it by ~18%)."""
    values = np.asarray(values, float)
    return float(values.std(ddof=1)) if values.size > 1 else float("nan")


def ci95_halfwidth(values: np.ndarray) -> float:
    """Half-width of the 95% confidence interval of the mean over seeds (Student t, n - 1 dof)."""
    from scipy import stats

    values = np.asarray(values, float)
    if values.size < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / np.sqrt(values.size))


def _archive_summaries(out_runs: Path, archive: Path) -> None:
    """Keep each evaluated run's small files (config, metrics, evaluation summary) beside the table:
    run folders with checkpoints and replay buffers are too large to commit."""
    import shutil

    for summary in out_runs.glob("*/eval/summary.json"):
        run = summary.parent.parent
        dest = archive / run.name
        dest.mkdir(parents=True, exist_ok=True)
        for src in (run / "config.json", run / "metrics.csv", summary, run / "eval" / "summary.md", run / GATE_FILE):
            if src.is_file():
                shutil.copyfile(src, dest / src.name)
        for name in ("summary.json", "summary.md"):  # the formation-start protocol's evaluation
            src = run / FORMATION_EVAL / name
            if src.is_file():
                shutil.copyfile(src, dest / f"formation_start_{name}")


def _write_plots(rows: list[Row], seeds: int, out_runs: Path, results: Path) -> None:
    """Learning curves per row (all seeds; the 1D dish with and without the GRU together, as Fig. 4) and
    the 2D formations (Fig. 5) of seed 0's evaluation."""
    import shutil

    from .plots import plot_learning_curves
    from .train import read_metrics

    def runs_of(key: str) -> list[list[dict]]:
        out = [read_metrics(out_runs / f"{key}_s{s}" / "metrics.csv") for s in range(seeds)]
        return [r for r in out if r]

    curves = {r.key: runs_of(r.key) for r in rows if r.policy is not None}
    for row in rows:
        if curves.get(row.key):
            results.mkdir(parents=True, exist_ok=True)
            refs = out_runs / f"{row.key}_s0" / "references.json"
            plot_learning_curves({row.condition: curves[row.key]}, results / f"curve_{row.key}.png", title=row.condition,
                                 references=json.loads(refs.read_text()) if refs.is_file() else None)
        for name in ("formation", "formation_moving"):  # (the moving beam: scenarios with a track)
            formation = out_runs / f"{row.key}_s0" / "eval" / f"{name}.png"
            if formation.is_file():
                results.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(formation, results / f"{name}_{row.key}.png")
    fig4 = {ROWS[k].condition: curves[k] for k in ("1d_uav_parabolic_paper", "1d_uav_parabolic_nogru")
            if curves.get(k) and k in {r.key for r in rows}}
    if fig4:
        plot_learning_curves(fig4, results / "fig4_1d_gru_vs_nogru.png", title="1D parabolic: with and without GRU")


def _num(x) -> str:
    return "–" if x is None or x != x else f"{x:.4f}"


def _pm(mean, std, ci=float("nan")) -> str:
    if mean is None or mean != mean:
        return "–"
    if std != std:  # one seed: no spread to report
        return f"{mean:.4f}"
    return f"{mean:.4f} ± {std:.4f}" + ("" if ci != ci else f" [±{ci:.4f}]")


def _baseline(per_seed: list[dict], name: str) -> float:
    vals = [p[name]["mean_rmse_deg"] for p in per_seed if name in p]
    return float(np.mean(vals)) if vals else float("nan")


def _write_results(table: list[dict], results: Path, quick: bool, episodes: int) -> None:
    import csv

    results.mkdir(parents=True, exist_ok=True)
    with (results / "table1.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TABLE_COLUMNS, restval=float("nan"), extrasaction="ignore")
        w.writeheader()
        w.writerows(table)
    lines = [f"# Table I reproduction{' (quick budget)' if quick else ''}", "",
             "Command: `depoint reproduce" + (" --quick" if quick else "") + f" --episodes {episodes}`; "
             "plots beside this file: `curve_<row>.png` (learning curves, all seeds), `formation_<row>.png` "
             "(2D), `fig4_1d_gru_vs_nogru.png`.", "",
             "Setting: the Table I rows use this project's setting (offset actions on the CRB formation around "
             "the Kalman tracker's prediction, the GRU a gated residual on the Kalman estimate; "
             "docs/results/README.md), the Fig. 4 rows the paper's.", "",
             f"RMSE in degrees over {episodes} test episodes per seed (episode seeds 10,000,000 on, the same "
             "de-pointing and noise draws for every column; steps >= 50). 'ours' columns: the mean over "
             "training seeds of each seed's average RMSE ± the sample std across seeds [± the half-width of "
             "the 95% interval of the mean, Student t]. match: the per-step pattern match with the policy's "
             "formation (paper IV-A; what the paper's figures most plausibly are); GRU: the policy's GRU "
             "measurement (paper Fig. 3); Kalman on match: a Kalman filter (exact motion model, CRB "
             "variance) on the policy's matches. Kalman controller: the CRB formation on the filter's "
             "prediction, scored by its filter: the strongest classical measurement. follow: the classical "
             "formation-following baseline (its match; + Kalman: filtered). CRB: one step's bound at the "
             "policy's positions; floor: the Riccati floor of a tracker fed one-step-CRB matches.", "",
             "Two start protocols, each paired in everything (the de-pointing, the noise and the UAV starts): "
             "**random starts** (the paper's: every UAV starts at random in the test area; the 'ours' columns) "
             "and **formation starts** (every UAV starts in the CRB formation on the nominal direction). Kalman "
             "controller, random starts: its formation flown from the policy's random starts (the policy's "
             "action space with a zero residual), scored by the filter; formation start: where it starts by "
             "design. GRU / classical: the GRU's RMSE over the better classical measurement of the same "
             "protocol (the Kalman filter on the policy's matches, the Kalman controller); < 1: the learned "
             "measurement wins. gate: what the gate chose on validation episodes per seed and protocol "
             "(docs/algorithm.md): the scale of the actor's residual formation (0: the Kalman controller's "
             "formation; 1: the actor as trained) and the measurement (G: the GRU; K: the Kalman tracker's "
             "estimate the GRU refines, kept where the GRU did not measure validation episodes better by more "
             "than their standard error); the GRU column is that gated measurement.", "",
             "| condition | paper avg | ours: match | ours: GRU | ours: Kalman on match | Kalman controller, "
             "random starts / formation start | follow / + Kalman | static | CRB (1 step) | floor | "
             "GRU / classical | gate | formation starts: GRU | GRU / classical | gate | seeds |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        paper = "–" if r["paper_mean"] != r["paper_mean"] else f"{r['paper_mean']:.3f}"
        scales = {k: r.get(k) if isinstance(r.get(k), str) else "–"
                  for k in ("residual_scales", "residual_scales_formation_start")}
        lines.append(
            f"| {r['condition']} | {paper} | {_pm(r['ours_mean'], r['ours_std'], r['ours_ci95'])} | "
            f"{_pm(r['gru_mean'], r['gru_std'], r['gru_ci95'])} | {_pm(r['policy_kalman_mean'], r['policy_kalman_std'])} | "
            f"{_num(r['formation_kalman'])} / {_num(r['kalman'])} | {_num(r['follow'])} / {_num(r['follow_kalman'])} | "
            f"{_num(r['static'])} | {_num(r['crb'])} | {_num(r['floor'])} | "
            f"{_ratio(r.get('gru_vs_same_start', float('nan')))} | {scales['residual_scales']} | "
            f"{_pm(r['gru_formation_start'], r['gru_formation_start_std'])} | "
            f"{_ratio(r['gru_vs_kalman_formation_start'])} | {scales['residual_scales_formation_start']} | "
            f"{r['seeds']} |")
    (results / "table1.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _ratio(x) -> str:
    return "–" if x is None or x != x else f"{x:.3f}"


#: where beyond_paper.md's generated table ends and its hand-written analysis begins (kept on rewrite)
ANALYSIS_MARKER = "<!-- analysis: everything below is kept when depoint reproduce --table beyond rewrites the table -->"


def _write_beyond(table: list[dict], results: Path, quick: bool, episodes: int) -> None:
    """docs/results/beyond_paper.{md,csv}: the issue-10 scenarios, the same columns as Table I without the
    paper's; the analysis below ``ANALYSIS_MARKER`` in an existing file is kept."""
    import csv

    results.mkdir(parents=True, exist_ok=True)
    with (results / "beyond_paper.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[c for c in TABLE_COLUMNS if not c.startswith("paper")],
                           restval=float("nan"), extrasaction="ignore")
        w.writeheader()
        w.writerows(table)
    md = results / "beyond_paper.md"
    kept = ""
    if md.is_file() and ANALYSIS_MARKER in md.read_text():
        kept = md.read_text().split(ANALYSIS_MARKER, 1)[1]
    lines = [f"# Beyond the paper: LEO passes, a scanned ESA, real UAVs, vehicle motion{' (quick)' if quick else ''}",
             "", "Command: `depoint reproduce --table beyond" + (" --quick" if quick else "")
             + f" --episodes {episodes}`; plots in `beyond/`: `curve_<row>.png` (learning curves, all seeds), "
             "`formation_<row>.png` (2D, in the beam's frame), `formation_moving_<row>.png` (scenarios with a "
             "track: the formation against the moving beam).", "",
             f"RMSE in degrees over {episodes} test episodes per seed (episode seeds 10,000,000 on: the same "
             "de-pointing and noise draws for every column; steps >= 50), this project's setting. Every "
             "condition starts in the CRB formation around the commanded direction (the policies train from "
             "the paper's random starts). policy "
             "columns: mean over training seeds ± the sample std across seeds [± 95% interval]. match: the "
             "per-step pattern match with the policy's formation; GRU: the policy's GRU measurement; Kalman on "
             "match: the Kalman tracker on the policy's matches. Kalman controller: the CRB formation on the "
             "tracker's prediction, scored by its filter. follow: the CRB formation on the alpha-beta-filtered "
             "match (+ Kalman: its matches filtered). static: the CRB formation held on the commanded "
             "direction. Every classical controller flies under the scenario's UAV limits and the track. "
             "zero residual: the policy's own action space with zero actions. CRB: one step's bound at the "
             "policy's positions; floor: the Riccati floor of the tracker's model. GRU / classical: the GRU "
             "over the better Kalman column (< 1: the learned measurement wins).", "",
             "| condition | policy: match | policy: GRU | policy: Kalman on match | Kalman controller | "
             "follow / + Kalman | static / + Kalman | zero residual | CRB (1 step) | floor | GRU / classical | "
             "seeds |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        lines.append(
            f"| {r['condition']} | {_pm(r['ours_mean'], r['ours_std'], r['ours_ci95'])} | "
            f"{_pm(r['gru_mean'], r['gru_std'], r['gru_ci95'])} | {_pm(r['policy_kalman_mean'], r['policy_kalman_std'])} | "
            f"{_num(r['kalman'])} | {_num(r['follow'])} / {_num(r['follow_kalman'])} | "
            f"{_num(r['static'])} / {_num(r['static_kalman'])} | {_num(r['formation'])} | {_num(r['crb'])} | "
            f"{_num(r['floor'])} | {_ratio(r['gru_vs_kalman'])} | {r['seeds']} |")
    text = "\n".join(lines) + "\n\n" + ANALYSIS_MARKER + (kept if kept else "\n")
    md.write_text(text)
    print("\n".join(lines))
