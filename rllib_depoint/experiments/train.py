"""``depoint train``: one RLlib training run with a run folder, progress, checkpoints and resume.

Run folder layout::

    runs/<name>/config.json          resolved scenario + policy + run settings (what --resume reads)
    runs/<name>/metrics.csv          one row per Algorithm.train() iteration
    runs/<name>/checkpoints/latest/  Algorithm.save_to_path (replay buffer and GRU included)
    runs/<name>/learning_curve.png   reward and de-pointing RMSE against episodes
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path
from typing import Any

from ..errors import UserInputError

METRIC_COLUMNS = ("iteration", "env_steps", "episodes", "wall_s", "episode_return_mean", "depointing_rmse_deg",
                  "gru_rmse_deg", "collisions")


_INT_COLUMNS = ("iteration", "env_steps", "episodes")


def _get(res: dict, *paths: str, default=float("nan")):
    for path in paths:
        cur: Any = res
        for part in path.split("/"):
            if not isinstance(cur, dict) or part not in cur:
                cur = None
                break
            cur = cur[part]
        if cur is not None:
            return cur
    return default


def result_row(res: dict, iteration: int, wall_s: float) -> dict[str, float]:
    """The metrics CSV row of one ``Algorithm.train()`` result."""
    return {
        "iteration": iteration,
        "env_steps": int(_get(res, "num_env_steps_sampled_lifetime", "env_runners/num_env_steps_sampled_lifetime",
                              default=0)),
        "episodes": int(_get(res, "env_runners/num_episodes_lifetime", default=0)),
        "wall_s": round(wall_s, 2),
        "episode_return_mean": float(_get(res, "env_runners/episode_return_mean")),
        "depointing_rmse_deg": float(_get(res, "env_runners/depointing_rmse_deg")),
        "gru_rmse_deg": float(_get(res, "env_runners/gru_rmse_deg")),
        "collisions": float(_get(res, "env_runners/collisions")),
    }


def read_metrics(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as fh:
        return [{k: int(v) if k in _INT_COLUMNS else float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _write_metrics(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(METRIC_COLUMNS))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


DEFAULT_STEPS = 200_000


def train_run(env_path: str | None, policy_path: str | None, out: Path, steps: int | None, seed: int,
              n_uavs: int | None = None, resume: bool = False, checkpoint_every_s: float = 60.0,
              progress: bool = True, policy_overrides: dict | None = None, torch_threads: int = 1,
              tracking_uri: str | None = None, env_overrides: dict | None = None) -> Path:
    """Train until ``steps`` env steps; returns the final checkpoint folder."""
    from ..env import load_scenario
    from ..policies import load_policy_config, make_algorithm_config

    out = Path(out).resolve()  # RLlib's save_to_path reads a relative path as a URI without a scheme
    ckpt = out / "checkpoints" / "latest"
    if resume:
        if not (out / "config.json").is_file() or not ckpt.is_dir():
            raise UserInputError(f"--resume: {str(out)!r} holds no run to resume (needs config.json and "
                                 f"checkpoints/latest); start it without --resume")
        saved = json.loads((out / "config.json").read_text())
        scen = load_scenario(saved["scenario"])
        pol = load_policy_config(saved["policy"])
        seed, steps = saved["seed"], steps or saved["steps"]
    else:
        if env_path is None or policy_path is None:
            raise UserInputError("train needs --env and --policy (or --resume with --out of an earlier run)")
        scen = load_scenario(env_path, n_uavs=n_uavs, **(env_overrides or {}))
        pol = load_policy_config(policy_path, **(policy_overrides or {}))
        steps = steps or DEFAULT_STEPS
        if ckpt.is_dir():
            raise UserInputError(f"--out {str(out)!r} already holds a run; pass --resume to continue it "
                                 f"or choose another --out")
    algo_cfg = make_algorithm_config(scen, pol, seed=seed, torch_num_threads=torch_threads)
    algo = algo_cfg.build_algo()
    try:
        rows: list[dict] = []
        if resume:
            algo.restore_from_path(str(ckpt))
            done_iters = int(json.loads((ckpt.parent / "latest.json").read_text())["iteration"])
            rows = [r for r in read_metrics(out / "metrics.csv") if r["iteration"] <= done_iters]
            if steps != saved["steps"]:  # a longer (or shorter) target becomes the run's target
                saved["steps"] = steps
                (out / "config.json").write_text(json.dumps(saved, indent=2))
        else:
            out.mkdir(parents=True, exist_ok=True)
            (out / "config.json").write_text(json.dumps(
                {"scenario": scen.model_dump(), "policy": pol.model_dump(), "seed": seed, "steps": steps}, indent=2))
        from ..tracking import RunTracker

        tracker = RunTracker(tracking_uri, out, experiment=f"depoint/{scen.name}",
                             params={"scenario": scen.model_dump(), "policy": pol.model_dump(), "seed": seed,
                                     "steps": steps})
        status = "FAILED"
        try:
            final = _loop(algo, out, ckpt, rows, steps, checkpoint_every_s, progress, pol.name, tracker)
            tracker.log_artifacts(out / "metrics.csv", out / "learning_curve.png", out / "config.json")
            status = "FINISHED"
            return final
        finally:
            tracker.close(status)
    finally:
        algo.stop()


def _loop(algo, out: Path, ckpt: Path, rows: list[dict], steps: int, checkpoint_every_s: float,
          progress: bool, label: str, tracker) -> Path:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from .plots import plot_learning_curves

    wall0 = rows[-1]["wall_s"] if rows else 0.0
    t0, last_ckpt = time.monotonic(), time.monotonic()
    env_steps = int(rows[-1]["env_steps"]) if rows else 0
    columns = [TextColumn(f"[bold]{label}"), BarColumn(), TextColumn("{task.completed:>8.0f}/{task.total:.0f} steps"),
               TextColumn("{task.fields[rate]:>6.0f} steps/s"), TextColumn("RMSE {task.fields[rmse]:.4f} deg"),
               TimeElapsedColumn(), TimeRemainingColumn()]
    with Progress(*columns, disable=not progress, transient=False) as bar:
        task = bar.add_task("train", total=steps, completed=env_steps, rate=0.0, rmse=float("nan"))
        while env_steps < steps:
            res = algo.train()
            wall = wall0 + time.monotonic() - t0
            row = result_row(res, len(rows) + 1, wall)
            rows.append(row)
            rate = (row["env_steps"] - env_steps) / max(1e-9, wall - (rows[-2]["wall_s"] if len(rows) > 1 else wall0))
            env_steps = row["env_steps"]
            bar.update(task, completed=env_steps, rate=rate, rmse=row["depointing_rmse_deg"])
            _write_metrics(out / "metrics.csv", rows)
            tracker.log_metrics(row, step=env_steps)
            if time.monotonic() - last_ckpt >= checkpoint_every_s or env_steps >= steps:
                _checkpoint(algo, ckpt, row["iteration"])
                last_ckpt = time.monotonic()
    plot_learning_curves({label: rows}, out / "learning_curve.png")
    return ckpt


def _checkpoint(algo, ckpt: Path, iteration: int) -> None:
    """Save beside the previous checkpoint, then swap, so an interruption never leaves a broken one."""
    import shutil

    tmp = ckpt.parent / "latest.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp))
    old = ckpt.parent / "latest.old"
    if ckpt.exists():
        ckpt.rename(old)
    tmp.rename(ckpt)
    shutil.rmtree(old, ignore_errors=True)
    (ckpt.parent / "latest.json").write_text(json.dumps({"iteration": iteration}))
