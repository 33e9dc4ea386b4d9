"""Physical plausibility of the beyond-the-paper sections (issue 22): what the schema's per-field ranges let
through but no real measurement can have.  ``ScenarioConfig`` calls ``check_beyond_plausible`` from its
validator, so ``config validate``, every command and a sweep's corner check refuse the same scenarios.

* a satellite pass (``track.kind: orbit | tle``) whose commanded direction is at or below the site's
  horizon at some step of the episode: the AUT would point into the ground (a 150 km orbit seen from
  3,000 km off its ground track never rises at all).  Refused, naming the visible part of the pass, so
  the user can choose ``track.start_s`` / ``episode.length`` inside it (the pass is not clipped silently);
* real UAVs (``uav``) inside the near field of a dish: the patterns are far-field patterns, which hold from
  ``2 D^2 / lambda`` on (``uav.range_m`` must be at least that);
* a ``uav.separation_m`` no formation fits into the test area at ``uav.range_m``: the area-fit rule of
  ``geometry.collision_distance_deg`` (``max_collision_distance_deg``) applied to the collision distance
  that really counts, checked in metres and in degrees.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache

import numpy as np

from ..physics.orbit import (
    EARTH_RADIUS_M,
    CircularOrbit,
    TLEOrbit,
    azel_deg,
    find_culmination_s,
    pass_vectors_enu,
    site_ecef_m,
)
from ..physics.uav import deg_to_metres, metres_to_deg
from .beyond_config import OrbitTrackConfig, TLETrackConfig
from .limits import SPEED_OF_LIGHT_M_S, max_collision_distance_deg

#: how far (seconds) around the culmination the visible part of a pass is looked for
_PASS_SEARCH_S = 7200.0


def check_beyond_plausible(cfg) -> None:
    """``ValueError`` naming the fields (and the allowed values) of an impossible beyond-the-paper scenario."""
    if cfg.uav is not None:
        _check_far_field(cfg)
        _check_separation_fits(cfg)
    if cfg.track is not None and cfg.track.kind in ("orbit", "tle"):
        _check_above_horizon(cfg)


def far_field_m(diameter_m: float, frequency_hz: float) -> float:
    """Where the far field of an aperture of ``diameter_m`` starts at ``frequency_hz``: 2 D^2 / lambda, metres."""
    return 2.0 * diameter_m**2 / (SPEED_OF_LIGHT_M_S / frequency_hz)


def _check_far_field(cfg) -> None:
    aut, u = cfg.aut, cfg.uav
    if aut.kind != "parabolic":  # an array's or a measured file's size in metres is not in the YAML
        return

    ff = far_field_m(aut.diameter_m, aut.frequency_hz)
    if u.range_m < ff:
        lam_cm = 100.0 * SPEED_OF_LIGHT_M_S / aut.frequency_hz
        raise ValueError(
            f"uav.range_m {u.range_m:g} m is inside the near field of the AUT: the far field of aut.diameter_m "
            f"{aut.diameter_m:g} m at aut.frequency_hz {aut.frequency_hz:g} (wavelength {lam_cm:.3g} cm) starts at "
            f"2 D^2 / lambda = {ff:.3g} m, and the patterns are far-field patterns: allowed uav.range_m >= "
            f"{ff:.3g} m (or a smaller dish or a lower frequency)")


def _check_separation_fits(cfg) -> None:
    g, u = cfg.geometry, cfg.uav
    if u.separation_m is None:
        return  # geometry.collision_distance_deg counts, and the schema checks that one
    a = g.area_halfwidth_deg
    sep_deg = float(metres_to_deg(u.separation_m, u.range_m))
    fits_deg = max_collision_distance_deg(g.dims, g.n_uavs, a)
    fits_m = float(deg_to_metres(fits_deg, u.range_m))
    if u.separation_m > fits_m or sep_deg > fits_deg:
        width_m = float(deg_to_metres(2.0 * a, u.range_m))
        raise ValueError(
            f"uav.separation_m {u.separation_m:g} m at uav.range_m {u.range_m:g} m is {sep_deg:.4g} deg: no "
            f"formation of {g.n_uavs} UAVs fits into the {g.dims}D test area (geometry.area_halfwidth_deg "
            f"{a:g} deg, {width_m:.3g} m wide at that range) that far apart, so every step would collide: "
            f"allowed uav.separation_m <= {fits_m:.3g} m ({fits_deg:.4g} deg) at this range and area (or a "
            f"larger geometry.area_halfwidth_deg, or null: geometry.collision_distance_deg)")


# --------------------------------------------------------------------------------- the horizon
def _pass_geometry(tr):
    """(orbit, site latitude, longitude, culmination time s, WGS84 site?) of an orbit or TLE track, as
    ``env.beyond.track_vectors`` sets them up."""
    if tr.kind == "orbit":
        orbit = CircularOrbit(tr.altitude_km * 1e3, tr.inclination_deg, tr.raan_deg, tr.arg_latitude_deg,
                              tr.earth_rotation)
        lat, lon = orbit.overhead_site_deg(0.0, tr.cross_track_km * 1e3)
        return orbit, lat, lon, 0.0, False
    orbit = TLEOrbit(tr.line1, tr.line2, tr.epoch_utc)
    lat, lon = tr.site_lat_deg, tr.site_lon_deg
    site = site_ecef_m(lat, lon, 0.0, ellipsoid=True)
    t0 = find_culmination_s(orbit, site, lat, lon, tr.search_hours * 3600.0, tr.min_elevation_deg)
    return orbit, lat, lon, t0, True


def _elevations_deg(geometry, times_s: np.ndarray) -> np.ndarray:
    """Site elevation (degrees) of the satellite at ``times_s`` seconds from the culmination."""
    orbit, lat, lon, t0, ellipsoid = geometry
    return azel_deg(pass_vectors_enu(orbit, lat, lon, t0 + np.asarray(times_s, float), ellipsoid=ellipsoid))[:, 1]


def _check_above_horizon(cfg) -> None:
    # every validation of the scenario runs this (a few ms of orbit): once per track and episode
    problem = _horizon_problem(cfg.track.model_dump_json(), cfg.episode.length, cfg.motion.step_s)
    if problem is not None:
        raise ValueError(problem)


@lru_cache(maxsize=64)
def _horizon_problem(track_json: str, length: int, dt: float) -> str | None:
    data = json.loads(track_json)
    tr = (OrbitTrackConfig if data["kind"] == "orbit" else TLETrackConfig).model_validate(data)
    try:
        _horizon_check(tr, length + 1, dt)
    except ValueError as exc:
        return str(exc)
    return None


def _horizon_check(tr, n: int, dt: float) -> None:
    geometry = _pass_geometry(tr)
    start = -0.5 * (n - 1) * dt if tr.start_s is None else tr.start_s
    el = _elevations_deg(geometry, start + np.arange(n) * dt)
    below = el <= 0.0
    if not below.any():
        return
    t = np.arange(-_PASS_SEARCH_S, _PASS_SEARCH_S + 0.5, 1.0)
    visible = _elevations_deg(geometry, t) > 0.0
    where = (f"the commanded direction (the satellite seen from the site) is at or below the horizon at "
             f"{int(below.sum())} of the episode's {n} steps (elevation {el.min():.3g} to {el.max():.3g} deg), so "
             f"the AUT would point into the ground")
    if not visible[t.size // 2]:  # not even the culmination is above the horizon: the pass never rises
        if tr.kind == "orbit":
            h = tr.altitude_km * 1e3
            reach_km = EARTH_RADIUS_M * math.acos(EARTH_RADIUS_M / (EARTH_RADIUS_M + h)) / 1e3
            raise ValueError(
                f"track: {where}: a satellite at track.altitude_km {tr.altitude_km:g} never rises above the "
                f"horizon of a site track.cross_track_km {tr.cross_track_km:g} km from its ground track: allowed "
                f"|track.cross_track_km| < {reach_km:.4g} at this altitude (or a higher orbit)")
        raise ValueError(f"track: {where}: the TLE's pass does not rise above the site's horizon: allowed a pass "
                         f"that does (track.epoch_utc, track.site_lat_deg, track.site_lon_deg)")
    mid = t.size // 2
    lo, hi = mid, mid
    while lo > 0 and visible[lo - 1]:
        lo -= 1
    while hi < t.size - 1 and visible[hi + 1]:
        hi += 1
    first, last = float(t[lo]), float(t[hi])
    span = (n - 1) * dt
    fits = last - first >= span
    allowed = (f"track.start_s in [{first:g}, {last - span:g}] s (the episode inside the visible part)" if fits
               else f"an episode of at most {last - first:g} s (episode.length <= {int((last - first) / dt)} at "
                    f"motion.step_s {dt:g}) with track.start_s >= {first:g} s")
    raise ValueError(
        f"track: {where}: the satellite is above the horizon from {first:g} s to {last:g} s around the "
        f"culmination, and the episode runs from {start:g} s for {span:g} s (episode.length {n - 1} x "
        f"motion.step_s {dt:g}; track.start_s {tr.start_s}): allowed {allowed}")
