"""Two settings of the same Table I trainings compared on the actor gate's validation episodes, paired.

Each run's actor gate (``residual_gate.py``) scores its candidates on the same validation episodes
(``residual_gate_episodes.csv``: one RMSE per candidate and episode); what a run delivers is the
candidate its gate chose.  So two settings compare per (row, seed) by the chosen candidate's per-episode
RMSEs, episode against episode: the mean difference (new - old) and its paired standard error.  Test
episodes are not touched (they are reported once, by ``depoint reproduce``'s table).

Where the old setting's runs are absent for a row, its gated result is taken as the Kalman controller
(scale 0, the tracker's estimate): the candidate that does not depend on the training, so it is the same
in every run's file (checked here across the row's new runs), and the one the old gate chose on every seed
of most rows (docs/results/table1.md).  Used for issue 20's defaults (docs/results/defaults_validation.md):

    python -m rllib_depoint.experiments.reproduce_paired runs/table1_r10_old runs/table1_r10 [--start random]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import UserInputError
from .reproduce_rows import parse_run_name
from .residual_gate import EPISODES_FILE
from .run_folder import GATE_FILE

KALMAN = (0.0, "kalman")  # scale 0 (the base formation), the tracker's estimate


def _label(scale: float, measurement: str) -> str:
    return f"{scale:g}{measurement[0].upper()}"  # 0K, 0.5G, 1K ... as docs/results/table1.md writes them


def gate_scores(run: Path, start: str = "random") -> tuple[tuple[float, str], dict[tuple[float, str], np.ndarray]]:
    """The chosen (scale, measurement) of ``run``'s gate for ``start`` and every candidate's per-episode
    validation RMSEs (deg), in episode-seed order; ``UserInputError`` naming the file where either is
    missing or unreadable."""
    try:
        chosen = json.loads((run / GATE_FILE).read_text())["by_start"][start]
        scale, measurement = float(chosen["scale"]), str(chosen["measurement"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UserInputError(f"{run / GATE_FILE}: no readable gate choice for start {start!r} "
                             f"({exc.__class__.__name__}: {exc}); expected the actor gate's record of a "
                             "depoint reproduce run (by_start.<start>.scale / measurement)") from None
    rows: dict[tuple[float, str], list[tuple[int, float]]] = {}
    try:
        with (run / EPISODES_FILE).open() as fh:
            for r in csv.DictReader(fh):
                if r["start"] == start:
                    rows.setdefault((float(r["scale"]), r["measurement"]), []).append(
                        (int(r["episode_seed"]), float(r["rmse_deg"])))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UserInputError(f"{run / EPISODES_FILE}: unreadable per-episode gate scores "
                             f"({exc.__class__.__name__}: {exc}); expected columns start, scale, measurement, "
                             "episode_seed, rmse_deg") from None
    scores = {k: np.array([v for _, v in sorted(x)]) for k, x in rows.items()}
    if (scale, measurement) not in scores:
        raise UserInputError(f"{run / EPISODES_FILE}: no scores of the gate's choice {_label(scale, measurement)} "
                             f"for start {start!r}")
    return (scale, measurement), scores


def compare(old_runs: Path, new_runs: Path, start: str = "random") -> list[dict]:
    """One record per (row, seed) of ``new_runs``: the old and new gated candidates, their validation RMSEs
    and the paired difference with its standard error."""
    for folder, flag in ((old_runs, "OLD_RUNS"), (new_runs, "NEW_RUNS")):
        if not folder.is_dir():
            raise UserInputError(f"{flag} {str(folder)!r}: not a folder; allowed a depoint reproduce --runs folder")
    out = []
    for new in sorted(p.parent for p in new_runs.glob(f"*/{GATE_FILE}")):
        try:
            row, seed = parse_run_name(new.name)
        except ValueError as exc:
            raise UserInputError(f"NEW_RUNS: {exc}") from None
        new_pick, new_scores = gate_scores(new, start)
        old = old_runs / new.name
        if (old / GATE_FILE).is_file():
            old_pick, old_scores = gate_scores(old, start)
            source = "re-created"
        else:  # the Kalman controller: the same scores in every run's file
            old_pick, old_scores = KALMAN, new_scores
            source = "0K"
        a, b = old_scores[old_pick], new_scores[new_pick]
        if len(a) != len(b) or KALMAN not in new_scores:
            raise UserInputError(f"{old.name}: the two runs' gates scored different validation episodes "
                                 f"({len(a)} against {len(b)}) or no Kalman candidate: not paired")
        d = b - a
        out.append({"row": row, "seed": seed, "old": _label(*old_pick), "new": _label(*new_pick),
                    "old_source": source, "old_rmse_deg": float(a.mean()), "new_rmse_deg": float(b.mean()),
                    "kalman_rmse_deg": float(new_scores[KALMAN].mean()),
                    "diff_deg": float(d.mean()), "paired_se_deg": float(d.std(ddof=1) / np.sqrt(len(d))),
                    "diffs": d})
    if not out:
        raise UserInputError(f"NEW_RUNS {str(new_runs)!r}: no run folder with a {GATE_FILE} in it")
    return out


def row_summary(records: list[dict]) -> list[dict]:
    """Per row: the mean paired difference over its seeds' episodes, its SE, and the old setting's seed
    spread (SD over seeds of the gated RMSE); ``unchanged``: |difference| within one SE or the spread (a
    candidate that measures better by more than that is not "unchanged" either: ``better`` says so)."""
    out = []
    for row in dict.fromkeys(r["row"] for r in records):
        rs = [r for r in records if r["row"] == row]
        d = np.concatenate([r["diffs"] for r in rs])
        se = float(d.std(ddof=1) / np.sqrt(len(d)))
        spread = float(np.std([r["old_rmse_deg"] for r in rs], ddof=1)) if len(rs) > 1 else float("nan")
        mean = float(d.mean())
        old = float(np.mean([r["old_rmse_deg"] for r in rs]))
        out.append({"row": row, "seeds": len(rs), "old_rmse_deg": old, "new_rmse_deg": old + mean,
                    "diff_deg": mean, "se_deg": se, "old_seed_sd_deg": spread,
                    "unchanged": bool(abs(mean) <= se or (spread == spread and abs(mean) <= spread)),
                    "better": bool(mean < -se and not (spread == spread and -mean <= spread))})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old_runs", type=Path)
    ap.add_argument("new_runs", type=Path)
    ap.add_argument("--start", choices=("random", "formation"), default="random")
    args = ap.parse_args(argv)
    try:
        recs = compare(args.old_runs, args.new_runs, args.start)
    except UserInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("| row | seed | old gate | new gate | old val. RMSE (deg) | new val. RMSE (deg) | new - old (paired SE) |")
    print("|---|---|---|---|---|---|---|")
    for r in recs:
        print(f"| {r['row']} | {r['seed']} | {r['old']}{'' if r['old_source'] == 're-created' else '*'} | "
              f"{r['new']} | {r['old_rmse_deg']:.5f} | {r['new_rmse_deg']:.5f} | "
              f"{r['diff_deg']:+.5f} ({r['paired_se_deg']:.5f}) |")
    print("\n| row | seeds | old (deg) | new (deg) | new - old | SE | old seed SD | unchanged |")
    print("|---|---|---|---|---|---|---|---|")
    for s in row_summary(recs):
        print(f"| {s['row']} | {s['seeds']} | {s['old_rmse_deg']:.5f} | {s['new_rmse_deg']:.5f} | "
              f"{s['diff_deg']:+.5f} | {s['se_deg']:.5f} | {s['old_seed_sd_deg']:.5f} | "
              f"{'yes' if s['unchanged'] else ('better' if s['better'] else 'NO')} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
