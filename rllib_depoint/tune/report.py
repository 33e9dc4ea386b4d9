"""Figures of a finished (or partial) sweep: the metric of every trial over wall time, and Optuna's
parameter importances on a study rebuilt from the trials' final results (``depoint sweep --best <out>
--plots <dir>``), plus the trial table as CSV and markdown."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from .config import Choice, IntRange, Layers, LogUniform, SweepConfig, Uniform
from .sweep import (
    ENV_STEPS,
    METRIC_PREFIX,
    METRICS,
    best_row,
    read_state,
    searched_fields,
    short_name,
    trial_rows,
)


def _distribution(dist):
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    if isinstance(dist, Uniform):
        return FloatDistribution(dist.low, dist.high)
    if isinstance(dist, LogUniform):
        return FloatDistribution(dist.low, dist.high, log=True)
    if isinstance(dist, IntRange):
        return IntDistribution(dist.low, dist.high, log=dist.log)
    if isinstance(dist, Choice):
        return CategoricalDistribution(dist.values)
    raise TypeError(type(dist).__name__)


def rebuilt_study(sweep: SweepConfig, rows: list[dict]):
    """An Optuna study with one COMPLETE trial per Tune trial that reported the metric (its final value).
    A conditional ``layers`` field enters as ``<field>.layers`` and ``<field>.width_0`` (present in every
    trial; deeper widths exist only in some trials, and the importance evaluators need common params)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize" if sweep.mode == "min" else "maximize")
    for r in rows:
        if not math.isfinite(r["metric"]):
            continue
        params, dists = {}, {}
        for kind, field in searched_fields(sweep):
            dist = (sweep.space.policy if kind == "policy" else sweep.space.scenario)[field]
            value = r["values"][short_name(kind, field)]
            name = short_name(kind, field)
            if isinstance(dist, Layers):
                from optuna.distributions import IntDistribution

                params[f"{name}.layers"], dists[f"{name}.layers"] = len(value), IntDistribution(
                    dist.layers.low, dist.layers.high)
                params[f"{name}.width_0"], dists[f"{name}.width_0"] = value[0], _distribution(dist.width)
            else:
                params[name], dists[name] = value, _distribution(dist)
        try:
            study.add_trial(optuna.trial.create_trial(params=params, distributions=dists, value=r["metric"]))
        except ValueError:  # a base value outside the searched range (e.g. the defaults trial): not a sample
            continue
    return study


def importances(sweep: SweepConfig, rows: list[dict]) -> dict[str, float]:
    import optuna

    study = rebuilt_study(sweep, rows)
    if len(study.trials) < 3:
        return {}
    return optuna.importance.get_param_importances(
        study, evaluator=optuna.importance.FanovaImportanceEvaluator(seed=0))


def write_plots(out: Path, dest: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out, dest = Path(out).resolve(), Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    sweep = SweepConfig.model_validate(read_state(out)["sweep"])
    rows = trial_rows(out)
    metric = METRIC_PREFIX + sweep.metric
    written = []

    # metric per trial over the sweep's wall time
    t0 = min((h["timestamp"] - h["time_total_s"] for r in rows for h in r["history"][:1]), default=0.0)
    fig, ax = plt.subplots(figsize=(9, 5))
    best = best_row(rows, sweep)
    for r in rows:
        hist = [h for h in r["history"] if h.get(metric) is not None]
        if not hist:
            continue
        x = [(h["timestamp"] - t0) / 60 for h in hist]
        y = [h[metric] for h in hist]
        style = dict(lw=2.5, color="k") if r["is_defaults"] else dict(lw=1, alpha=0.8)
        if best is not None and r["trial_id"] == best["trial_id"]:
            style = dict(lw=2.5, color="tab:red")
        label = r["trial_id"] + (" (defaults)" if r["is_defaults"] else "") + (
            " (best)" if best is not None and r["trial_id"] == best["trial_id"] else "")
        ax.plot(x, y, marker="o", ms=3, label=label, **style)
    ys = [h[metric] for r in rows for h in r["history"] if h.get(metric) is not None and h[metric] > 0]
    if ys and max(ys) / min(ys) > 3:  # log only where the trials span a wide range
        ax.set_yscale("log")
    ax.set_xlabel("sweep wall time (min)")
    ax.set_ylabel(f"{sweep.metric} (validation, deg)")
    ax.set_title(f"sweep {sweep.name}: {sweep.metric} per trial ({len(rows)} trials)")
    ax.grid(True, which="both", alpha=0.3)
    if len(rows) <= 30:
        ax.legend(fontsize=6, ncol=3)
    fig.tight_layout()
    p = dest / "metric_per_trial.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    written.append(p)

    # Optuna's parameter importances (fANOVA) on the rebuilt study
    imp = importances(sweep, rows)
    fig, ax = plt.subplots(figsize=(7, 0.5 + 0.45 * max(1, len(imp))))
    if imp:
        names = list(imp)[::-1]
        ax.barh(names, [imp[n] for n in names])
        ax.set_xlabel("importance (Optuna fANOVA, final validation metric)")
    else:
        ax.text(0.5, 0.5, "fewer than 3 scored trials", ha="center", va="center")
    ax.set_title(f"sweep {sweep.name}: parameter importances")
    fig.tight_layout()
    p = dest / "param_importances.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    written.append(p)
    (dest / "param_importances.json").write_text(json.dumps(imp, indent=2))
    written.append(dest / "param_importances.json")

    # the trial table
    names = [short_name(k, f) for k, f in searched_fields(sweep)]
    other = METRICS[1] if sweep.metric == METRICS[0] else METRICS[0]
    # every trial's metric at the ASHA grace period: the one budget all trials reached (unless the sweep's
    # time budget cut them earlier), so trials compare at equal env steps there
    at = sweep.budget.grace_iterations * sweep.budget.report_every_steps
    at_col = f"{sweep.metric}@{at}"
    fields = ["trial", "defaults", "state", *names, "iterations", "env_steps", sweep.metric, other, at_col,
              "wall_s", "env_steps_per_s"]
    table = []
    for r in rows:
        last = r["history"][-1] if r["history"] else {}
        table.append({"trial": r["trial_id"], "defaults": r["is_defaults"], "state": r["state"],
                      **{n: _cell(r["values"].get(n)) for n in names}, "iterations": r["iterations"],
                      "env_steps": r["env_steps"] or last.get(ENV_STEPS, 0), sweep.metric: _num(r["metric"]),
                      other: _num(last.get(METRIC_PREFIX + other, float("nan"))),
                      at_col: _num(next((h[metric] for h in r["history"] if h.get(ENV_STEPS) == at), float("nan"))),
                      "wall_s": _num(r["wall_s"], 0),
                      # the trial's own wall time (training + validation + checkpoints) per env step
                      "env_steps_per_s": _num((r["env_steps"] or 0) / r["wall_s"], 1) if r["wall_s"] > 0 else ""})
    with (dest / "trials.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(table)
    md = ["| " + " | ".join(fields) + " |", "|" + "---|" * len(fields)]
    md += ["| " + " | ".join(str(t[f]) for f in fields) + " |" for t in table]
    (dest / "trials.md").write_text("\n".join(md) + "\n")
    written += [dest / "trials.csv", dest / "trials.md"]
    return written


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return json.dumps(v) if isinstance(v, (list, bool)) else str(v)


def _num(v: Any, digits: int = 4) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return ""
    return f"{f:.{digits}f}" if math.isfinite(f) else ""
