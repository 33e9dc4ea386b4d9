"""``depoint train``: one RLlib training run with a run folder, progress, checkpoints and resume.

Run folder layout::

    runs/<name>/config.json          resolved scenario + policy + run settings (what --resume reads)
    runs/<name>/metrics.csv          one row per Algorithm.train() iteration
    runs/<name>/checkpoints/latest   -> ckpt-N/: Algorithm.save_to_path (replay buffer and GRU included)
                                     with a manifest of hashes (checkpoints.py: atomic swap, recovery)
    runs/<name>/learning_curve.png   reward and de-pointing RMSE against episodes

Stopping: SIGTERM (what a scheduler sends) or Ctrl-C ends the run after the current iteration with a final
checkpoint, the MLflow run marked KILLED and exit code 143 (130 for Ctrl-C); ``--resume`` continues it.
A SIGKILL loses at most one checkpoint interval; ``--resume`` finds the newest intact checkpoint.
"""

from __future__ import annotations

import csv
import signal
import time
from pathlib import Path
from typing import Any

from ..env import load_scenario
from ..env.config import setting_name
from ..env.settings import DEFAULT_SETTING
from ..errors import UserInputError
from ..mlflow_tracking import RunTracker, check_tracking_uri
from ..outputs import fresh_run_folder
from . import checkpoints, manifest_checks
from .references import REFERENCES_FILE, run_references
from .residual_gate import choose_gate
from .run_folder import GATE_FILE, gate_chosen_for, read_run_config, write_json_atomic

METRIC_COLUMNS = ("iteration", "env_steps", "episodes", "wall_s", "episode_return_mean", "depointing_rmse_deg",
                  "gru_rmse_deg", "collisions", "gru_heldout_rmse_deg", "anchor_heldout_rmse_deg",
                  "gru_accepted", "dropped_nonfinite_rows")


_INT_COLUMNS = ("iteration", "env_steps", "episodes")


def _get(res: dict, *paths: str, default=float("nan")):
    for path in paths:
        if path in res:  # a flat key that contains "/" (the algorithm's own "td3/..." metrics)
            return res[path]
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
        # the team's episode return (callbacks.py); RLlib's episode_return_mean of a multi-agent (CTDE) run
        # sums the UAVs' returns, i.e. N times the shared team return
        "episode_return_mean": float(_get(res, "env_runners/team_return_mean", "env_runners/episode_return_mean")),
        "depointing_rmse_deg": float(_get(res, "env_runners/depointing_rmse_deg")),
        "gru_rmse_deg": float(_get(res, "env_runners/gru_rmse_deg")),
        "collisions": float(_get(res, "env_runners/collisions")),
        # the GRU gate (algorithm.py): the acting GRU and the measurement it refines, on the held-out episodes
        # (never trained on); how many trained candidates have been accepted so far
        "gru_heldout_rmse_deg": float(_get(res, "td3/gru_heldout_rmse_deg")),
        "anchor_heldout_rmse_deg": float(_get(res, "td3/anchor_heldout_rmse_deg")),
        "gru_accepted": float(_get(res, "td3/gru_accepted_lifetime")),
        # env steps whose chunk held NaN/inf and never reached the replay buffer (policies/finite.py)
        "dropped_nonfinite_rows": float(_get(res, "td3/dropped_nonfinite_rows_lifetime", default=0)),
    }


def read_metrics(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as fh:
        return [{k: int(v) if k in _INT_COLUMNS else (float(v) if v not in ("", None) else float("nan"))
                 for k, v in row.items()} for row in csv.DictReader(fh)]


def _write_metrics(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(METRIC_COLUMNS))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


DEFAULT_STEPS = 200_000


class TrainingStopped(Exception):
    """A SIGTERM or SIGINT ended the run cleanly after a final checkpoint (CLI exit code 128 + signal)."""

    def __init__(self, signum: int):
        super().__init__(f"stopped by {signal.Signals(signum).name}")
        self.signum = signum


class _StopRequest:
    """Turns SIGTERM/SIGINT into a request the training loop honours after the current iteration
    (a checkpoint taken mid-iteration would not be a consistent state); a second signal stops at once."""

    def __init__(self):
        self.signum: int | None = None
        self._previous = {}

    def __enter__(self):
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.signum is not None:
            raise TrainingStopped(signum)
        self.signum = signum
        print(f"depoint: {signal.Signals(signum).name} received; stopping after this iteration "
              f"(checkpoint, then exit). Send it again to stop now.", flush=True)

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False


def train_run(env_path: str | None, policy_path: str | None, out: Path, steps: int | None, seed: int,
              n_uavs: int | None = None, resume: bool = False, checkpoint_every_s: float = 60.0,
              progress: bool = True, policy_overrides: dict | None = None, torch_threads: int = 1,
              tracking_uri: str | None = None, env_overrides: dict | None = None,
              setting: str | None = DEFAULT_SETTING, num_env_runners: int | None = None,
              num_learners: int | None = None, trust_pickle: bool = False) -> Path:
    """Train until ``steps`` env steps; returns the final checkpoint folder.

    ``setting`` (a measurement-system setting: ``project``, ``paper``, a setting YAML; ``none``: the YAML as
    written; default ``DEFAULT_SETTING``, the project's, as every command's ``--setting``) is applied over the scenario before ``env_overrides``, and its name is recorded in
    ``config.json`` (``"setting"``); a resumed run keeps its own.

    ``num_env_runners`` remote EnvRunners sample beside the local one (None: 0, or the resumed run's
    own); one that dies is restarted and training goes on. ``num_learners`` (None: 0, or the resumed run's
    own) > 1 trains data-parallel on that many Learner actors, each with ``td3.batch_size`` rows of every
    minibatch.

    ``trust_pickle``: with ``resume``, restore a checkpoint whose manifest is not signed with this user's
    key (experiments/manifest_checks.py); restoring is RLlib's ``restore_from_path``, which unpickles.

    Raises ``TrainingStopped`` after a clean stop on SIGTERM/SIGINT (final checkpoint written).
    """
    import math

    if not isinstance(checkpoint_every_s, (int, float)) or not math.isfinite(checkpoint_every_s) \
            or checkpoint_every_s < 0:  # NaN compares false: no periodic checkpoint would ever be written
        raise UserInputError(f"--checkpoint-every-s {checkpoint_every_s!r}: expected a finite number >= 0 (seconds; "
                             f"0: after every iteration)")
    # lazy: make_algorithm_config pulls RLlib and torch; a train refused before Ray must not pay ~7 s
    from ..policies import load_policy_config, make_algorithm_config

    out = Path(out).resolve()  # RLlib's save_to_path reads a relative path as a URI without a scheme
    ckpt_root = out / "checkpoints"
    latest = None
    if resume:
        if not (out / "config.json").is_file():
            raise UserInputError(f"--resume: {str(out)!r} holds no run to resume (needs config.json and "
                                 f"checkpoints/); start it without --resume")
        latest = checkpoints.find_checkpoint(ckpt_root)
        if latest is None:
            raise UserInputError(f"--resume: {str(out)!r} holds no checkpoint yet (the run stopped before its "
                                 f"first one); start it again without --resume in a new --out")
        if not latest.signed and not trust_pickle:
            raise UserInputError(
                f"--resume: the checkpoint {str(latest.path)!r} is not signed with your key "
                f"({manifest_checks.config_dir() / manifest_checks.KEY_NAME}): it was written on another machine "
                f"or by another user, before signatures, or its manifest was rewritten. Resuming unpickles it, which "
                f"runs any code it holds; pass --trust-pickle only if you trust where it comes from")
        saved = read_run_config(out / "config.json")
        scen = load_scenario(saved["scenario"])
        pol = load_policy_config(saved["policy"])
        seed, steps = saved["seed"], steps or saved["steps"]
        if num_env_runners is None:
            num_env_runners = int(saved.get("num_env_runners", 0))
        if num_learners is None:
            num_learners = int(saved.get("num_learners", 0))
    else:
        if env_path is None or policy_path is None:
            raise UserInputError("train needs --env and --policy (or --resume with --out of an earlier run)")
        scen = load_scenario(env_path, setting=setting, n_uavs=n_uavs, **(env_overrides or {}))
        pol = load_policy_config(policy_path, **(policy_overrides or {}))
        steps = steps or DEFAULT_STEPS
        fresh_run_folder(out)
    tracking_uri = check_tracking_uri(tracking_uri)  # before anything is written or Ray does any work
    num_env_runners, num_learners = int(num_env_runners or 0), int(num_learners or 0)
    algo_cfg = make_algorithm_config(scen, pol, seed=seed, torch_num_threads=torch_threads,
                                     num_env_runners=num_env_runners, num_learners=num_learners)
    algo = algo_cfg.build_algo()
    try:
        rows: list[dict] = []
        if resume:
            try:
                algo.restore_from_path(str(latest.path))
            except (TypeError, ValueError, KeyError, RuntimeError, AttributeError) as exc:  # another network shape
                raise UserInputError(
                    f"--resume: {str(latest.path)!r} does not restore into the algorithm {str(out / 'config.json')!r} "
                    f"describes ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); it is a "
                    f"checkpoint of another network or configuration: resume the run it came from, or train anew"
                ) from None
            rows = [r for r in read_metrics(out / "metrics.csv") if r["iteration"] <= latest.iteration]
            if steps != saved["steps"]:  # a longer (or shorter) target becomes the run's target
                saved["steps"] = steps
                write_json_atomic(out / "config.json", saved)
        else:
            out.mkdir(parents=True, exist_ok=True)
            write_json_atomic(out / "config.json", {"scenario": scen.model_dump(), "policy": pol.model_dump(),
                                              "setting": setting_name(setting),
                                              "seed": seed, "steps": steps, "num_env_runners": num_env_runners,
                                              "num_learners": num_learners})
        tracker = RunTracker(tracking_uri, out, experiment=f"depoint/{scen.name}",
                             params={"scenario": scen.model_dump(), "policy": pol.model_dump(),
                                     "setting": saved.get("setting", "unrecorded") if resume else setting_name(setting),
                                     "seed": seed,
                                     "steps": steps})
        status = "FAILED"
        try:
            with _StopRequest() as stop:
                final = _loop(algo, out, ckpt_root, rows, steps, checkpoint_every_s, progress, pol.name,
                              tracker, stop, references=lambda: run_references(out, scen))
            # the actor gate (residual_gate.py): on validation episodes, once per final checkpoint

            final = Path(final).resolve()
            if not gate_chosen_for(out, final):
                choose_gate(out, final, pol.residual_gate)
            tracker.log_artifacts(out / "metrics.csv", out / "learning_curve.png", out / "config.json",
                                  out / REFERENCES_FILE, out / GATE_FILE)
            status = "FINISHED"
            return final
        except TrainingStopped:
            status = "KILLED"
            raise
        finally:
            tracker.close(status)
    finally:
        algo.stop()


def _loop(algo, out: Path, ckpt_root: Path, rows: list[dict], steps: int, checkpoint_every_s: float,
          progress: bool, label: str, tracker, stop: _StopRequest, references=None) -> Path:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    # lazy: torch (export) and matplotlib (plots), once the training loop runs
    from ..policies.export import export_policy
    from .plots import plot_learning_curves

    wall0 = rows[-1]["wall_s"] if rows else 0.0
    t0, last_ckpt = time.monotonic(), time.monotonic()
    env_steps = int(rows[-1]["env_steps"]) if rows else 0
    columns = [TextColumn(f"[bold]{label}"), BarColumn(), TextColumn("{task.completed:>8.0f}/{task.total:.0f} steps"),
               TextColumn("{task.fields[rate]:>6.0f} steps/s"), TextColumn("RMSE {task.fields[rmse]:.4f} deg"),
               TimeElapsedColumn(), TimeRemainingColumn()]
    saved = None
    with Progress(*columns, disable=not progress, transient=False) as bar:
        task = bar.add_task("train", total=steps, completed=env_steps, rate=0.0, rmse=float("nan"))
        while env_steps < steps and stop.signum is None:
            res = algo.train()
            wall = wall0 + time.monotonic() - t0
            row = result_row(res, len(rows) + 1, wall)
            rows.append(row)
            rate = (row["env_steps"] - env_steps) / max(1e-9, wall - (rows[-2]["wall_s"] if len(rows) > 1 else wall0))
            env_steps = row["env_steps"]
            bar.update(task, completed=env_steps, rate=rate, rmse=row["depointing_rmse_deg"])
            _write_metrics(out / "metrics.csv", rows)
            tracker.log_metrics(row, step=env_steps)
            checkpoints.fault(f"metrics-{row['iteration']}")  # test hook: SIGKILL after this row, before its checkpoint
            if time.monotonic() - last_ckpt >= checkpoint_every_s or env_steps >= steps or stop.signum:
                saved = checkpoints.save(ckpt_root, row["iteration"], env_steps, lambda p: (
                    algo.save_to_path(str(p)), export_policy(algo, p / "policy")))  # + safe export (no pickle)
                last_ckpt = time.monotonic()
    # against the classical controllers' levels on the same scenario (validation episodes, computed once)
    plot_learning_curves({label: rows}, out / "learning_curve.png", references=references() if references else None)
    if stop.signum is not None:
        raise TrainingStopped(stop.signum)
    return saved.path if saved is not None else ckpt_root / checkpoints.LATEST
