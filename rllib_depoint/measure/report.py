"""What ``depoint measure`` writes: the de-pointing time series and the COTM report of one session.

* ``depointing.csv`` (and ``.parquet`` with ``--format parquet``): per row the time, the delivered
  measurement (the policy's GRU, or the tracker's estimate where its gate chose that), the pattern match,
  the truth and error where the session has it, and the policy's suggested next UAV positions with
  ``flew_suggested`` (1 where the row's positions are the previous row's suggestion); with a learned filter
  (``measure.learned``) the delivered measurement is the filter's gated estimate, ``tracker_depointing*``
  the Kalman posterior beside it, the suggestions the Kalman controller's formation, and
  ``measurement.json`` / ``report.md`` say which estimator was delivered and why (``estimator``);
* ``report.md``: RMS / p95 / p99 / peak of the measured de-pointing, the time beyond 0.2 deg and 0.5 deg, and
  against the truth the error figures and the threshold detection of ``experiments/report.py``;
* ``depointing.png``: the measured (and true) de-pointing over time and the UAVs' recorded and suggested
  positions.

Rows before ``settle_rows`` (default: the scenario's ``reward.start_step`` + 1, the steps ``evaluate``
scores: the formation is still settling) are in the series but not in the figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..experiments.report import THRESHOLDS_DEG, measurement_statistics
from .format import AXES, angle_columns, position_columns

SUGGESTED = "suggested (the session flew another path)"


def series_columns(result: dict, truth) -> dict[str, np.ndarray]:
    t, n, d = result["next_positions_deg"].shape
    cols = {"time_s": result["time_s"], "row": np.arange(t)}
    for j, c in enumerate(angle_columns("depointing", d)):
        cols[c] = result["estimate_deg"][:, j]
    for j, c in enumerate(angle_columns("match", d)):
        cols[c] = result["match_deg"][:, j]
    if "tracker_deg" in result:  # a learned filter measured: its base's posterior beside it
        for j, c in enumerate(angle_columns("tracker_depointing", d)):
            cols[c] = result["tracker_deg"][:, j]
    if truth is not None:
        for j, c in enumerate(angle_columns("true_depointing", d)):
            cols[c] = truth[:, j]
        cols["error_deg"] = np.linalg.norm(result["estimate_deg"] - truth, axis=-1)
    for k, c in enumerate(position_columns(n, d)):
        cols[f"suggested_next_{c}"] = result["next_positions_deg"].reshape(t, -1)[:, k]
    cols["flew_suggested"] = result["flew_suggested"].astype(int)
    return cols


def write_series(out: Path, result: dict, truth, parquet: bool = False) -> list[Path]:
    import csv

    cols = series_columns(result, truth)
    names = list(cols)
    paths = [Path(out) / "depointing.csv"]
    with paths[0].open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for i in range(len(cols["time_s"])):
            w.writerow([repr(int(cols[c][i])) if c in ("row", "flew_suggested") else repr(float(cols[c][i]))
                        for c in names])
    if parquet:
        import pyarrow as pa
        import pyarrow.parquet as pq

        paths.append(Path(out) / "depointing.parquet")
        pq.write_table(pa.table({c: np.asarray(v) for c, v in cols.items()}), paths[-1])
    return paths


def figures(result: dict, truth, settle_rows: int, step_s: float) -> dict:
    """The report's figures (degrees, seconds, shares) over rows >= ``settle_rows``."""
    keep = np.arange(result["time_s"].size) >= settle_rows
    mag = np.linalg.norm(result["estimate_deg"][keep], axis=-1)
    out = {"rows_counted": int(keep.sum()), "settle_rows": int(settle_rows),
           "rms_deg": float(np.sqrt(np.mean(mag**2))), "p95_deg": float(np.percentile(mag, 95)),
           "p99_deg": float(np.percentile(mag, 99)), "peak_deg": float(mag.max())}
    for th in THRESHOLDS_DEG:
        key = f"{th:g}".replace(".", "p")
        out[f"share_beyond_{key}deg"] = float((mag > th).mean())
        out[f"time_beyond_{key}deg_s"] = float((mag > th).sum() * step_s)
    if truth is not None:
        trace = {"steps": np.arange(truth.shape[0]), "true_deg": truth[None], "estimate_deg": result["estimate_deg"][None]}
        out["truth"] = measurement_statistics(trace, settle_rows)
        true_mag = np.linalg.norm(truth[keep], axis=-1)
        out["truth"].update(true_rms_deg=float(np.sqrt(np.mean(true_mag**2))), true_peak_deg=float(true_mag.max()))
    flew = result["flew_suggested"][1:]
    out["rows_flown_as_suggested"] = int(flew.sum())
    out["suggestions_followed"] = bool(flew.all())
    return out


def _plot(result: dict, positions, truth, path: Path, title: str, followed: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, d = result["time_s"], result["estimate_deg"].shape[1]
    fig, axes = plt.subplots(2, d, figsize=(8 * d, 6.4), squeeze=False, sharex=True)
    for j, ax_name in enumerate(a.strip("_") or "angle" for a in AXES[d]):
        ax = axes[0, j]
        if truth is not None:
            ax.plot(t, truth[:, j], "k", lw=1.4, label="true de-pointing")
        ax.plot(t, result["estimate_deg"][:, j], "r", lw=0.9, label="measured")
        for th in THRESHOLDS_DEG:
            ax.axhline(th, color="grey", lw=0.6, ls=":")
            ax.axhline(-th, color="grey", lw=0.6, ls=":")
        ax.set_ylabel(f"de-pointing {ax_name} [deg]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
        ax = axes[1, j]
        for i in range(positions.shape[1]):
            line, = ax.plot(t, positions[:, i, j], lw=0.9, label=f"UAV {i} recorded")
            ax.plot(t[1:], result["next_positions_deg"][:-1, i, j], lw=0.7, ls="--", color=line.get_color(),
                    label=f"UAV {i} {'suggested' if followed else SUGGESTED}")
        ax.set_ylabel(f"UAV position {ax_name} [deg]")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=6, ncol=2)
    axes[0, 0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pct(share: float) -> str:
    """A share as a percentage; n/a where it has no cases (e.g. false alarms when the truth is always over)."""
    return "n/a" if np.isnan(share) else f"{share:.1%}"


def write_report(out: Path, session, result: dict, mp, settle_rows: int, parquet: bool = False) -> dict:
    """Series, figures (``measurement.json``), ``report.md`` and the plot into ``out``; returns the figures."""
    out = Path(out)
    write_series(out, result, session.truth_deg, parquet)
    figs = figures(result, session.truth_deg, settle_rows, mp.cfg.motion.step_s)
    figs.update(session=str(session.path), policy=mp.source, label=mp.label, notes=session.notes)
    if "estimator" in result:
        figs["estimator"] = result["estimator"]
    (out / "measurement.json").write_text(json.dumps(figs, indent=2))
    title = f"{session.name}: {mp.label}"
    _plot(result, session.positions, session.truth_deg, out / "depointing.png", title, figs["suggestions_followed"])
    t = session.time_s
    lines = [f"# COTM de-pointing report: {session.name}", "",
             f"Session `{session.path}` ({session.meta.get('source', 'recorded')}, AUT {session.meta['aut']}, "
             f"{session.n_uavs} UAVs, {session.dims}D, {t.size} rows, {t[0]:g}-{t[-1]:g} s); measured by "
             f"`{mp.source}` ({mp.label}), the chain of `depoint evaluate` (matcher, Kalman tracker, GRU, gate). "
             f"Figures over rows >= {settle_rows} ({figs['rows_counted']} rows; earlier rows: the formation "
             f"settling).", ""]
    if "estimator" in result:
        e = result["estimator"]
        lines += [f"Estimator: **{e['name']}**, {e['why']}; the UAVs flew {e['formation']} (every row within "
                  f"{e['formation_tol_deg']:g} deg of the previous row's suggestion; `tracker_depointing*` in "
                  f"depointing.csv is the Kalman posterior).", ""]
    lines += ["| measured de-pointing | value |", "|---|---|",
             f"| RMS / p95 / p99 / peak | {figs['rms_deg']:.4f}° / {figs['p95_deg']:.4f}° / {figs['p99_deg']:.4f}° / "
             f"{figs['peak_deg']:.4f}° |"]
    for th in THRESHOLDS_DEG:
        key = f"{th:g}".replace(".", "p")
        lines.append(f"| time beyond {th:g}° | {figs[f'time_beyond_{key}deg_s']:.1f} s "
                     f"({figs[f'share_beyond_{key}deg']:.1%}) |")
    if "truth" in figs:
        tr = figs["truth"]
        lines += ["", "Against the session's truth (simulated):", "", "| figure | value |", "|---|---|",
                  f"| error RMS / p95 / p99 / peak | {tr['rms_error_deg']:.4f}° / {tr['p95_error_deg']:.4f}° / "
                  f"{tr['p99_error_deg']:.4f}° / {tr['peak_error_deg']:.4f}° |",
                  f"| true de-pointing RMS / peak | {tr['true_rms_deg']:.4f}° / {tr['true_peak_deg']:.4f}° |"]
        for th in THRESHOLDS_DEG:
            key = f"{th:g}".replace(".", "p")
            lines.append(f"| true > {th:g}°: share of time / detected / false alarms | {_pct(tr[f'time_over_{key}deg'])} "
                         f"/ {_pct(tr[f'detected_over_{key}deg'])} / {_pct(tr[f'false_alarm_{key}deg'])} |")
    n_sugg = t.size - 1
    lines += ["", "Suggested next positions (`suggested_next_*` in depointing.csv): where the "
              + ("learned filter's formation" if "estimator" in result else "policy") + " would send the "
              "UAVs after each row. " + (f"The session flew them on all {n_sugg} steps." if figs["suggestions_followed"]
                                         else f"Labelled {SUGGESTED}: its positions are the suggestion on "
                                              f"{figs['rows_flown_as_suggested']} of {n_sugg} steps.")]
    if session.notes:
        lines += ["", "Data notes:", ""] + [f"- {note}" for note in session.notes]
    lines += ["", "![de-pointing](depointing.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    return figs
