"""The de-pointing measurement report, as a COTM test lab reads it.

For one evaluated controller or policy: true vs measured de-pointing over time, the error CDF, RMS / p95 /
p99 / peak error, and for each regulatory threshold (0.2 deg and 0.5 deg) the share of time the true
de-pointing exceeds it, how often the measurement detects those moments, and how often it raises a false
alarm.  Only steps >= the reward start step count (the formation is still settling before).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .plots import plot_error_cdf, plot_trace

THRESHOLDS_DEG = (0.2, 0.5)


def measurement_statistics(trace: dict, start_step: int, thresholds_deg=THRESHOLDS_DEG) -> dict[str, float]:
    """Error and threshold-detection figures from an evaluation trace (angles in degrees)."""
    keep = np.asarray(trace["steps"]) >= start_step
    true = trace["true_deg"][:, keep]
    est = trace["estimate_deg"][:, keep]
    err = np.linalg.norm(est - true, axis=-1).ravel()
    true_mag = np.linalg.norm(true, axis=-1).ravel()
    est_mag = np.linalg.norm(est, axis=-1).ravel()
    out = {
        "rms_error_deg": float(np.sqrt(np.mean(err**2))),
        "p95_error_deg": float(np.percentile(err, 95)),
        "p99_error_deg": float(np.percentile(err, 99)),
        "peak_error_deg": float(err.max()),
    }
    for th in thresholds_deg:
        over = true_mag > th
        flagged = est_mag > th
        key = f"{th:g}".replace(".", "p")
        out[f"time_over_{key}deg"] = float(over.mean())
        out[f"detected_over_{key}deg"] = float(flagged[over].mean()) if over.any() else float("nan")
        out[f"false_alarm_{key}deg"] = float(flagged[~over].mean()) if (~over).any() else float("nan")
    return out


def write_report(trace: dict, start_step: int, out: Path, label: str, split: str = "test") -> dict[str, float]:
    """Write ``report.md`` with the figures and plots into ``out``; returns the statistics.  ``split``: the seed
    range the episodes came from (``env.seeds``: test or validation), named in the report."""
    out = Path(out)
    stats = measurement_statistics(trace, start_step)
    plot_trace(trace, out / "report_trace.png", title=f"{label}: true vs measured de-pointing, {split} episode 0")
    keep = np.asarray(trace["steps"]) >= start_step
    err = np.linalg.norm(trace["estimate_deg"][:, keep] - trace["true_deg"][:, keep], axis=-1)
    plot_error_cdf({label: err}, out / "report_error_cdf.png", title="measurement error CDF")
    lines = [f"# De-pointing measurement report: {label}", "",
             f"{split.capitalize()} episodes: {trace['true_deg'].shape[0]}; steps counted: >= {start_step}.", "",
             "| figure | value |", "|---|---|"]
    lines += [f"| RMS / p95 / p99 / peak error | {stats['rms_error_deg']:.4f}° / {stats['p95_error_deg']:.4f}° / "
              f"{stats['p99_error_deg']:.4f}° / {stats['peak_error_deg']:.4f}° |"]
    for th in THRESHOLDS_DEG:
        key = f"{th:g}".replace(".", "p")
        lines.append(f"| true de-pointing > {th:g}°: share of time / detected / false alarms | "
                     f"{stats[f'time_over_{key}deg']:.1%} / {stats[f'detected_over_{key}deg']:.1%} / "
                     f"{stats[f'false_alarm_{key}deg']:.1%} |")
    lines += ["", "![trace](report_trace.png)", "", "![error CDF](report_error_cdf.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    return stats
