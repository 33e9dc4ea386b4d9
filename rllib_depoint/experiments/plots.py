"""Matplotlib figures (PNG): measurement traces, error CDFs, formations, learning curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: runs on CI and clusters
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
