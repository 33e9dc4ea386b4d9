"""What every Gaussian tracker of this package shares: the state's first component is the de-pointing
angle (degrees), ``mean``/``cov`` the posterior given every match so far and ``prior_mean``/``prior_cov``
the prediction for the next match; one step is ``correct`` (take the match) then ``predict``.  The Kalman
filter, the IMM and the ship's oscillator comb differ only in those two methods."""

from __future__ import annotations

import numpy as np


class GaussianTracker:
    """Mixin: the angle accessors and the step of a tracker with ``mean``, ``cov``, ``prior_mean``,
    ``prior_cov`` arrays of shape (E, d, n) / (E, d, n, n) (or (E, n) / (E, n, n) with the angle first)."""

    @property
    def angle_deg(self) -> np.ndarray:
        """Filtered de-pointing (E, d), degrees: the estimate given every match up to this step."""
        return self.mean[..., 0]

    @property
    def angle_var_deg2(self) -> np.ndarray:
        """Posterior variance (E, d) of the filtered angle, deg^2."""
        return self.cov[..., 0, 0]

    @property
    def prior_angle_deg(self) -> np.ndarray:
        """Predicted de-pointing (E, d), degrees, for the next match (before it is seen)."""
        return self.prior_mean[..., 0]

    @property
    def prior_angle_var_deg2(self) -> np.ndarray:
        """Variance (E, d) of the predicted angle, deg^2."""
        return self.prior_cov[..., 0, 0]

    def correct(self, match_deg, var_deg2) -> np.ndarray:  # pragma: no cover - each tracker defines it
        raise NotImplementedError

    def predict(self) -> None:  # pragma: no cover - each tracker defines it
        raise NotImplementedError

    def step(self, match_deg, var_deg2) -> np.ndarray:
        """``correct`` then ``predict``; returns per env whether the match lay inside the gate."""
        ok = self.correct(match_deg, var_deg2)
        self.predict()
        return ok

    def update(self, match_deg, var_deg2) -> np.ndarray:
        """The historic name (``DepointingKalmanFilter.update``): take the match and predict."""
        return self.step(match_deg, var_deg2)
