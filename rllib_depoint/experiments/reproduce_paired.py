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
from pathlib import Path

import numpy as np

from .residual_gate import EPISODES_FILE
from .run_folder import GATE_FILE

KALMAN = (0.0, "kalman")  # scale 0 (the base formation), the tracker's estimate


def _label(scale: float, measurement: str) -> str:
    return f"{scale:g}{measurement[0].upper()}"  # 0K, 0.5G, 1K ... as docs/results/table1.md writes them


def gate_scores(run: Path, start: str = "random") -> tuple[tuple[float, str], dict[tuple[float, str], np.ndarray]]:
    """The chosen (scale, measurement) of ``run``'s gate for ``start`` and every candidate's per-episode
    validation RMSEs (deg), in episode-seed order."""
    chosen = json.loads((run / GATE_FILE).read_text())["by_start"][start]
    rows: dict[tuple[float, str], list[tuple[int, float]]] = {}
    with (run / EPISODES_FILE).open() as fh:
        for r in csv.DictReader(fh):
            if r["start"] == start:
                rows.setdefault((float(r["scale"]), r["measurement"]), []).append(
                    (int(r["episode_seed"]), float(r["rmse_deg"])))
    scores = {k: np.array([v for _, v in sorted(x)]) for k, x in rows.items()}
    return (float(chosen["scale"]), chosen["measurement"]), scores


def compare(old_runs: Path, new_runs: Path, start: str = "random") -> list[dict]:
    """One record per (row, seed) of ``new_runs``: the old and new gated candidates, their validation RMSEs
    and the paired difference with its standard error."""
    out = []
    for new in sorted(p.parent for p in new_runs.glob(f"*/{GATE_FILE}")):
        row, seed = new.name.rsplit("_s", 1)
        new_pick, new_scores = gate_scores(new, start)
        old = old_runs / new.name
        if (old / GATE_FILE).is_file():
            old_pick, old_scores = gate_scores(old, start)
            source = "re-created"
        else:  # the Kalman controller: the same scores in every run's file
            old_pick, old_scores = KALMAN, new_scores
            source = "0K"
        a, b = old_scores[old_pick], new_scores[new_pick]
        d = b - a
        out.append({"row": row, "seed": int(seed), "old": _label(*old_pick), "new": _label(*new_pick),
                    "old_source": source, "old_rmse_deg": float(a.mean()), "new_rmse_deg": float(b.mean()),
                    "kalman_rmse_deg": float(new_scores[KALMAN].mean()),
                    "diff_deg": float(d.mean()), "paired_se_deg": float(d.std(ddof=1) / np.sqrt(len(d))),
                    "diffs": d})
    return out


def row_summary(records: list[dict]) -> list[dict]:
    """Per row: the mean paired difference over its seeds' episodes, its SE, and the old setting's seed
    spread (SD over seeds of the gated RMSE); ``unchanged``: the difference within one SE or the spread."""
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
                    "unchanged": bool(mean <= se or (spread == spread and mean <= spread))})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old_runs", type=Path)
    ap.add_argument("new_runs", type=Path)
    ap.add_argument("--start", choices=("random", "formation"), default="random")
    args = ap.parse_args(argv)
    recs = compare(args.old_runs, args.new_runs, args.start)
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
              f"{'yes' if s['unchanged'] else 'NO'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
