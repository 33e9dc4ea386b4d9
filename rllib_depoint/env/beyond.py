"""What the beyond-the-paper sections of a scenario (``track``, ``uav``, ``motion.kind: ship | land``;
``env.beyond_config``) add to ``BatchedDepointEnv``.  The env calls ``BeyondRuntime`` in a few places
(reset, the UAVs' move, the de-pointing step, the pattern and evaluation angle of the current step);
scenarios without these sections build none of it and run exactly as before.

The frame (``physics.orbit``): UAV positions, the de-pointing and every estimate are offsets in degrees
from the *commanded* direction, in a tangent frame parallel-transported along the track (axis 0
along-track at the start, axis 1 cross-track); without a track the frame is the paper's fixed one.  The
observation and the reward are the paper's in that frame.  A UAV that keeps its offset flies the track:
its physical displacement per step is its displacement in the frame plus the commanded direction's
(``MovingFrame.step_deg``), and the speed and acceleration limits apply to that physical motion
(``physics.uav.UAVKinematics``), so the track's rate eats into them.

Without ``uav`` but with a track, the paper's perfect control keeps its limit, ``geometry.max_step_deg``
per axis, on the physical displacement: the relative move is clipped to ``[-max, max] - track step``.

Per-episode randomness comes from two new named streams of the episode seed (``gust`` and ``vehicle``,
``batched.STREAMS``), so the paper's streams draw exactly what they drew before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..physics.estimator import PatternMatcher
from ..physics.orbit import (
    CircularOrbit,
    MovingFrame,
    TLEOrbit,
    aut_azel_deg,
    azel_deg,
    enu_to_aut,
    find_culmination_s,
    pass_vectors_enu,
    scan_vectors,
    site_ecef_m,
)
from ..physics.uav import GustModel, UAVKinematics, metres_to_deg
from ..physics.vehicle import (
    SEA_STATES,
    LandVehicleMotion,
    ShipMotion,
    TrackingLoop,
    draws_needed,
    moment_matched_motion,
)
from .config import SCAN_LIMIT_DEG


# ------------------------------------------------------------------------------------------ physics
def track_vectors(cfg) -> tuple[np.ndarray, np.ndarray | None]:
    """(commanded directions (T + 1, 3) in the frame the pattern needs -- the array frame for a planar
    array, east/north/up otherwise --, the same as site (azimuth, elevation) degrees (T + 1, 2) or None
    for a scan profile) for ``cfg.track`` over one episode."""
    tr, n, dt = cfg.track, cfg.episode.length + 1, cfg.motion.step_s
    if tr.kind == "scan":
        return scan_vectors(tr.start_deg, tr.end_deg, n, tr.rate_deg_s * dt), None
    if tr.kind == "orbit":
        orbit = CircularOrbit(tr.altitude_km * 1e3, tr.inclination_deg, tr.raan_deg, tr.arg_latitude_deg,
                              tr.earth_rotation)
        lat, lon = orbit.overhead_site_deg(0.0, tr.cross_track_km * 1e3)
        t0, ellipsoid = 0.0, False
    else:
        orbit = TLEOrbit(tr.line1, tr.line2, tr.epoch_utc)
        lat, lon = tr.site_lat_deg, tr.site_lon_deg
        site = site_ecef_m(lat, lon, 0.0, ellipsoid=True)
        t0 = find_culmination_s(orbit, site, lat, lon, tr.search_hours * 3600.0, tr.min_elevation_deg)
        ellipsoid = True
    start = -0.5 * (n - 1) * dt if tr.start_s is None else tr.start_s
    enu = pass_vectors_enu(orbit, lat, lon, t0 + start + np.arange(n) * dt, ellipsoid=ellipsoid)

    site_azel = azel_deg(enu)
    if cfg.aut.kind == "ura":
        return enu_to_aut(enu, tr.aut_normal_azel_deg), site_azel
    return enu, site_azel


def vehicle_model(cfg):
    """The physics.vehicle model of ``cfg.motion`` (kind ship or land), or None."""
    m = cfg.motion
    kind = getattr(m, "kind", "random_acceleration")
    if kind == "random_acceleration":
        return None
    loop = TrackingLoop(order=m.loop.order, bandwidth_hz=m.loop.bandwidth_hz, damping=m.loop.damping,
                        step_s=m.step_s)
    common = dict(dims=cfg.geometry.dims, step_s=m.step_s, los_azimuth_deg=m.los_azimuth_deg,
                  los_elevation_deg=m.los_elevation_deg, loop=loop, axis=1 if m.axis == "elevation" else 0)
    if kind == "ship":
        roll, pitch = SEA_STATES[m.sea_state] if m.sea_state is not None else (None, None)
        return ShipMotion(**common, roll_amplitude_deg=m.roll_amplitude_deg if m.roll_amplitude_deg is not None
                          else roll, roll_period_s=m.roll_period_s,
                          pitch_amplitude_deg=m.pitch_amplitude_deg if m.pitch_amplitude_deg is not None
                          else pitch, pitch_period_s=m.pitch_period_s, yaw_amplitude_deg=m.yaw_amplitude_deg,
                          yaw_period_s=m.yaw_period_s, components=m.components, period_spread=m.period_spread)
    return LandVehicleMotion(**common, turns_per_min=m.turns_per_min, turn_rate_deg_s=m.turn_rate_deg_s,
                             turn_duration_s=m.turn_duration_s, steering_time_s=m.steering_time_s,
                             bumps_per_s=m.bumps_per_s, bump_amplitude_deg=m.bump_amplitude_deg,
                             bump_freq_hz=m.bump_freq_hz, bump_damping=m.bump_damping)


@dataclass
class BeyondPhysics:
    """The scenario-level (deterministic, cached with the scenario) part: the track's moving frame, the
    steered array's views, the UAV model, the gust model and the vehicle motion."""

    frame: MovingFrame | None = None
    #: site (azimuth, elevation) of the commanded direction per step boundary (satellite passes), degrees
    site_azel_deg: np.ndarray | None = None
    #: planar array along a track: the pattern of each step's steering (T + 1) and its (az, el) in the
    #: array frame (T + 1, 2), degrees -- the evaluation angle of the observation
    views: list | None = None
    steering_deg: np.ndarray | None = None
    uav: UAVKinematics | None = None
    gust: GustModel | None = None
    position_error_deg: float = 0.0
    collision_distance_deg: float | None = None
    vehicle: object | None = None


def has_beyond(cfg) -> bool:
    return (getattr(cfg, "track", None) is not None or getattr(cfg, "uav", None) is not None
            or getattr(cfg.motion, "kind", "random_acceleration") != "random_acceleration")


def build_beyond(cfg) -> BeyondPhysics | None:
    """The beyond-the-paper physics of a scenario, or None for a paper scenario."""
    if not has_beyond(cfg):
        return None
    out = BeyondPhysics()
    dt = cfg.motion.step_s
    if cfg.track is not None:
        c, out.site_azel_deg = track_vectors(cfg)
        out.frame = MovingFrame(c, dt)
        if cfg.aut.kind == "ura":
            # lazy: physics.esa_scan (~4 ms), only for a steered array: baseline and validate skip it
            from ..physics.esa_scan import SteeredPlanarArray

            a = cfg.aut
            array = SteeredPlanarArray(n_x=a.n_x, n_y=a.n_y, spacing_wl=a.spacing_wl, taper=a.taper,
                                       taylor_sidelobe_db=a.taylor_sidelobe_db,
                                       element_exponent_q=a.element_exponent_q)
            out.views = array.views_along(out.frame)
            out.steering_deg = aut_azel_deg(out.frame.c)
    u = cfg.uav
    if u is not None:
        accel = float("inf") if u.max_accel_m_s2 is None else u.max_accel_m_s2
        out.uav = UAVKinematics(u.range_m, u.max_speed_m_s, accel, dt)
        out.position_error_deg = float(metres_to_deg(u.position_error_m, u.range_m))
        if u.separation_m is not None:
            out.collision_distance_deg = float(metres_to_deg(u.separation_m, u.range_m))
        if u.gust is not None and u.gust.rms_m > 0:
            out.gust = GustModel(u.gust.rms_m, u.gust.time_constant_s, dt)
    out.vehicle = vehicle_model(cfg)
    _check_feasible(cfg, out)
    return out


def _check_feasible(cfg, phys: BeyondPhysics) -> None:
    """A track the UAVs cannot follow, or a steering outside the array's scan range, is a ``ConfigError``."""
    if phys.frame is None:
        return
    where = f"invalid configuration of scenario {cfg.name!r}:\n  "
    rate = float(phys.frame.rate_deg_s.max())
    if phys.uav is not None and rate >= phys.uav.max_speed_deg_s:
        u = cfg.uav
        need = np.radians(rate) * u.range_m
        raise ConfigError(f"{where}track: the commanded direction moves up to {rate:.3g} deg/s, as fast as or faster "
                          f"than the UAVs fly at uav.range_m {u.range_m:g} m (uav.max_speed_m_s {u.max_speed_m_s:g} "
                          f"= {phys.uav.max_speed_deg_s:.3g} deg/s): they cannot hold a formation on it; allowed "
                          f"uav.max_speed_m_s > {need:.3g} (or a shorter range, or a slower pass)")
    if phys.uav is None:
        step = float(np.abs(phys.frame.step_deg[:, :cfg.geometry.dims]).max())
        if step >= cfg.geometry.max_step_deg:
            raise ConfigError(f"{where}track: the commanded direction moves up to {step:.3g} deg per step, as far as "
                              f"or farther than geometry.max_step_deg {cfg.geometry.max_step_deg:g}: the UAVs cannot "
                              f"follow it; allowed geometry.max_step_deg > {step:.3g} (or a uav section)")
    if phys.views is not None:
        scan = float(np.degrees(np.arccos(np.clip(phys.frame.c[:, 2], -1, 1))).max())
        a = cfg.geometry.area_halfwidth_deg
        if scan + a > SCAN_LIMIT_DEG:
            raise ConfigError(f"{where}track: the array is steered up to {scan:.3g} deg from its normal, and with "
                              f"the test area (+-{a:g} deg) beyond its scan range {SCAN_LIMIT_DEG:g} deg: allowed "
                              f"steering within {SCAN_LIMIT_DEG - a:g} deg of the normal (track.aut_normal_azel_deg, "
                              f"track.start_s, or a higher pass)")


def reference_view_index(phys: BeyondPhysics) -> int:
    """The step whose steering the scenario's static pattern uses (the CRB formation, the analytic
    limits): the middle of the episode."""
    return (len(phys.views) - 1) // 2


def tracker_motion(cfg):
    """For a vehicle-driven scenario, the random-acceleration model the Kalman tracker, the CRB
    formation's prior and the Riccati floor use (moment-matched, ``physics.vehicle``); else None."""
    model = vehicle_model(cfg)
    return None if model is None else moment_matched_motion(model, cfg.episode.length)


# ------------------------------------------------------------------------------------------ runtime
class BeyondRuntime:
    """Per-env state of the beyond-the-paper physics for one ``BatchedDepointEnv``."""

    def __init__(self, env):
        self.env = env
        self.phys: BeyondPhysics = env.scenario.beyond
        self.k = 0  # step boundary index of the current commanded direction (0 at reset)
        g = env.cfg.geometry
        self.collision_distance_deg = (self.phys.collision_distance_deg
                                       if self.phys.collision_distance_deg is not None else g.collision_distance_deg)
        self.position_error_deg = (self.phys.position_error_deg if env.cfg.uav is not None
                                   else env.cfg.noise.position_error_deg)
        self._matchers: dict[int, object] = {}
        if self.phys.views is not None:
            m = env.scenario.matcher  # a plain grid matcher: the fast one's bounds are for fixed patterns
            self._base_matcher = PatternMatcher(m.pattern, search_halfwidth_deg=m.search_halfwidth_deg,
                                                search_range_deg=m.search_range_deg, refine=m.refine,
                                                known_offset=m.known_offset)

    # -------------------------------------------------------------- reset
    def reset(self, streams) -> None:
        env, p = self.env, self.phys
        e, n, d, length = env.num_envs, env.n_uavs, env.dims, env.episode_length
        self.k = 0
        # UAVs start holding their offsets: their physical velocity is the track's
        self.velocity = np.broadcast_to(self.track_step(0) / env.cfg.motion.step_s, (e, n, d)).copy()
        self.gust_deg = None
        if p.gust is not None:
            z = streams.draw("gust", lambda g: g.standard_normal((length + 1, n, d)))
            self.gust_deg = p.gust.displacements_deg(z, env.cfg.uav.range_m)  # (E, T + 1, N, d)
            # the reported positions include the wind's displacement from where the UAVs are held
            env.positions = env.positions + self.gust_deg[:, 0]
        self.vehicle_deg = None
        if p.vehicle is not None:
            n_u, n_n = draws_needed(p.vehicle, length)
            uni = streams.draw("vehicle", lambda g: g.random(n_u))
            nor = streams.draw("vehicle", lambda g: g.standard_normal(n_n))
            self.vehicle_deg = p.vehicle.trajectories(uni, nor, length)  # (E, T + 1, d)

    # -------------------------------------------------------------- per step
    def track_step(self, k: int) -> np.ndarray:
        """The commanded direction's displacement in step k, degrees (d,), in the frame (0 without a track)."""
        p, d = self.phys, self.env.dims
        if p.frame is None or k >= p.frame.n_steps:
            return np.zeros(d)
        return p.frame.step_deg[k, :d]

    def move(self, positions: np.ndarray, move: np.ndarray) -> np.ndarray:
        """New positions (E, N, d) in the frame after the requested relative displacement ``move``."""
        env, p = self.env, self.phys
        g = env.cfg.geometry
        track = self.track_step(self.k)
        held = positions if self.gust_deg is None else positions - self.gust_deg[:, self.k]
        if p.uav is not None:
            area = g.area_halfwidth_deg
            # the autopilot flies to targets inside the test area
            request = np.clip(positions + move, -area, area) - positions
            new, self.velocity = p.uav.fly(held, self.velocity, request, track)
        else:
            # perfect control with the paper's per-axis limit on the physical displacement
            physical = np.clip(move + track, -g.max_step_deg, g.max_step_deg)
            new = held + physical - track
        self.k += 1
        if self.gust_deg is not None:
            new = new + self.gust_deg[:, self.k]
        return new

    def motion_state(self) -> np.ndarray | None:
        """(angle, rate) (E, d, 2) of the vehicle-driven de-pointing at the current step boundary, or None."""
        if self.vehicle_deg is None:
            return None
        x = self.vehicle_deg
        k = min(self.k, x.shape[1] - 1)
        rate = (x[:, k] - x[:, k - 1]) / self.env.cfg.motion.step_s if k > 0 else np.zeros_like(x[:, 0])
        return np.stack([x[:, k], rate], axis=-1)

    def pattern(self):
        """The AUT pattern at the current steering (a planar array along a track), else the scenario's."""
        views = self.phys.views
        if views is None:
            return self.env.scenario.pattern
        return views[min(self.k, len(views) - 1)]

    def matcher(self):
        """The scenario's matcher searching the pattern of the current step: for a steered array a grid
        matcher per steering (sharing the candidate offsets), else the scenario's own."""
        views = self.phys.views
        if views is None:
            return self.env.scenario.matcher
        k = min(self.k, len(views) - 1)
        m = self._matchers.get(k)
        if m is None:
            import copy

            m = copy.copy(self._base_matcher)
            m.pattern = views[k]
            self._matchers[k] = m
        return m

    def evaluation_angle_deg(self) -> np.ndarray | None:
        """The current steering (az, el) in the array frame, degrees, for the observation; None: the
        scenario's fixed one."""
        if self.phys.steering_deg is None:
            return None
        return self.phys.steering_deg[min(self.k, len(self.phys.steering_deg) - 1)]


def collision_distance_deg(cfg) -> float:
    """The collision distance in degrees: ``uav.separation_m`` at ``uav.range_m`` where given, else
    ``geometry.collision_distance_deg``."""
    u = getattr(cfg, "uav", None)
    if u is not None and u.separation_m is not None:
        return float(metres_to_deg(u.separation_m, u.range_m))
    return cfg.geometry.collision_distance_deg
