"""``depoint reproduce``'s results: each row's statistics over its seeds' evaluations, and the two tables
(docs/results/table1.{md,csv}, docs/results/beyond_paper.{md,csv}) with their plots and run summaries.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..env import BatchedDepointEnv, load_scenario
from ..env.config import with_step_actions
from ..evaluation import seeds as seed_ranges
from ..evaluation.compare import compare, limits
from ..evaluation.conditions import classical_conditions
from .reproduce_rows import FORMATION_EVAL, ROWS, Row, _scenario_file, run_name
from .run_folder import GATE_FILE
from .train import read_metrics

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
        f = out_runs / run_name(row.key, s) / "eval" / "summary.json"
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

    # lazy: pulls matplotlib; only the plots pay for it
    from .plots import plot_learning_curves

    def runs_of(key: str) -> list[list[dict]]:
        out = [read_metrics(out_runs / run_name(key, s) / "metrics.csv") for s in range(seeds)]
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
    _write_keeping_analysis(results / "table1.md", lines)
    print("\n".join(lines))


#: where a results file's generated table ends and its hand-written analysis begins (kept on rewrite)
ANALYSIS_MARKER = "<!-- analysis: everything below is kept when depoint reproduce rewrites the table -->"
#: the marker's earlier wording (beyond_paper.md of rounds 5-7), still recognised
_OLD_MARKERS = ("<!-- analysis: everything below is kept when depoint reproduce --table beyond rewrites the table -->",)


def _write_keeping_analysis(md: Path, lines: list[str]) -> None:
    """Write the generated ``lines`` to ``md``, then the marker and whatever an existing ``md`` held below
    its marker (the hand-written analysis of table1.md and beyond_paper.md survives a rerun)."""
    kept = ""
    if md.is_file():
        old = md.read_text()
        for marker in (ANALYSIS_MARKER, *_OLD_MARKERS):
            if marker in old:
                kept = old.split(marker, 1)[1]
                break
    md.write_text("\n".join(lines) + "\n\n" + ANALYSIS_MARKER + (kept if kept else "\n"))


def _ratio(x) -> str:
    return "–" if x is None or x != x else f"{x:.3f}"




def _write_beyond(table: list[dict], results: Path, quick: bool, episodes: int) -> None:
    """docs/results/beyond_paper.{md,csv}: the issue-10 scenarios, the same columns as Table I without the
    paper's; the analysis below ``ANALYSIS_MARKER`` in an existing file is kept (``_write_keeping_analysis``)."""
    import csv

    results.mkdir(parents=True, exist_ok=True)
    with (results / "beyond_paper.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[c for c in TABLE_COLUMNS if not c.startswith("paper")],
                           restval=float("nan"), extrasaction="ignore")
        w.writeheader()
        w.writerows(table)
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
    _write_keeping_analysis(results / "beyond_paper.md", lines)
    print("\n".join(lines))
