"""A sweep's results, read from its folder without Ray: one row per trial, the best trial, the table,
the ``depoint train`` command that trains it again, and ``--export`` of the best trial as a run folder
(``depoint sweep --best <out>``).  Building and running the sweep is tune/sweep.py.
"""

from __future__ import annotations

import json
import math
import os
import shlex
from pathlib import Path
from typing import Any

from ..env.settings import setting_name
from ..errors import UserInputError
from ..experiments import checkpoints
from ..experiments.run_folder import write_run_config
from ..outputs import fresh_run_folder
from ..policies.export import export_policy
from .config import SweepConfig, base_values
from .evaluation import METRIC_PREFIX, METRICS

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


def read_state(out: Path) -> dict:
    path = Path(out) / SWEEP_FILE
    if not path.is_file():
        raise UserInputError(f"{str(out)!r} holds no sweep (no {SWEEP_FILE}); start one with depoint sweep "
                             f"tune/<sweep>.yaml --out {out}")
    try:
        return json.loads(path.read_text())
    except ValueError as exc:
        raise UserInputError(f"{path}: not a readable sweep state ({exc})") from None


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

    # lazy: RLlib's inference stack: `sweep --best` without --export does not pay it
    from ..policies import load_inference_policy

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

    write_run_config(dest, {"scenario": scen.model_dump(), "policy": pol.model_dump(),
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

