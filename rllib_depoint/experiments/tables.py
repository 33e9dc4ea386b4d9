"""Table I style rows: printing and writing CSV / markdown."""

from __future__ import annotations

import csv
from pathlib import Path

COLUMNS = ("condition", "episodes", "mean_rmse_deg", "min_rmse_deg", "max_rmse_deg", "crb_rmse_deg",
           "collisions_per_episode")


def format_rows(rows: list[dict]) -> str:
    w = max([48] + [len(r["condition"]) for r in rows])  # long labels widen the column, not shift it
    head = f"{'condition':<{w}} {'avg RMSE':>9} {'min / max RMSE':>17} {'CRB':>7} {'episodes':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['condition']:<{w}} {r['mean_rmse_deg']:>9.4f} "
                     f"{r['min_rmse_deg']:>8.4f} / {r['max_rmse_deg']:<6.4f} {r['crb_rmse_deg']:>7.4f} "
                     f"{r['episodes']:>8d}")
    return "\n".join(lines)


def write_csv(rows: list[dict], path: str | Path) -> Path:
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(COLUMNS), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return path


def markdown_table(rows: list[dict]) -> str:
    out = ["| condition | avg RMSE [deg] | min / max RMSE [deg] | CRB [deg] | episodes |",
           "|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['condition']} | {r['mean_rmse_deg']:.4f} | {r['min_rmse_deg']:.4f} / "
                   f"{r['max_rmse_deg']:.4f} | {r['crb_rmse_deg']:.4f} | {r['episodes']} |")
    return "\n".join(out)
