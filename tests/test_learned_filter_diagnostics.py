"""The learned filter's consistency diagnostics on cases with a known answer: a Kalman filter of a random
walk that is the true model (NIS 1, white innovations, nothing a linear filter of its inputs recovers)
and the same filter told a measurement noise 4x too small (NIS well above 1)."""

from __future__ import annotations

import numpy as np
import pytest

from rllib_depoint.learned_filter.diagnostics import autocorrelation, diagnose, lagged


def _episodes(n: int, t_len: int, r_assumed: float, seed: int, q: float = 1e-4, r_true: float = 1e-2) -> dict:
    """Random walk x (variance q per step), match x + N(0, r_true); a scalar Kalman filter assuming
    r_assumed; features laid out as data.feature_names for 1 axis (innovation, match std, prior std,
    correction, posterior std, posterior)."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.standard_normal((n, t_len)) * np.sqrt(q), axis=1)
    z = x + rng.standard_normal((n, t_len)) * np.sqrt(r_true)
    m, p = np.zeros(n), np.full(n, 1.0)
    feats, post = [], []
    for t in range(t_len):  # the filter's recursion over time (vectorised over episodes)
        p_prior = p + q
        k = p_prior / (p_prior + r_assumed)
        innov = z[:, t] - m
        m_new, p = m + k * innov, (1 - k) * p_prior
        feats.append(np.stack([innov, np.full(n, np.sqrt(r_assumed)), np.sqrt(p_prior), m_new - m, np.sqrt(p), m_new], 1))
        m = m_new
        post.append(m)
    return {"features": np.stack(feats, 1), "truth_deg": x[..., None], "tracker_deg": np.stack(post, 1)[..., None]}


def test_consistent_kalman_filter_reads_consistent():
    train, val = _episodes(100, 400, 1e-2, 0), _episodes(60, 400, 1e-2, 1)
    out = diagnose(train, val, start_step=50, lags=3)
    assert out["nis_per_axis"][0] == pytest.approx(1.0, abs=0.05)
    assert all(abs(v) < 0.03 for v in out["innovation_autocorrelation"].values())
    assert abs(out["linear_share_explained"]) < 0.02  # the optimal filter's error is not predictable
    assert abs(out["linear_share_explained_val_halves"]) < 0.05


def test_overconfident_measurement_shows_in_nis():
    train, val = _episodes(100, 400, 2.5e-3, 0), _episodes(60, 400, 2.5e-3, 1)
    out = diagnose(train, val, start_step=50, lags=3)
    assert out["nis_per_axis"][0] > 2.0
    assert out["linear_share_explained"] > 0.02  # a filter of its inputs can undo the wrong gain
    assert out["linear_share_explained_val_halves"] > 0.02


def test_lagged_and_autocorrelation_shapes():
    x = np.arange(12, dtype=float).reshape(1, 6, 2)
    lx = lagged(x, 2)
    assert lx.shape == (1, 6, 6) and np.all(lx[0, 0, 2:] == 0) and np.all(lx[0, 3, 4:] == x[0, 1])
    ac = autocorrelation(np.cumsum(np.random.default_rng(0).standard_normal((4, 500, 1)), axis=1), (1,))
    assert ac[1] > 0.9  # a random walk is strongly correlated at lag 1
