"""De-pointing driven by the vehicle: a ship's roll and pitch, a land vehicle's turns and bumps, seen
through the antenna's tracking loop.

The vehicle's attitude disturbance (roll, pitch, yaw; small angles, degrees) moves a platform-fixed beam
by ``omega x b`` (``omega`` the rotation vector in the vehicle frame: x forward, y to port, z up; ``b`` the
line of sight at relative bearing ``los_azimuth_deg`` from the bow towards port and elevation
``los_elevation_deg``).  Its components along the cross-elevation and elevation axes of the line of sight
(``attitude_matrix``) are what the antenna's tracking loop has to remove; the de-pointing is what it
leaves (``TrackingLoop``): the loop's error response to the disturbance,

    order 1 (a type-1 loop, bandwidth f_c):          E(s) = s / (s + w_c),                 w_c = 2 pi f_c
    order 2 (a type-2 PI loop, f_n, damping zeta):   E(s) = s^2 / (s^2 + 2 zeta w_n s + w_n^2)

discretised with the bilinear transform and run over the episode after a burn-in (``burn_in_s``), so the
loop is in its steady state when the episode starts.  A 2D scenario measures (cross-elevation,
elevation); a 1D scenario one of them (``axis``).

Ship (``ShipMotion``): roll and pitch (and optionally yaw) as sinusoids of the sea state's amplitude and the
vessel's periods, with a random phase per episode; ``components > 1`` makes the sea irregular: each degree
of freedom is a sum of that many sinusoids with periods spread uniformly within +-``period_spread`` of the
nominal and random phases, amplitudes ``A / sqrt(components)`` (the same RMS, A / sqrt(2), as the regular
sea).  ``SEA_STATES``: roll/pitch amplitudes per sea state for a mid-size vessel -- illustrative values
(vessel response depends on the hull, heading and speed; the sea-state tables give wave heights, not
attitudes); a scenario may give the amplitudes directly.

Land vehicle (``LandVehicleMotion``): turns and bumps.  Turns arrive at ``turns_per_min`` on average,
one at a time (the straight stretch between two is exponential); each holds a yaw rate of +-``turn_rate_deg_s`` for ``turn_duration_s``, smoothed by a
first-order steering lag (``steering_time_s``), and the yaw is its integral: a ramp the loop has to follow
(a type-1 loop lags it by rate / w_c, a type-2 loop catches up after a transient).  Bumps arrive as a
Poisson process (``bumps_per_s``); each excites the suspension, a damped oscillator (``bump_freq_hz``,
``bump_damping``), with a peak attitude ~ N(0, ``bump_amplitude_deg``^2) split between pitch and roll at a
random angle.  Both are heavy-tailed, non-Gaussian disturbances: the Kalman tracker's linear
random-acceleration model is only moment-matched to them (``moment_matched_motion``), which is exactly
where a learned measurement may beat the linear filter.

Randomness: each episode's phases, arrival times and amplitudes come from a fixed number of uniforms and
normals (``n_uniform``, ``n_normal``) that the env draws from the episode's own stream (``vehicle``), so the
trajectory is a function of the episode seed alone.  Everything is vectorised over episodes; the only
loops are over the few sinusoid components and event slots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import cont2discrete, lfilter

from .motion import DepointingMotion

#: sea state -> (roll amplitude, pitch amplitude), degrees (single amplitude): an illustrative mid-size
#: vessel, see the module docstring
SEA_STATES = {1: (0.5, 0.2), 2: (2.0, 0.8), 3: (4.0, 1.5), 4: (8.0, 3.0), 5: (12.0, 4.0), 6: (18.0, 6.0)}


def attitude_matrix(los_azimuth_deg: float, los_elevation_deg: float) -> np.ndarray:
    """M (2, 3): (cross-elevation, elevation) de-pointing of a platform-fixed beam per unit (roll, pitch,
    yaw) rotation of the vehicle, small angles (``(omega x b) . e_axis``)."""
    a, e = math.radians(los_azimuth_deg), math.radians(los_elevation_deg)
    b = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    e_xel = np.array([-math.sin(a), math.cos(a), 0.0])
    e_el = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    cols = [np.cross(axis, b) for axis in np.eye(3)]
    return np.array([[c.dot(e_xel) for c in cols], [c.dot(e_el) for c in cols]])


@dataclass(frozen=True)
class TrackingLoop:
    """The antenna's tracking loop as its error response (module docstring); ``bandwidth_hz`` is f_c
    (order 1) or f_n (order 2)."""

    order: int = 2
    bandwidth_hz: float = 1.0
    damping: float = 0.7
    step_s: float = 0.1

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise ValueError(f"tracking loop order must be 1 or 2, got {self.order}")

    def _continuous(self) -> tuple[list[float], list[float]]:
        w = 2.0 * math.pi * self.bandwidth_hz
        if self.order == 1:
            return [1.0, 0.0], [1.0, w]
        return [1.0, 0.0, 0.0], [1.0, 2.0 * self.damping * w, w * w]

    def error_gain(self, freq_hz) -> np.ndarray:
        """|E(j 2 pi f)|: the share of a sinusoidal disturbance at ``freq_hz`` the loop leaves."""
        num, den = self._continuous()
        s = 2j * np.pi * np.asarray(freq_hz, float)
        return np.abs(np.polyval(num, s) / np.polyval(den, s))

    def residual(self, disturbance: np.ndarray, axis: int = -2) -> np.ndarray:
        """The loop's error (the de-pointing) for a disturbance sampled every ``step_s`` along ``axis``."""
        num, den = self._continuous()
        b, a, _ = cont2discrete((num, den), self.step_s, method="bilinear")
        return lfilter(np.ravel(b), np.ravel(a), disturbance, axis=axis)


@dataclass(frozen=True)
class _VehicleBase:
    dims: int = 2
    step_s: float = 0.1
    los_azimuth_deg: float = 90.0
    los_elevation_deg: float = 30.0
    loop: TrackingLoop = field(default_factory=TrackingLoop)
    #: a 1D scenario's axis: 0 cross-elevation, 1 elevation
    axis: int = 1
    #: seconds simulated before the episode so the loop starts in its steady state
    burn_in_s: float = 60.0

    @property
    def _burn(self) -> int:
        return int(round(self.burn_in_s / self.step_s))

    def _times(self, length: int) -> np.ndarray:
        """Times (B + length + 1,), seconds, of the burn-in and the episode's step boundaries (0 = reset)."""
        return (np.arange(self._burn + length + 1) - self._burn) * self.step_s

    def _depointing(self, attitude_deg: np.ndarray) -> np.ndarray:
        """(E, T, 3) attitude -> (E, length + 1, d) de-pointing after the loop, burn-in dropped."""
        m = attitude_matrix(self.los_azimuth_deg, self.los_elevation_deg)
        disturbance = attitude_deg @ m.T  # (E, T, 2): cross-elevation, elevation
        out = self.loop.residual(disturbance, axis=1)[:, self._burn:]
        return out if self.dims == 2 else out[..., self.axis:self.axis + 1]


@dataclass(frozen=True)
class ShipMotion(_VehicleBase):
    """A ship's roll and pitch (and yaw) through the tracking loop; see the module docstring."""

    roll_amplitude_deg: float = 8.0
    roll_period_s: float = 10.0
    pitch_amplitude_deg: float = 3.0
    pitch_period_s: float = 6.0
    yaw_amplitude_deg: float = 0.0
    yaw_period_s: float = 12.0
    components: int = 1
    period_spread: float = 0.15

    @property
    def n_uniform(self) -> int:
        return 3 * self.components * 2  # a phase and a period jitter per (degree of freedom, component)

    @property
    def n_normal(self) -> int:
        return 0

    def attitude_deg(self, uniforms: np.ndarray, length: int) -> np.ndarray:
        """Roll, pitch, yaw (E, B + length + 1, 3), degrees, from uniforms (E, n_uniform)."""
        u = np.asarray(uniforms, float).reshape(-1, 3, self.components, 2)
        t = self._times(length)
        amp = np.array([self.roll_amplitude_deg, self.pitch_amplitude_deg, self.yaw_amplitude_deg])
        period = np.array([self.roll_period_s, self.pitch_period_s, self.yaw_period_s])
        spread = self.period_spread if self.components > 1 else 0.0
        out = np.zeros((u.shape[0], t.size, 3))
        for c in range(self.components):  # a handful of sinusoids
            phase = 2.0 * np.pi * u[:, :, c, 0]  # (E, 3)
            p = period * (1.0 + spread * (2.0 * u[:, :, c, 1] - 1.0))
            out += amp / np.sqrt(self.components) * np.sin(2.0 * np.pi * t[None, :, None] / p[:, None, :]
                                                           + phase[:, None, :])
        return out

    def trajectories(self, uniforms: np.ndarray, normals: np.ndarray, length: int) -> np.ndarray:
        """De-pointing (E, length + 1, d), degrees, of E episodes (step boundaries 0 .. length)."""
        return self._depointing(self.attitude_deg(uniforms, length))

    def steady_amplitude_deg(self) -> np.ndarray:
        """Regular sea (one component): the de-pointing's amplitude per (cross-elevation, elevation) axis
        and per degree of freedom (2, 3), degrees: |M| times the disturbance amplitude times |E(j w)|."""
        m = np.abs(attitude_matrix(self.los_azimuth_deg, self.los_elevation_deg))
        amp = np.array([self.roll_amplitude_deg, self.pitch_amplitude_deg, self.yaw_amplitude_deg])
        gain = self.loop.error_gain(1.0 / np.array([self.roll_period_s, self.pitch_period_s, self.yaw_period_s]))
        return m * (amp * gain)[None, :]


@dataclass(frozen=True)
class LandVehicleMotion(_VehicleBase):
    """A land vehicle's turns and bumps through the tracking loop; see the module docstring."""

    turns_per_min: float = 2.0
    turn_rate_deg_s: float = 15.0
    turn_duration_s: float = 4.0
    steering_time_s: float = 0.5
    bumps_per_s: float = 0.3
    bump_amplitude_deg: float = 2.0
    bump_freq_hz: float = 1.5
    bump_damping: float = 0.3
    #: event slots per episode (arrivals beyond them are not drawn; sized for ~10 sigma of the Poisson count)
    max_events: int = 0

    def _slots(self, length: int, rate_per_s: float) -> int:
        if self.max_events:
            return self.max_events
        mean = rate_per_s * (self.burn_in_s + (length + 1) * self.step_s)
        return int(math.ceil(mean + 10.0 * math.sqrt(mean + 1.0) + 5))

    def n_uniform_for(self, length: int) -> int:
        k_turn = self._slots(length, self.turns_per_min / 60.0)
        k_bump = self._slots(length, self.bumps_per_s)
        return 2 * k_turn + 2 * k_bump  # turn: arrival, sign; bump: arrival, split angle

    def n_normal_for(self, length: int) -> int:
        return self._slots(length, self.bumps_per_s)  # bump amplitudes

    def _impulses(self, arrivals_s: np.ndarray, weights: np.ndarray, n_t: int) -> np.ndarray:
        """Impulse trains (E, n_t, ...) with ``weights`` (E, K, ...) at the nearest step of each arrival
        (seconds from the start of the burn-in); arrivals past the end are dropped."""
        idx = np.rint(arrivals_s / self.step_s).astype(np.int64)
        ok = idx < n_t
        e = np.broadcast_to(np.arange(idx.shape[0])[:, None], idx.shape)
        out = np.zeros((idx.shape[0], n_t) + weights.shape[2:])
        np.add.at(out, (e[ok], idx[ok]), weights[ok])
        return out

    def attitude_deg(self, uniforms: np.ndarray, normals: np.ndarray, length: int) -> np.ndarray:
        """Roll, pitch, yaw (E, B + length + 1, 3), degrees."""
        dt, n_t = self.step_s, self._burn + length + 1
        k_turn = self._slots(length, self.turns_per_min / 60.0)
        k_bump = self._slots(length, self.bumps_per_s)
        u = np.asarray(uniforms, float)
        u_turn, u_bump = u[:, :2 * k_turn].reshape(-1, k_turn, 2), u[:, 2 * k_turn:].reshape(-1, k_bump, 2)
        e = u.shape[0]
        out = np.zeros((e, n_t, 3))
        if self.turns_per_min > 0 and self.turn_rate_deg_s > 0:
            # turns do not overlap: the gap after one ends is exponential, with the mean that gives
            # turns_per_min on average
            gap = max(60.0 / self.turns_per_min - self.turn_duration_s, 1e-3)
            start = np.cumsum(-np.log1p(-u_turn[..., 0]) * gap, axis=1) + self.turn_duration_s * np.arange(k_turn)
            rate = np.where(u_turn[..., 1] < 0.5, -1.0, 1.0) * self.turn_rate_deg_s
            on = self._impulses(start, rate, n_t)
            off = self._impulses(start + self.turn_duration_s, -rate, n_t)
            yaw_rate = np.cumsum(on + off, axis=1)
            if self.steering_time_s > 0:
                p = math.exp(-dt / self.steering_time_s)
                yaw_rate = lfilter([1.0 - p], [1.0, -p], yaw_rate, axis=1)
            out[..., 2] = np.cumsum(yaw_rate, axis=1) * dt
        if self.bumps_per_s > 0 and self.bump_amplitude_deg > 0:
            start = np.cumsum(-np.log1p(-u_bump[..., 0]) / self.bumps_per_s, axis=1)
            amp = self.bump_amplitude_deg * np.asarray(normals, float)[:, :k_bump]
            angle = 2.0 * np.pi * u_bump[..., 1]
            kicks = self._impulses(start, np.stack([amp * np.sin(angle), amp * np.cos(angle)], -1), n_t)
            b, a = self._suspension()
            out[..., :2] = lfilter(b, a, kicks, axis=1)
        return out

    def _suspension(self) -> tuple[np.ndarray, np.ndarray]:
        """Discrete impulse response of the suspension (impulse-invariant damped oscillator), scaled to a
        peak of 1 so that a kick's weight is the bump's peak attitude."""
        w = 2.0 * math.pi * self.bump_freq_hz
        z = self.bump_damping
        wd = w * math.sqrt(max(1.0 - z * z, 1e-6))
        r = math.exp(-z * w * self.step_s)
        a = np.array([1.0, -2.0 * r * math.cos(wd * self.step_s), r * r])
        b = np.array([0.0, r * math.sin(wd * self.step_s)])
        impulse = np.zeros(int(10.0 / max(self.bump_freq_hz * self.step_s, 1e-3)) + 10)
        impulse[0] = 1.0
        peak = np.max(np.abs(lfilter(b, a, impulse)))
        return b / peak, a

    def trajectories(self, uniforms: np.ndarray, normals: np.ndarray, length: int) -> np.ndarray:
        return self._depointing(self.attitude_deg(uniforms, normals, length))


def draws_needed(model, length: int) -> tuple[int, int]:
    """(uniforms, normals) one episode of ``length`` steps consumes."""
    if isinstance(model, LandVehicleMotion):
        return model.n_uniform_for(length), model.n_normal_for(length)
    return model.n_uniform, model.n_normal


def trajectory_moments(model, length: int, episodes: int = 64, seed: int = 0) -> tuple[float, float]:
    """Stationary RMS of the de-pointing angle (deg, per axis, pooled) and of its rate (deg/s), estimated
    from ``episodes`` simulated episodes with a fixed seed (deterministic)."""
    rng = np.random.default_rng(seed)
    n_u, n_n = draws_needed(model, length)
    x = model.trajectories(rng.random((episodes, n_u)), rng.standard_normal((episodes, n_n)), length)
    rate = np.diff(x, axis=1) / model.step_s
    return float(np.sqrt(np.mean(x**2))), float(np.sqrt(np.mean(rate**2)))


def moment_matched_motion(model, length: int, damping: float = 0.5):
    """The random-acceleration model (``motion.DepointingMotion``) with the vehicle motion's stationary
    angle and rate RMS: for that damped oscillator Var(rate) = w_n^2 Var(angle) at any damping, so w_n is
    rate RMS / angle RMS.  What the Kalman tracker, the CRB formation's prior and the Riccati floor use
    for a vehicle-driven scenario (the tracker keeps its linear model; it is not told the vehicle's)."""
    rms, rate = trajectory_moments(model, length)
    f_n = rate / max(rms, 1e-9) / (2.0 * math.pi)
    # keep the semi-implicit Euler step stable (omega dt < 2 with margin)
    f_n = min(f_n, 0.9 / (math.pi * model.step_s) / 2.0)
    return DepointingMotion(dims=model.dims, step_s=model.step_s, natural_freq_hz=f_n, damping=damping,
                            rms_deg=rms)
