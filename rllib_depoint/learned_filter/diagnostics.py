"""Why the learned filter gains or ties on a row: is the Kalman tracker's model consistent with the data,
and is its error predictable from the filter's inputs?  Computed on the cached training / validation data
of ``depoint filter train`` (never on test episodes).

* **NIS** (normalised innovation squared, per axis): innovation^2 / (prior variance + the match's CRB
  variance). 1 when the tracker's motion and measurement model are right; above 1 the tracker trusts
  its model or the match too much.
* **innovation autocorrelation** at a few lags (normalised innovations, pooled over episodes): 0 for a
  consistent filter; structure here is motion the model does not describe.
* **the tracker's error** (truth - posterior): its RMS, and the share of its variance a linear (ridge)
  regression on the step's inputs and their last ``lags`` values explains on the validation episodes,
  fitted on the training episodes: what even a linear filter of the inputs would recover; and the same
  fitted on half the validation episodes and scored on the other half (the training data's exploration
  residual and random starts shift the inputs' distribution, which a linear fit extrapolates badly).

    python -m rllib_depoint.learned_filter.diagnostics TRAIN.npz VAL.npz [--start-step 50]
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def _split_features(x: np.ndarray, d: int) -> dict[str, np.ndarray]:
    """The feature groups of ``data.feature_names`` that the checks read (first d columns each)."""
    return {"innovation": x[..., 0:d], "match_std": x[..., d:2 * d], "prior_std": x[..., 2 * d:3 * d]}


def nis_per_axis(x: np.ndarray, d: int, rows: np.ndarray) -> np.ndarray:
    """Mean NIS (d,) over the scored rows of episodes (n, T, F)."""
    g = _split_features(x[:, rows], d)
    s2 = g["prior_std"] ** 2 + g["match_std"] ** 2
    return np.mean(g["innovation"] ** 2 / np.maximum(s2, 1e-30), axis=(0, 1))


def autocorrelation(z: np.ndarray, lags) -> dict[int, float]:
    """Autocorrelation of z (n, T, d) at ``lags``, pooled over episodes and axes (mean removed per episode)."""
    z = z - z.mean(axis=1, keepdims=True)
    var = float(np.mean(z**2))
    return {int(k): float(np.mean(z[:, k:] * z[:, :-k]) / var) if var > 0 else 0.0 for k in lags}


def lagged(x: np.ndarray, lags: int) -> np.ndarray:
    """(n, T, F) -> (n, T, F (lags + 1)): each step's inputs beside its last ``lags`` (zeros before step 0)."""
    cols = [x]
    for k in range(1, lags + 1):
        cols.append(np.concatenate([np.zeros_like(x[:, :k]), x[:, :-k]], axis=1))
    return np.concatenate(cols, axis=-1)


def linear_share(train: dict, val: dict, rows: np.ndarray, lags: int = 5, ridge: float = 1e-3) -> float:
    """Share of the validation episodes' tracker-error variance a ridge regression on the lagged inputs
    (fitted on the training episodes) removes: 1 - MSE(residual after) / MSE(tracker error)."""
    def design(data):
        x = lagged(data["features"].astype(np.float64), lags)[:, rows]
        y = (data["truth_deg"] - data["tracker_deg"]).astype(np.float64)[:, rows]
        return x.reshape(-1, x.shape[-1]), y.reshape(-1, y.shape[-1])

    xt, yt = design(train)
    mean, std = xt.mean(0), xt.std(0)
    std = np.where(std > 1e-12, std, 1.0)
    a = np.hstack([(xt - mean) / std, np.ones((len(xt), 1))])
    w = np.linalg.solve(a.T @ a + ridge * len(a) * np.eye(a.shape[1]), a.T @ yt)
    xv, yv = design(val)
    pred = np.hstack([(xv - mean) / std, np.ones((len(xv), 1))]) @ w
    return float(1.0 - np.mean((yv - pred) ** 2) / np.mean(yv**2))


def diagnose(train: dict, val: dict, start_step: int = 50, lags: int = 5, max_train_episodes: int = 200) -> dict:
    """The checks above; ``train`` / ``val``: ``data.collect`` dicts. Rows: row k is step k - 1's match."""
    d = val["truth_deg"].shape[-1]
    t_len = val["features"].shape[1]
    rows = np.arange(t_len) - 1 >= start_step
    g = _split_features(val["features"][:, rows], d)
    norm_innov = g["innovation"] / np.sqrt(g["prior_std"] ** 2 + g["match_std"] ** 2)
    err = (val["truth_deg"] - val["tracker_deg"])[:, rows]
    small = {k: v[:max_train_episodes] for k, v in train.items()}
    return {
        "nis_per_axis": [round(float(v), 3) for v in nis_per_axis(val["features"], d, rows)],
        "innovation_autocorrelation": {k: round(v, 3) for k, v in autocorrelation(norm_innov, (1, 2, 5, 10)).items()},
        "tracker_error_rms_deg": float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))),
        "tracker_error_autocorrelation": {k: round(v, 3) for k, v in autocorrelation(err, (1, 5, 20, 50)).items()},
        "linear_share_explained": round(linear_share(small, val, rows, lags), 3),
        "linear_share_explained_val_halves": round(linear_share({k: v[0::2] for k, v in val.items()},
                                                                {k: v[1::2] for k, v in val.items()}, rows, lags), 3),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("train_npz")
    p.add_argument("val_npz")
    p.add_argument("--start-step", type=int, default=50)
    p.add_argument("--lags", type=int, default=5)
    args = p.parse_args(argv)
    with np.load(args.train_npz) as zt, np.load(args.val_npz) as zv:
        train, val = {k: zt[k] for k in zt.files}, {k: zv[k] for k in zv.files}
    print(json.dumps(diagnose(train, val, args.start_step, args.lags), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
