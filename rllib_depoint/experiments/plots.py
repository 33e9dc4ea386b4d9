"""Matplotlib figures (PNG): measurement traces, error CDFs, formations, learning curves."""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

from ..physics.orbit import aut_azel_deg, azel_deg

matplotlib.use("Agg")  # headless: runs on CI and clusters
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)  # figures are made in loops (rows x seeds): free each one
    return path


def plot_trace(trace: dict, path: str | Path, episode: int = 0, title: str = "") -> Path:
    """True vs measured de-pointing over one episode (axis 0), with UAV positions."""
    path = Path(path)
    true = trace["true_deg"][episode]
    est = trace["estimate_deg"][episode]
    pos = trace["positions_deg"][episode]
    steps = trace["steps"]
    dims = true.shape[-1]
    fig, axes = plt.subplots(dims, 1, figsize=(8, 3.2 * dims), squeeze=False, sharex=True)
    for axis in range(dims):
        ax = axes[axis, 0]
        for n in range(pos.shape[1]):
            ax.plot(steps, pos[:, n, axis], lw=0.8, alpha=0.5, label=f"UAV {n}")
        ax.plot(steps, true[:, axis], "k", lw=1.5, label="true de-pointing")
        ax.plot(steps, est[:, axis], "r", lw=0.8, label="measured (pattern match)")
        ax.set_ylabel(f"axis {axis} [deg]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("step")
    if title:
        axes[0, 0].set_title(title)
    return _save(fig, path)


def plot_error_cdf(errors_by_label: dict[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    """Empirical CDF of the absolute de-pointing measurement error, one curve per controller."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, err in errors_by_label.items():
        e = np.sort(np.abs(np.ravel(err)))
        ax.plot(e, np.arange(1, e.size + 1) / e.size, label=label)
    ax.set_xscale("log")
    ax.set_xlabel("|measurement error| [deg]")
    ax.set_ylabel("CDF")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_learning_curves(curves: dict, path: str | Path, title: str = "", references: dict | None = None) -> Path:
    """Reward and de-pointing RMSE against episodes (paper Fig. 4 / Fig. 6 style).

    ``curves`` maps a label to one run's metric rows or to a list of runs (seeds): each seed is drawn
    thin, their mean thick.  The RMSE panel shows both measurements the training produces: the per-step
    match (solid; what the reward scores) and the GRU's (dashed), and, from ``references`` (see
    ``references.reference_levels``), the static, follow and Kalman levels and the Kalman floor of the same
    scenario as horizontal lines, so that a curve that stays flat shows what it is level with.
    """
    path = Path(path)
    fig, (ax_r, ax_e) = plt.subplots(1, 2, figsize=(11, 4))

    def draw(ax, runs, key, color, style, label):
        for runs_rows in runs:
            ax.plot([r["episodes"] for r in runs_rows], [r.get(key, np.nan) for r in runs_rows], color=color,
                    ls=style, lw=0.7, alpha=0.4)
        n = min(len(r) for r in runs) if runs else 0
        if n:
            ep = np.mean([[r["episodes"] for r in rr[:n]] for rr in runs], axis=0)
            values = np.array([[r.get(key, np.nan) for r in rr[:n]] for rr in runs], float)
            if np.isfinite(values).any():
                with warnings.catch_warnings():  # episodes before the first GRU value: all-NaN columns
                    warnings.simplefilter("ignore", RuntimeWarning)
                    mean = np.nanmean(values, axis=0)
                ax.plot(ep, mean, color=color, ls=style, lw=2, label=label)

    for i, (label, runs) in enumerate(curves.items()):
        if runs and isinstance(runs[0], dict):
            runs = [runs]
        color = f"C{i}"
        seeds = f" ({len(runs)} seed{'s' if len(runs) > 1 else ''})"
        draw(ax_r, runs, "episode_return_mean", color, "-", label + seeds)
        draw(ax_e, runs, "depointing_rmse_deg", color, "-", f"{label}: match")
        draw(ax_e, runs, "gru_rmse_deg", color, "--", f"{label}: GRU")
    for j, (key, name) in enumerate((("static", "static sensors"), ("follow", "follow (match)"),
                                     ("kalman", "Kalman tracker"), ("floor", "Kalman floor"))):
        level = (references or {}).get(key)
        if level is not None and np.isfinite(level):
            ax_e.axhline(level, color="0.3", ls=(0, (1, 1 + j)), lw=1.0, label=f"{name} {level:.4f}")
    ax_r.set_xlabel("episodes")
    ax_r.set_ylabel("episode return")
    ax_e.set_xlabel("episodes")
    ax_e.set_ylabel("de-pointing RMSE [deg]")
    ax_e.set_yscale("log")
    for ax in (ax_r, ax_e):
        ax.grid(alpha=0.3, which="both")
    ax_r.legend(fontsize=8)
    ax_e.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_formation(trace: dict, path: str | Path, episode: int = 0, every: int = 50, title: str = "") -> Path:
    """UAV positions around the true beam over an episode, in the beam's frame (paper Fig. 5 style, 2D)."""
    path = Path(path)
    true = trace["true_deg"][episode]
    pos = trace["positions_deg"][episode]
    rel = pos - true[:, None, :]
    fig, ax = plt.subplots(figsize=(5, 5))
    for n in range(rel.shape[1]):
        y = rel[:, n, 1] if rel.shape[-1] > 1 else np.zeros(rel.shape[0])
        ax.plot(rel[:, n, 0], y, lw=0.6, alpha=0.5, color=f"C{n}")
        ax.scatter(rel[::every, n, 0], y[::every], s=8, color=f"C{n}", label=f"UAV {n}")
    ax.scatter([0], [0], marker="+", s=120, color="k", label="beam axis")
    ax.set_xlabel("az offset from beam [deg]")
    ax.set_ylabel("el offset from beam [deg]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_formation_on_track(trace: dict, scenario, path: str | Path, episode: int = 0, every: int = 100,
                            title: str = "") -> Path:
    """One episode's formation against the moving beam (issue 10), for a scenario with a track: left, the
    sky (a satellite pass: zenith-centred, x = (90 - el) sin az, y = (90 - el) cos az, degrees; an ESA scan:
    the array frame's (az, el)) with the commanded track, the true beam and the UAVs every ``every`` steps;
    right, the same episode in the moving measuring frame (axis 0 along-track): each UAV's offset and the
    true and measured de-pointing."""
    path = Path(path)
    frame = scenario.beyond.frame
    sky_is_site = scenario.beyond.site_azel_deg is not None
    true = trace["true_deg"][episode]
    est = trace["estimate_deg"][episode]
    pos = trace["positions_deg"][episode]
    steps = np.asarray(trace["steps"])
    d = true.shape[-1]

    def pad(x):
        return x if d == 2 else np.concatenate([x, np.zeros(x.shape[:-1] + (1,))], axis=-1)

    def sky(vectors):
        if sky_is_site:
            ae = azel_deg(vectors)
            r = 90.0 - ae[..., 1]
            a = np.radians(ae[..., 0])
            return np.stack([r * np.sin(a), r * np.cos(a)], -1)
        return aut_azel_deg(vectors)

    ks = np.minimum(steps + 1, frame.n_steps)  # the step boundary each recorded step ends at
    commanded = sky(frame.c)
    beam = np.array([sky(frame.offsets_to_vectors(pad(true[i]), k)) for i, k in enumerate(ks)])
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    ax.plot(commanded[:, 0], commanded[:, 1], "k--", lw=0.8, label="commanded direction")
    ax.plot(beam[:, 0], beam[:, 1], "k", lw=1.0, alpha=0.6, label="true beam")
    for i in range(0, len(ks), every):
        p = np.array([sky(frame.offsets_to_vectors(pad(pos[i, n]), ks[i])) for n in range(pos.shape[1])])
        ring = np.vstack([p, p[:1]])
        ax.plot(ring[:, 0], ring[:, 1], color="C0", lw=0.8, alpha=0.7)
        ax.scatter(p[:, 0], p[:, 1], s=10, color=[f"C{n + 1}" for n in range(p.shape[0])], zorder=3)
        ax.scatter(beam[i, 0], beam[i, 1], marker="+", s=60, color="k", zorder=4)
    if sky_is_site:
        ax.set_xlabel("(90 - el) sin(az) [deg]  (east)")
        ax.set_ylabel("(90 - el) cos(az) [deg]  (north)")
    else:
        ax.set_xlabel("array frame azimuth [deg]")
        ax.set_ylabel("array frame elevation [deg]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"sky: formation every {every * scenario.cfg.motion.step_s:g} s")
    for n in range(pos.shape[1]):
        ax2.plot(steps, pos[:, n, 0], lw=0.7, alpha=0.7, color=f"C{n + 1}", label=f"UAV {n} (axis 0)")
    ax2.plot(steps, true[:, 0], "k", lw=1.2, label="true de-pointing (axis 0)")
    ax2.plot(steps, est[:, 0], "r", lw=0.5, alpha=0.7, label="measured (match)")
    ax2.set_xlabel("step")
    ax2.set_ylabel("offset from the commanded direction, along-track [deg]")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, ncol=2)
    ax2.set_title("moving frame")
    if title:
        fig.suptitle(title)
    return _save(fig, path)
