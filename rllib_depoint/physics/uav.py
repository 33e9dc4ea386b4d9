"""Real UAVs: speed and acceleration limits in m/s and m/s^2 at a range from the AUT, GNSS/RTK position
error, wind gusts, and the physical separation between UAVs -- all converted to the degrees the env works
in (``angle = distance / range``, radians; the UAVs fly on a sphere of radius ``range_m`` around the AUT,
in its far field, and every angle here is a small one).

Kinematics (``UAVKinematics.fly``), per UAV and step of ``step_s`` seconds, vectorised over (env, UAV):

1. the controller asks for a displacement ``d`` in the measuring frame (degrees; the frame moves with the
   commanded direction, ``physics.orbit.MovingFrame``); the UAV's autopilot turns it into a desired
   velocity in that frame: ``d / step_s``, capped to the braking speed from which it can still stop within
   ``|d|`` at ``max_accel`` (``v = a (sqrt(dt^2 / 4 + 2 |d| / a) - dt / 2)``, the discrete-time braking
   curve), so it does not overshoot a target it is asked to hold;
2. it adds the commanded direction's own angular velocity (``track_step_deg / step_s``): the physical
   velocity that holds the offset; so the track's rate eats into the speed limit;
3. the change of the physical velocity is limited to ``max_accel * step_s`` (Euclidean over the axes);
4. the physical speed is limited to ``max_speed`` (Euclidean).  Projecting onto the speed ball after the
   acceleration step never breaks the acceleration limit (the projection onto a convex set containing the
   previous velocity is non-expansive);
5. the UAV moves by ``velocity * step_s`` physically, i.e. by that minus the track's step in the frame.

Gusts (``GustModel``): wind gusts displace each UAV from where its autopilot holds it.  The displacement
``g`` (metres per axis) is a first-order Gauss-Markov (Ornstein-Uhlenbeck) process with stationary RMS
``rms_m`` and correlation time ``time_constant_s``, exactly discretised:

    g[k+1] = phi g[k] + rms sqrt(1 - phi^2) w[k],   phi = exp(-step_s / time_constant_s),   w ~ N(0, 1)

with ``g[0] ~ N(0, rms^2)`` (stationary from the start).  It is the position-hold error of a multicopter in
gusty wind: a first-order Dryden gust velocity (correlation time L / V) through a position loop faster than
the gust leaves a displacement of about this form, bounded (a displacement, not an integrated velocity).
The UAV's reported (GNSS) position is where it is, so it includes ``g`` and the next command flies the
UAV back within its limits; the speed and acceleration limits bound the UAV's own commanded motion, and
the gust adds to it.  The GNSS/RTK error itself (``position_error_m``, RMS per axis, white)
is the difference between where the probe is and where the UAV reports it (``noise.position_error_deg``
of the paper's model, here in metres at the range).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def metres_to_deg(distance_m, range_m: float):
    """Angle (degrees) a distance ``distance_m`` subtends at ``range_m`` (small angle: distance / range)."""
    return np.degrees(np.asarray(distance_m, float) / range_m)


def deg_to_metres(angle_deg, range_m: float):
    """Distance (metres) an angle ``angle_deg`` spans at ``range_m`` (inverse of ``metres_to_deg``)."""
    return np.radians(np.asarray(angle_deg, float)) * range_m


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale vectors (..., d) down to Euclidean norm ``limit`` where they exceed it."""
    if not np.isfinite(limit):
        return v
    norm = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return v * np.minimum(1.0, limit / np.maximum(norm, 1e-300))


@dataclass(frozen=True)
class UAVKinematics:
    """Speed- and acceleration-limited UAVs at ``range_m`` from the AUT; see the module docstring.

    range_m: distance from the AUT to the UAVs, metres.
    max_speed_m_s: the UAV's own speed limit (Euclidean over the axes), m/s.
    max_accel_m_s2: its acceleration limit, m/s^2 (``inf``: none).
    step_s: the env's time step, seconds.
    """

    range_m: float
    max_speed_m_s: float
    max_accel_m_s2: float
    step_s: float

    @property
    def max_speed_deg_s(self) -> float:
        return float(metres_to_deg(self.max_speed_m_s, self.range_m))

    @property
    def max_accel_deg_s2(self) -> float:
        return float(metres_to_deg(self.max_accel_m_s2, self.range_m)) if np.isfinite(self.max_accel_m_s2) \
            else float("inf")

    @property
    def max_step_deg(self) -> float:
        """The largest angular displacement in one step, degrees."""
        return self.max_speed_deg_s * self.step_s

    def braking_speed_deg_s(self, distance_deg: np.ndarray) -> np.ndarray:
        """Largest speed (deg/s) from which the UAV still stops within ``distance_deg`` at its
        acceleration limit, in steps of ``step_s`` (``inf`` without an acceleration limit)."""
        a, dt = self.max_accel_deg_s2, self.step_s
        if not np.isfinite(a):
            return np.full(np.shape(distance_deg), np.inf)
        return a * (np.sqrt(dt * dt / 4.0 + 2.0 * np.asarray(distance_deg) / a) - dt / 2.0)

    def fly(self, positions_deg: np.ndarray, velocity_deg_s: np.ndarray, request_deg: np.ndarray,
            track_step_deg: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One step: positions (E, N, d) in the measuring frame, physical velocities (E, N, d) deg/s, the
        requested displacements in the frame (E, N, d) degrees, and the commanded direction's displacement
        this step (d,) degrees (None: a fixed commanded direction).  Returns (new positions in the frame,
        new physical velocities); see the module docstring for the order of the limits."""
        dt = self.step_s
        request = np.asarray(request_deg, float)
        track = np.zeros(request.shape[-1]) if track_step_deg is None else np.asarray(track_step_deg, float)
        dist = np.sqrt(np.sum(request * request, axis=-1, keepdims=True))
        speed = np.minimum(dist / dt, self.braking_speed_deg_s(dist))
        rel_velocity = request * (speed / np.maximum(dist, 1e-300))
        desired = rel_velocity + track / dt
        dv = _clip_norm(desired - velocity_deg_s, self.max_accel_deg_s2 * dt)
        velocity = _clip_norm(velocity_deg_s + dv, self.max_speed_deg_s)
        return positions_deg + velocity * dt - track, velocity


@dataclass(frozen=True)
class GustModel:
    """First-order Gauss-Markov (OU) gust displacement per UAV and axis; ``rms_m`` its stationary RMS,
    ``time_constant_s`` its correlation time (module docstring)."""

    rms_m: float
    time_constant_s: float
    step_s: float

    @property
    def phi(self) -> float:
        """One step's autocorrelation of the displacement, exp(-step_s / time_constant_s)."""
        return float(np.exp(-self.step_s / self.time_constant_s))

    def displacements_m(self, normals: np.ndarray) -> np.ndarray:
        """Gust displacements (..., K, N, d), metres, at K step boundaries of one episode from standard
        normals of the same shape (axis -3 is time): stationary from the first.  The recursion runs as one
        linear filter along the time axis (``scipy.signal.lfilter``), vectorised over everything else."""
        from scipy.signal import lfilter

        z = np.asarray(normals, float)
        x = self.rms_m * np.sqrt(1.0 - self.phi**2) * z
        x[..., 0, :, :] = self.rms_m * z[..., 0, :, :]  # g[0] from the stationary law
        return lfilter([1.0], [1.0, -self.phi], x, axis=-3)  # g[k] = phi g[k-1] + x[k]

    def displacements_deg(self, normals: np.ndarray, range_m: float) -> np.ndarray:
        """The same displacements in degrees at ``range_m``."""
        return metres_to_deg(self.displacements_m(normals), range_m)
