"""Analytic accuracy limits of a scenario, for the tables: the CRB of one step's match and the Riccati
floor of a tracker that filters those matches with the scenario's motion model."""

from __future__ import annotations

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..env.scenario import crb_formation_deg
from ..physics.crb import crb_axis_variance_deg2
from ..physics.kalman import riccati_floor_deg


def centred_formation_deg(env: BatchedDepointEnv) -> np.ndarray:
    """The CRB formation's offsets from the beam (N, d), degrees: centred for an unknown level (symmetric
    up to the optimiser's tolerance), at its off-centre optimum for a calibrated one."""
    offsets = crb_formation_deg(env.cfg, prior_rms_deg=0.0)
    if env.cfg.estimator.gain_offset == "unknown":
        offsets = offsets - offsets.mean(axis=0)
    return offsets


def one_step_crb_axis_var_deg2(env: BatchedDepointEnv) -> np.ndarray:
    """Per-axis CRB (d,), deg^2, of one step's match with the formation on the beam."""
    sc = env.scenario
    return crb_axis_variance_deg2(sc.pattern, sc.noise, centred_formation_deg(env)[None],
                                  np.zeros((1, env.dims)), sc.matcher.known_offset)[0]


def kalman_floor_deg(env: BatchedDepointEnv) -> float:
    """Steady-state RMS error (degrees) of the Kalman-filtered de-pointing when every step's measurement
    has the one-step CRB of the formation on the beam: no tracker with this motion model that measures
    one step at a time this well does better.  (A grid match adds its quantisation on top; an estimator
    that reads the powers themselves is not bound by the grid, so the floor leaves it out.)"""
    return riccati_floor_deg(env.scenario.motion, one_step_crb_axis_var_deg2(env))
