"""``MatchTracker``: a tracker fed each step's pattern match with its variance from the CRB.

The one place where a match becomes a tracker update (the env's Kalman observation, the rollout's
"Kalman on match" column, the Kalman controller and the post-hoc scoring all use it): the variance is the
CRB at the formation that made the match and the de-pointing the tracker predicted for it, capped at the
matcher's window, plus the grid quantisation (``physics.kalman.match_variance_deg2``).
"""

from __future__ import annotations

import numpy as np

from ..crb import crb_axis_variance_deg2
from ..estimator import PatternMatcher
from ..measurement import ProbeNoise
from ..patterns import Pattern


def match_variance_deg2(pattern: Pattern, noise: ProbeNoise, matcher: PatternMatcher, positions_deg,
                        depointing_deg) -> np.ndarray:
    """Variance (..., d), deg^2, of one step's pattern match per axis: the CRB at the formation
    (..., N, d) and de-pointing (..., d), capped at the search half-width squared where the geometry is
    singular (the matcher cannot err by more than its window), plus the grid's quantisation step^2 / 12
    where the match is a grid point (at these noise levels the rounding error is close to uniform; a
    sub-grid refined match, ``matcher.refine``, has none to speak of)."""
    crb = crb_axis_variance_deg2(pattern, noise, positions_deg, depointing_deg, matcher.known_offset,
                                 max_var_deg2=matcher.search_halfwidth_deg**2)
    return crb if matcher.refine else crb + pattern.candidate_step_deg**2 / 12.0


class MatchTracker:
    """``tracker`` (any of this package's: ``update(match, var)``, ``prior_angle_deg``, ``angle_deg``)
    fed matches of ``matcher`` with ``noise``'s CRB variance."""

    def __init__(self, tracker, noise: ProbeNoise, matcher: PatternMatcher):
        self.tracker, self.noise, self.matcher = tracker, noise, matcher

    def reset(self, num_envs: int) -> None:
        self.tracker.reset(num_envs)

    def variance_deg2(self, positions_deg, pattern: Pattern | None = None) -> np.ndarray:
        """Per-axis variance (E, d), deg^2, of a match made at ``positions_deg`` (E, N, d) if the beam is
        where the tracker predicts it (``pattern``: the pattern of that step; default the matcher's)."""
        return match_variance_deg2(self.matcher.pattern if pattern is None else pattern, self.noise, self.matcher,
                                   positions_deg, self.tracker.prior_angle_deg)

    def take(self, match_deg, positions_deg, pattern: Pattern | None = None, powers_db=None) -> np.ndarray:
        """One step: the match (E, d), degrees, made at ``positions_deg`` (E, N, d); returns the gate flags.
        (``powers_db``: the step's powers, which a match-fed tracker does not read: ``PowersTracker``'s
        signature.)"""
        return self.tracker.update(match_deg, self.variance_deg2(positions_deg, pattern))

    def filter_sequence(self, matches_deg, positions_deg, pattern: Pattern | None = None) -> np.ndarray:
        """Filter recorded matches (T, E, d) made at positions (T, E, N, d), degrees, from the prior;
        returns the filtered angles (T, E, d)."""
        matches_deg, positions_deg = np.asarray(matches_deg, float), np.asarray(positions_deg, float)
        self.reset(matches_deg.shape[1])
        out = np.empty_like(matches_deg)
        for t in range(matches_deg.shape[0]):  # a loop over time: each step needs the previous one
            self.take(matches_deg[t], positions_deg[t], pattern)
            out[t] = self.tracker.angle_deg
        return out

    # the tracker's estimates, read through (E, d), degrees / deg^2
    @property
    def angle_deg(self) -> np.ndarray:
        return self.tracker.angle_deg

    @property
    def angle_var_deg2(self) -> np.ndarray:
        return self.tracker.angle_var_deg2

    @property
    def prior_angle_deg(self) -> np.ndarray:
        return self.tracker.prior_angle_deg

    @property
    def prior_angle_var_deg2(self) -> np.ndarray:
        return self.tracker.prior_angle_var_deg2


class PowersTracker(MatchTracker):
    """A tracker that reads each step's raw powers (``particle.PowerParticleTracker``: ``take_powers``) behind
    ``MatchTracker``'s interface, so that the env's observation and anchor take either kind: ``take`` uses the
    powers and the probe positions and ignores the match."""

    def take(self, match_deg, positions_deg, pattern: Pattern | None = None, powers_db=None,
             active: np.ndarray | None = None) -> None:
        """One step: the powers (E, N), dB, at ``positions_deg`` (E, N, d); ``active`` (E,): the envs whose
        powers are taken (``PowerParticleTracker.take_powers``)."""
        if powers_db is None:
            raise ValueError("a powers tracker needs the step's powers (powers_db)")
        self.tracker.take_powers(powers_db, positions_deg, self.matcher.pattern if pattern is None else pattern,
                                 active)
