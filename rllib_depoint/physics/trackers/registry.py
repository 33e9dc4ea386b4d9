"""The trackers by name, with the parameters each is tuned over (``evaluation.tracker_baselines``).

Parameters are relative to the scenario's tracker motion model (``motion.DepointingMotion``: the exact one
for the paper's motion, the moment-matched random-acceleration model for a vehicle), so one grid serves
every scenario:

* ``kalman``: the scenario's random-acceleration Kalman filter, nothing to tune (today's tracker);
* ``kalman_scaled``: its process noise times ``q_scale``;
* ``cv``: constant velocity, white acceleration of spectral density ``q_scale`` x the motion's
  (``accel_sigma_deg_s2``^2, what drives the random-acceleration model);
* ``singer``: Gauss-Markov acceleration with time constant ``tau_s`` and RMS ``sigma_scale`` x
  sigma_a / sqrt(2 tau) (at 1 its low-frequency power equals the random-acceleration model's);
* ``imm``: an IMM of the random-acceleration model at process-noise scales ``q_scales`` (2 or 3 levels),
  staying in a mode with probability ``stay``;
* ``bayes_powers``: the particle filter on the raw powers (``particle``) with the random-acceleration
  model at ``q_scale``, the unknown level new every step (``level_memory`` 0) or one per episode (1),
  ``n_particles`` (default ``N_PARTICLES``; a row's stored parameters may name more) and ``roughening`` (the
  regularised resampling's kernel, 0: off; ``particle``) where a row's tuning names them;
* ``vehicle_imm`` (a model-based limit, ``LIMITS``): the IMM over a land vehicle's own modes
  (``vehicle_imm``), its parameters the scenario's vehicle model (``evaluation.tracker_baselines.limit_params``), not tuned;
* ``ship_oscillators`` (a model-based limit): the Kalman filter of a ship's roll/pitch oscillator comb
  with the motion's own mixing into de-pointing (``ship_oscillators``), from the scenario, not tuned.
"""

from __future__ import annotations

import itertools
import math

from ..kalman import DepointingKalmanFilter
from ..measurement import ProbeNoise
from ..motion import DepointingMotion
from ..vehicle import LandVehicleMotion, ShipMotion
from .imm import IMMTracker, switching_matrix
from .kalman import LinearKalmanTracker
from .models import constant_velocity, random_acceleration, singer
from .particle import PowerParticleTracker

#: particles of ``bayes_powers`` (fixed, not tuned: more is only slower)
N_PARTICLES = 1000

#: the candidates each tracker is tuned over on validation episodes
GRIDS: dict[str, dict[str, list]] = {
    "kalman": {},
    "kalman_scaled": {"q_scale": [0.25, 0.5, 2.0, 4.0, 16.0, 64.0]},
    "cv": {"q_scale": [0.25, 1.0, 4.0, 16.0, 64.0, 256.0]},
    "singer": {"tau_s": [0.5, 2.0, 8.0], "sigma_scale": [1.0, 4.0, 16.0]},
    "imm": {"q_scales": [[0.05, 16.0], [0.05, 256.0], [0.01, 64.0], [0.01, 1.0, 64.0], [0.05, 1.0, 256.0]],
            "stay": [0.95, 0.99]},
    "bayes_powers": {"q_scale": [0.25, 1.0, 4.0], "level_memory": [0.0, 1.0]},
}
#: trackers that read the probes' powers rather than the match
READS_POWERS = {"bayes_powers"}
NAMES = tuple(GRIDS)
#: the model-based limits (a column, not competitors): given the scenario's true vehicle dynamics
#: (``evaluation.tracker_baselines.limit_params``), nothing tuned; kept out of ``NAMES`` so that no baseline list tunes them
LIMITS = ("vehicle_imm", "ship_oscillators")


def check_name(name: str) -> str:
    if name not in GRIDS and name not in LIMITS:
        raise ValueError(f"unknown tracker {name!r}; allowed: {', '.join(NAMES + LIMITS)}")
    return name


def candidates(name: str) -> list[dict]:
    """Every parameter combination of ``name``'s grid (one empty dict for a tracker with none)."""
    if check_name(name) in LIMITS:
        raise ValueError(f"{name} takes its parameters from the scenario (limit_params), it is not tuned")
    grid = GRIDS[name]
    keys = list(grid)
    return [dict(zip(keys, values)) for values in itertools.product(*(grid[k] for k in keys))]


def build_tracker(name: str, motion: DepointingMotion, num_envs: int, params: dict | None = None,
                  noise: ProbeNoise | None = None, known_offset: bool = False, seed: int = 0):
    """A tracker of ``motion.dims`` axes for ``num_envs`` envs with ``params`` (``candidates``)."""
    p, d = dict(params or {}), motion.dims
    check_name(name)
    if name == "kalman":
        return DepointingKalmanFilter(motion, num_envs)
    if name == "kalman_scaled":
        return LinearKalmanTracker(random_acceleration(motion, p["q_scale"]), d, num_envs)
    if name == "cv":
        return LinearKalmanTracker(constant_velocity(motion, p["q_scale"] * motion.accel_sigma_deg_s2**2), d,
                                   num_envs)
    if name == "singer":
        tau = float(p["tau_s"])
        sigma = p["sigma_scale"] * motion.accel_sigma_deg_s2 / math.sqrt(2.0 * tau)
        return LinearKalmanTracker(singer(motion, tau, sigma), d, num_envs)
    if name == "vehicle_imm":
        # lazy: the vehicle IMM tracker (~6 ms), only for land-vehicle motion
        from .vehicle_imm import VehicleIMMTracker

        if not isinstance(p.get("vehicle"), LandVehicleMotion):
            raise ValueError("vehicle_imm needs the scenario's land vehicle model: params evaluation.tracker_baselines.limit_params(cfg)")
        return VehicleIMMTracker(p["vehicle"], num_envs)
    if name == "ship_oscillators":
        # lazy: the ship tracker (~3 ms), only for ship motion
        from .ship_oscillators import ShipOscillatorTracker

        if not isinstance(p.get("vehicle"), ShipMotion):
            raise ValueError("ship_oscillators needs the scenario's ship model: params evaluation.tracker_baselines.limit_params(cfg)")
        return ShipOscillatorTracker(p["vehicle"], num_envs)
    if name == "imm":
        models = [random_acceleration(motion, s) for s in p["q_scales"]]
        return IMMTracker(models, switching_matrix(len(models), p["stay"]), d, num_envs)
    if noise is None:
        raise ValueError("bayes_powers needs the probe noise model")
    return PowerParticleTracker(random_acceleration(motion, p["q_scale"]), d, noise, known_offset, num_envs,
                                int(p.get("n_particles", N_PARTICLES)), seed, float(p.get("level_memory", 0.0)),
                                float(p.get("roughening", 0.0)))
