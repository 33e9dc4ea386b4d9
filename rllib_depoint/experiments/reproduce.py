"""``depoint reproduce``: train and evaluate every Table I row, write docs/results/table1.{md,csv}.

Each trained row runs ``depoint train`` once per seed (as subprocesses, ``--parallel`` at a time, one
torch thread each) and ``depoint evaluate`` on the same test episodes; static rows run the static
baseline.  Finished pieces are kept: ``--resume`` skips evaluated seeds and resumes interrupted trainings.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..env.config import SETTINGS
from ..errors import UserInputError

ROOT = Path(__file__).resolve().parents[2]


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
    env_overrides: dict = field(default_factory=lambda: dict(PROJECT_SETTING))  # scenario YAML fields


#: This project's setting for the Table I rows (docs/results/README.md says why): actions place each UAV
#: relative to the latest measured de-pointing, and the policy's GRU reads that measurement.  The paper's
#: own setting (step actions, GRU on raw powers) is kept for the Fig. 4 ablation rows (``PAPER_SETTING``).
PROJECT_SETTING = SETTINGS["project"]
PAPER_SETTING = SETTINGS["paper"]


TABLE1 = [
    Row("1d_uav_parabolic", "1D UAVs, Parabolic", "parabolic_1d", "centralized", 2, 0.039, 0.036, 0.124, 20_000),
    Row("1d_static_parabolic", "1D Static Parabolic", "parabolic_1d", None, 2, 0.054, 0.0459, 0.059),
    Row("1d_uav_ula", "1D UAVs ULA", "ula_1d", "centralized", 2, 0.060, 0.029, 0.164, 20_000),
    Row("1d_static_ula", "1D Static ULA", "ula_1d", None, 2, 0.108, 0.048, 0.426),
    Row("2d_2uav_rate", "2D 2UAVs (Δθ)", "parabolic_2d", "centralized", 2, 0.373, 0.204, 0.684),
    # the same row with a calibrated reference level (estimator.gain_offset): with an unknown level, 2 powers
    # cannot fix a 2D de-pointing in one step (3 unknowns), a calibrated level makes the step determined
    Row("2d_2uav_rate_cal", "2D 2UAVs (Δθ), calibrated level", "parabolic_2d", "centralized", 2, 0.373, 0.204,
        0.684, env_overrides={**PROJECT_SETTING, "estimator.gain_offset": "calibrated"}),
    Row("2d_3uav_rate", "2D 3UAVs (Δθ)", "parabolic_2d", "centralized", 3, 0.057, 0.047, 0.377),
    Row("2d_3uav_norate", "2D 3UAVs (no Δθ)", "parabolic_2d", "centralized", 3, 0.069, 0.049, 0.176,
        overrides={"estimator.use_rate": False}),
    Row("2d_4uav_rate", "2D 4UAVs (Δθ)", "parabolic_2d", "centralized", 4, 0.588, 0.468, 0.737),
    Row("2d_3uav_dec", "2D 3UAVs Dec* (Δθ)", "parabolic_2d", "ctde_joint", 3, 0.105, 0.092, 0.213),
    Row("2d_4uav_dec", "2D 4UAVs Dec* (Δθ)", "parabolic_2d", "ctde_joint", 4, 0.071, 0.065, 0.149),
    Row("2d_4uav_dec_local", "2D 4UAVs Dec* (Δθ, ŝi)", "parabolic_2d", "ctde_local", 4, 0.060, 0.049, 0.115),
    # Fig. 4's ablation (not a Table I row in the paper), in the paper's own setting: the 1D dish with
    # and without the GRU estimator
    Row("1d_uav_parabolic_paper", "1D UAVs, Parabolic, paper setting (Fig. 4)", "parabolic_1d", "centralized",
        2, 0.039, 0.036, 0.124, 40_000, env_overrides=PAPER_SETTING),
    Row("1d_uav_parabolic_nogru", "1D UAVs, Parabolic, paper setting, no GRU (Fig. 4)", "parabolic_1d",
        "centralized", 2, float("nan"), float("nan"), float("nan"), 40_000, overrides={"estimator.kind": "none"},
        env_overrides=PAPER_SETTING),
]
ROWS = {r.key: r for r in TABLE1}


def _train_cmd(row: Row, seed: int, run: Path, steps: int, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "rllib_depoint.cli", "train", "--no-progress", "--seed", str(seed),
           "--steps", str(steps), "--out", str(run)]
    if resume:
        return cmd + ["--resume"]
    cmd += ["--env", str(ROOT / "env" / f"{row.env}.yaml"), "--policy", str(ROOT / "policies" / f"{row.policy}.yaml"),
            "--n-uavs", str(row.n_uavs)]
    for k, v in row.overrides.items():
        cmd += ["--set", f"{k}={json.dumps(v)}"]
    for k, v in row.env_overrides.items():
        cmd += ["--env-set", f"{k}={json.dumps(v)}"]
    return cmd


def reproduce(rows: list[str] | None, seeds: int, quick: bool, out_runs: Path, results: Path, parallel: int,
              episodes: int, resume: bool, steps: int | None = None, report_only: bool = False) -> list[dict]:
    unknown = [k for k in (rows or []) if k not in ROWS]
    if unknown:
        raise UserInputError(f"--rows: unknown row(s) {unknown}; allowed: {', '.join(ROWS)}")
    selected = [ROWS[k] for k in rows] if rows else TABLE1
    out_runs = out_runs.resolve()
    out_runs.mkdir(parents=True, exist_ok=True)
    jobs = []
    for row in selected:
        if row.policy is None:
            continue
        row_steps = steps or (row.quick_steps if quick else row.steps)
        for s in range(seeds):
            run = out_runs / f"{row.key}_s{s}"
            if (run / "eval" / "summary.json").is_file():
                continue
            done = (run / "checkpoints" / "latest").exists()
            jobs.append((row, s, run, row_steps, done and resume))
    # measured (2026-12-13, 2 cores, two trainings at a time): 57-80 env steps/s per training process
    # (2D-1D), plus 15-340 s of evaluation per seed at 200 test episodes (seed 0 adds the baselines);
    # round 3 announced 117 min at 45 s per evaluation and took ~138 min
    eval_s = 0.6 * episodes
    est = sum(j[3] for j in jobs) / 60.0 / max(1, parallel) + eval_s * len(jobs) / max(1, parallel)
    if not report_only:
        print(f"{len(jobs)} trainings to run, {parallel} at a time; expected about {est / 60:.0f} min")
    static_rows: dict[str, dict] = {}

    def write_table() -> list[dict]:
        # rewritten after every finished training, so a partial reproduction still leaves its figures
        table = []
        for row in selected:
            if row.policy is None and row.key not in static_rows:
                static_rows[row.key] = _row_result(row, seeds, out_runs, episodes)
            table.append(static_rows.get(row.key) or _row_result(row, seeds, out_runs, episodes))
        _write_results(table, results, quick, episodes)
        _write_plots(selected, seeds, out_runs, results)
        _archive_summaries(out_runs, results / "runs")
        return table

    if not report_only:
        _run_parallel(jobs, parallel, episodes, on_done=write_table)
    return write_table()


def _run_parallel(jobs, parallel: int, episodes: int, on_done=None) -> None:
    running: list[tuple[subprocess.Popen, tuple]] = []
    pending = list(jobs)
    while pending or running:
        while pending and len(running) < parallel:
            row, s, run, steps, resume = pending.pop(0)
            run.mkdir(parents=True, exist_ok=True)
            log = (run.parent / f"{run.name}.log").open("a")
            cmd = _train_cmd(row, s, run, steps, resume)
            cmd_eval = [sys.executable, "-m", "rllib_depoint.cli", "evaluate", str(run), "--episodes", str(episodes)]
            if s > 0:  # baselines do not depend on the training seed: evaluate them once per row
                cmd_eval += ["--baselines"]
            shell = " ".join(map(_quote, cmd)) + " && " + " ".join(map(_quote, cmd_eval))
            print(f"start {run.name}", flush=True)
            running.append((subprocess.Popen(shell, shell=True, stdout=log, stderr=subprocess.STDOUT), (row, s, run)))
        time.sleep(2)
        for proc, meta in list(running):
            if proc.poll() is not None:
                running.remove((proc, meta))
                print(f"done  {meta[2].name} (exit {proc.returncode})", flush=True)
                if on_done is not None:
                    on_done()


def _quote(x: str) -> str:
    import shlex

    return shlex.quote(x)


def _row_result(row: Row, seeds: int, out_runs: Path, episodes: int) -> dict:
    res = {"row": row.key, "condition": row.condition, "paper_mean": row.paper_mean,
           "paper_min_max": f"{row.paper_min} / {row.paper_max}"}
    if row.policy is None:
        from ..env import BatchedDepointEnv, load_scenario
        from ..env.config import with_step_actions
        from ..evaluation.controllers import StaticController
        from ..evaluation.rollout import run_episodes

        cfg = with_step_actions(load_scenario(ROOT / "env" / f"{row.env}.yaml", n_uavs=row.n_uavs))
        env = BatchedDepointEnv(cfg, num_envs=min(100, episodes))
        st = run_episodes(env, StaticController(env), episodes).row()
        res.update(ours_mean=st["mean_rmse_deg"], ours_std=float("nan"), ours_min=st["min_rmse_deg"],
                   ours_max=st["max_rmse_deg"], static=st["mean_rmse_deg"], follow=float("nan"),
                   crb=st["crb_rmse_deg"], gru_mean=float("nan"), gru_std=float("nan"), seeds=0)
        return res
    per_seed = []
    for s in range(seeds):
        f = out_runs / f"{row.key}_s{s}" / "eval" / "summary.json"
        if f.is_file():
            per_seed.append({r["controller"]: r for r in json.loads(f.read_text())})
    if not per_seed:
        res.update(ours_mean=float("nan"), ours_std=float("nan"), ours_min=float("nan"), ours_max=float("nan"),
                   static=float("nan"), follow=float("nan"), crb=float("nan"), gru_mean=float("nan"),
                   gru_std=float("nan"), seeds=0)
        return res
    means = np.array([p["policy"]["mean_rmse_deg"] for p in per_seed])
    gru = np.array([p["policy_gru"]["mean_rmse_deg"] for p in per_seed if "policy_gru" in p])
    res.update(gru_mean=float(gru.mean()) if gru.size else float("nan"), gru_std=seed_std(gru),
               gru_ci95=ci95_halfwidth(gru))
    res.update(ours_mean=float(means.mean()), ours_std=seed_std(means), ours_ci95=ci95_halfwidth(means),
               ours_min=float(min(p["policy"]["min_rmse_deg"] for p in per_seed)),
               ours_max=float(max(p["policy"]["max_rmse_deg"] for p in per_seed)),
               static=_baseline(per_seed, "static"), follow=_baseline(per_seed, "follow"),
               formation=_baseline(per_seed, "formation"),
               crb=float(np.mean([p["policy"]["crb_rmse_deg"] for p in per_seed])), seeds=len(per_seed))
    return res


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
        for src in (run / "config.json", run / "metrics.csv", summary, run / "eval" / "summary.md"):
            if src.is_file():
                shutil.copyfile(src, dest / src.name)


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
            plot_learning_curves({row.condition: curves[row.key]}, results / f"curve_{row.key}.png", title=row.condition)
        formation = out_runs / f"{row.key}_s0" / "eval" / "formation.png"
        if formation.is_file():
            shutil.copyfile(formation, results / f"formation_{row.key}.png")
    fig4 = {ROWS[k].condition: curves[k] for k in ("1d_uav_parabolic_paper", "1d_uav_parabolic_nogru")
            if curves.get(k)}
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
    cols = ["row", "condition", "paper_mean", "paper_min_max", "ours_mean", "ours_std", "ours_ci95", "ours_min",
            "ours_max", "gru_mean", "gru_std", "gru_ci95", "static", "follow", "formation", "crb", "seeds"]
    with (results / "table1.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, restval=float("nan"))
        w.writeheader()
        w.writerows(table)
    lines = [f"# Table I reproduction{' (quick budget)' if quick else ''}", "",
             "Command: `depoint reproduce" + (" --quick" if quick else "") + f" --episodes {episodes}`; "
             "plots beside this file: `curve_<row>.png` (learning curves, all seeds), `formation_<row>.png` "
             "(2D), `fig4_1d_gru_vs_nogru.png`.", "",
             "Setting: the Table I rows use this project's setting (offset actions on the CRB formation, "
             "GRU residual on the match; README.md), the Fig. 4 rows the paper's.", "",
             f"RMSE in degrees over {episodes} test episodes per seed (steps >= 50); 'ours' is the mean over "
             "training seeds of each seed's average RMSE, ± the sample std across seeds (ddof=1) and [± the half-width "
             "of the 95% confidence interval of the mean, Student t]; min / max over all "
             "seeds' episodes; the measured de-pointing is the pattern match of each step (paper IV-A). "
             "GRU: the same episodes measured by the policy's GRU estimator instead (paper Fig. 3). "
             "static: CRB-optimal fixed sensors; follow: classical formation-following baseline; zero "
             "residual: the policy's action space with action 0 (the CRB formation on the match, from random "
             "starts; what the residual policy starts from); CRB: "
             "Cramér–Rao bound of one step's match at the policy's positions.", "",
             "| condition | paper avg | paper min / max | ours (match) avg ± seed std | ours (match) min / max "
             "| ours (GRU) avg ± seed std | static | follow | zero residual | CRB | seeds |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        paper = "–" if r["paper_mean"] != r["paper_mean"] else f"{r['paper_mean']:.3f}"
        paper_mm = "–" if "nan" in r["paper_min_max"] else r["paper_min_max"]
        lines.append(f"| {r['condition']} | {paper} | {paper_mm} | "
                     f"{_pm(r['ours_mean'], r['ours_std'], r.get('ours_ci95', float('nan')))} | "
                     f"{r['ours_min']:.4f} / {r['ours_max']:.4f} | "
                     f"{_pm(r.get('gru_mean'), r.get('gru_std'), r.get('gru_ci95', float('nan')))} | "
                     f"{r['static']:.4f} | {r['follow']:.4f} | "
                     f"{_num(r.get('formation'))} | {r['crb']:.4f} | {r['seeds']} |")
    (results / "table1.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
