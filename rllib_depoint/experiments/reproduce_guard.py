"""What ``depoint reproduce`` checks before it writes a results table: results files are outputs like any
other, so a mistyped ``--runs`` (``runs/tabel1``) must not replace the committed ``docs/results/table1.*``
with an all-dash table.

* ``check_runs``: the runs folder is a folder; with ``--reevaluate`` (or ``--report-only`` over a
  results file with filled rows) it holds at least one run of the selected rows; every ``<row>_s<seed>`` run in it was trained for that row (its
  ``config.json``: scenario name, AUT, geometry, action and observation setting, policy structure and
  estimator, the row's own overrides, the seed); a run without a checkpoint is named, not skipped silently.
* ``check_results``: a table never replaces a results file with more filled rows unless
  ``--overwrite-results`` is given.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

from ..env import load_scenario
from ..errors import UserInputError
from ..policies import load_policy_config
from .reproduce_rows import run_name

#: overrides that differ between a quick and a full reproduction of the same row (not the row's identity)
_BUDGET_KEYS = ("residual_gate.episodes",)


def _at(data: dict, dotted: str):
    cur = data
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            return _MISSING
        cur = cur[part]
    return cur


_MISSING = object()


def _expected(row, scenario_file, policy_file) -> dict[str, object]:
    """The fields a run of ``row`` must have in its config.json (dotted path -> value)."""
    scen = load_scenario(scenario_file(row.env), setting=row.setting, n_uavs=row.n_uavs,
                         **row.env_overrides).model_dump(mode="json")
    pol = load_policy_config(policy_file(row.policy), **row.overrides).model_dump(mode="json")
    want = {f"scenario.{k}": _at(scen, k) for k in (
        "name", "aut.kind", "geometry.dims", "geometry.n_uavs", "action.mode", "action.base",
        "observation.include_estimate")}
    want.update({f"policy.{k}": _at(pol, k) for k in ("structure", "estimator.kind", "td3.hidden")})
    want.update({f"scenario.{k}": _at(scen, k) for k in row.env_overrides})
    want.update({f"policy.{k}": _at(pol, k) for k in row.overrides if k not in _BUDGET_KEYS})
    return want


def _mismatch(saved: dict, want: dict[str, object]) -> list[str]:
    return [f"{k} {_at(saved, k) if _at(saved, k) is not _MISSING else '(missing)'!r} (row: {v!r})"
            for k, v in want.items() if _at(saved, k) != v]


def check_runs(out_runs: Path, selected: list, seeds: int, need_runs: bool, scenario_file, policy_file) -> list[str]:
    """Refuse (``UserInputError``, nothing written) a runs folder that is a file, one without a single run
    of the selected rows where ``need_runs``, and any run trained for another row or seed; returns the
    names of runs without a checkpoint (printed as a warning)."""
    flag = f"--runs {str(out_runs)!r}"
    if out_runs.exists() and not out_runs.is_dir():
        raise UserInputError(f"{flag} is a file, not a folder of training runs: pass the folder (e.g. runs/table1)")
    trained = [r for r in selected if r.policy is not None]
    found, wrong, no_ckpt = 0, [], []
    for row in trained:
        want = None
        for s in range(seeds):
            run = out_runs / run_name(row.key, s)
            if not run.exists():
                continue
            try:
                saved = json.loads((run / "config.json").read_text())
                if not isinstance(saved, dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as exc:
                wrong.append(f"{run.name}: no readable config.json ({exc.__class__.__name__})")
                continue
            found += 1
            want = want or _expected(row, scenario_file, policy_file)
            bad = _mismatch(saved, {**want, "seed": s})
            if bad:
                wrong.append(f"{run.name}: {'; '.join(bad[:3])}")
            elif not (run / "checkpoints" / "latest").exists():
                no_ckpt.append(run.name)
    if wrong:
        raise UserInputError(f"{flag}: run folder(s) not trained for their row (config.json differs from the "
                             f"row): {'; '.join(wrong[:4])}; nothing was written. Move them aside or pass the "
                             f"--runs folder of this reproduction")
    if need_runs and trained and not found:
        raise UserInputError(f"{flag} holds no run of the selected rows (expected e.g. "
                             f"{out_runs / (trained[0].key + '_s0')}/config.json): a mistyped path? Nothing was "
                             f"written; pass the folder the trainings went to (default runs/table1)")
    for name in no_ckpt if need_runs else []:  # a training run goes on to train it
        print(f"reproduce: warning: {out_runs / name} has no checkpoint (its training never saved one): it is not "
              f"evaluated, and its row is filled from the other seeds", file=sys.stderr, flush=True)
    return no_ckpt


def filled_rows(table: list[dict] | Path) -> int:
    """Rows with a result (a finite ``ours_mean``) in a table, or in a results CSV (0: no file)."""
    if isinstance(table, Path):
        try:
            with table.open(newline="") as fh:
                table = list(csv.DictReader(fh))
        except (OSError, csv.Error, UnicodeDecodeError):
            return 0
    n = 0
    for row in table:
        try:
            n += math.isfinite(float(row.get("ours_mean")))
        except (TypeError, ValueError):
            pass
    return n


def check_results(table: list[dict], results_csv: Path, overwrite: bool) -> None:
    """Refuse to replace ``results_csv`` (and its .md, plots, archive) by a table with fewer filled rows."""
    old, new = filled_rows(results_csv), filled_rows(table)
    if new < old and not overwrite:
        raise UserInputError(f"{results_csv}: the new table has {new} filled row(s), the file {old}; nothing was "
                             f"written (a subset of its rows in --rows, a mistyped --runs, runs not evaluated yet?). Write "
                             f"the table's rows together, pass --overwrite-results to replace it anyway, or choose "
                             f"--results <another folder>")
