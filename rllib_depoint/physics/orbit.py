"""Moving commanded directions: satellite passes (circular orbits, TLEs via SGP4) and ESA scan profiles,
and the measuring frame that moves with the commanded direction.

A *track* is the commanded (nominal) direction of the AUT over an episode: unit vectors ``c_t`` (T + 1, 3)
in the AUT's frame, one per step boundary (step k moves the commanded direction from ``c_k`` to
``c_{k+1}``).  Everything the env measures -- UAV positions, the de-pointing, the estimate -- stays, as in
the paper, an angular offset in degrees *from the commanded direction*, in a tangent frame that moves with
it (``MovingFrame``):

* the frame is parallel-transported along the track: from one step to the next it is rotated by the
  smallest rotation that takes ``c_k`` to ``c_{k+1}``, so it never spins about the line of sight (the
  azimuth/elevation frame of the site would, without bound near the zenith: the keyhole);
* axis 0 is the along-track direction at the start of the episode, axis 1 the cross-track direction
  (``c x e_0``); a 1D scenario measures along axis 0;
* an offset ``x`` (degrees) from ``c`` is the direction at angular distance ``|x|`` from ``c`` towards
  ``x``: the azimuthal-equidistant map of the tangent plane (``offsets_to_vectors``).

A UAV that holds its offset from the commanded direction must therefore fly the track itself: its
physical angular displacement in one step is its displacement in the moving frame plus ``step_deg[k]``,
the commanded direction's own displacement in step k expressed in the frame (first order in the step;
the transported frame adds no rotation term).  That is what eats into a UAV's speed limit
(``physics.uav``).

Orbits.  ``CircularOrbit``: a Keplerian circular orbit by altitude and inclination (no J2, no drag: over
the few minutes of a pass the nodal drift of J2, ~5 deg/day at 550 km, moves the track by arcseconds).
The Earth is a sphere of radius ``EARTH_RADIUS_M`` for circular orbits (consistent with the zenith-rate
formula below) and WGS84 for TLE sites; ``earth_rotation`` switches the site's rotation with the Earth on
(default) or off.  ``TLEOrbit``: a two-line element set propagated offline with the ``sgp4`` package
(TEME), rotated to the Earth-fixed frame by the Greenwich mean sidereal time (polar motion and the
equation of the equinoxes, < 1 arcsecond of pointing at LEO ranges, are neglected).

Zenith rate.  When the satellite passes through the zenith of a site, the line of sight is parallel to the
satellite's radius vector, and the satellite's velocity relative to the Earth-fixed site is
perpendicular to it (circular orbit; the Earth-rotation term omega_E x r is perpendicular to r too).  So
the angular rate of the commanded direction at the zenith is exactly

    omega_zenith = |v_sat - omega_E x r_sat| / h,      |v_sat| = sqrt(mu / (R_E + h))

with h the altitude; without Earth rotation it is sqrt(mu / (R_E + h)) / h: 0.791 deg/s at 550 km,
0.346 deg/s at 1200 km, 0.0373 deg/s at 8062 km (``zenith_rate_deg_s``).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta, timezone

import numpy as np

#: Earth's gravitational parameter, m^3/s^2 (WGS84)
MU_EARTH_M3_S2 = 3.986004418e14
#: mean equatorial radius, m (WGS84 semi-major axis; the sphere of the circular-orbit model)
EARTH_RADIUS_M = 6_378_137.0
#: WGS84 flattening (TLE sites)
WGS84_FLATTENING = 1.0 / 298.257223563
#: Earth's rotation rate, rad/s (sidereal)
EARTH_ROTATION_RAD_S = 7.2921150e-5


# ----------------------------------------------------------------------------------------- formulas
def circular_speed_m_s(altitude_m: float) -> float:
    """Inertial speed (m/s) of a circular orbit at ``altitude_m`` above the spherical Earth."""
    return float(np.sqrt(MU_EARTH_M3_S2 / (EARTH_RADIUS_M + altitude_m)))


def zenith_rate_deg_s(altitude_m: float, inclination_deg: float = 0.0, latitude_deg: float = 0.0,
                      earth_rotation: bool = False, ascending: bool = True) -> float:
    """Angular rate (deg/s) of the line of sight when a circular-orbit satellite crosses the zenith.

    Without Earth rotation: sqrt(mu / (R_E + h)) / h, the same for every inclination.  With it: the
    satellite's velocity relative to the rotating Earth, |v - omega_E x r|, over h, at the latitude where
    it is overhead (|latitude| <= inclination), on the ascending or descending part of the orbit.
    """
    v = circular_speed_m_s(altitude_m)
    if not earth_rotation:
        return float(np.degrees(v / altitude_m))
    r = EARTH_RADIUS_M + altitude_m
    lat, inc = np.radians(latitude_deg), np.radians(inclination_deg)
    if abs(np.sin(lat)) > abs(np.sin(inc)) + 1e-12:
        raise ValueError(f"an orbit of inclination {inclination_deg} deg never passes over latitude {latitude_deg}")
    # velocity heading at that latitude: cos(i) = cos(lat) sin(heading from north) for a circular orbit
    # (Clairaut); in local east/north components the inertial velocity is v (sin A, cos A)
    sin_a = np.clip(np.cos(inc) / np.cos(lat), -1.0, 1.0)
    cos_a = np.sqrt(1.0 - sin_a**2) * (1.0 if ascending else -1.0)
    v_east = v * sin_a - EARTH_ROTATION_RAD_S * r * np.cos(lat)  # minus omega_E x r (eastward)
    v_north = v * cos_a
    return float(np.degrees(np.hypot(v_east, v_north) / altitude_m))


# ------------------------------------------------------------------------------------ sites and frames
def site_ecef_m(lat_deg: float, lon_deg: float, alt_m: float = 0.0, ellipsoid: bool = False) -> np.ndarray:
    """Earth-fixed position (3,), metres, of a site: on the sphere of radius ``EARTH_RADIUS_M`` (circular
    orbits) or on WGS84 (``ellipsoid``, geodetic latitude)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    if not ellipsoid:
        r = EARTH_RADIUS_M + alt_m
        return r * np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    e2 = WGS84_FLATTENING * (2.0 - WGS84_FLATTENING)
    n = EARTH_RADIUS_M / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return np.array([(n + alt_m) * np.cos(lat) * np.cos(lon), (n + alt_m) * np.cos(lat) * np.sin(lon),
                     (n * (1.0 - e2) + alt_m) * np.sin(lat)])


def enu_basis(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rows east, north, up (3, 3) of the site's local frame in Earth-fixed coordinates (geodetic normal)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    return np.array([[-np.sin(lon), np.cos(lon), 0.0],
                     [-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)],
                     [np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)]])


def look_vectors_enu(sat_ecef_m: np.ndarray, site_ecef: np.ndarray, lat_deg: float, lon_deg: float) -> np.ndarray:
    """Unit lines of sight (T, 3) from the site to the satellite, in the site's east/north/up frame."""
    rho = np.asarray(sat_ecef_m, float) - site_ecef
    enu = rho @ enu_basis(lat_deg, lon_deg).T
    return enu / np.linalg.norm(enu, axis=-1, keepdims=True)


def azel_deg(vectors: np.ndarray) -> np.ndarray:
    """(azimuth from north towards east, elevation) in degrees (..., 2) of east/north/up unit vectors."""
    v = np.asarray(vectors, float)
    return np.stack([np.degrees(np.arctan2(v[..., 0], v[..., 1])) % 360.0,
                     np.degrees(np.arcsin(np.clip(v[..., 2], -1.0, 1.0)))], axis=-1)


def _rot_z(theta: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) about z by angles ``theta`` (T,), radians (passive: frame rotated by theta)."""
    c, s = np.cos(theta), np.sin(theta)
    z, o = np.zeros_like(theta), np.ones_like(theta)
    return np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, o], -1)], -2)


# --------------------------------------------------------------------------------------------- orbits
@dataclass(frozen=True)
class CircularOrbit:
    """Circular Keplerian orbit: altitude (m), inclination, right ascension of the ascending node and
    argument of latitude at t = 0 (degrees).  ``earth_rotation``: the Earth turns under the orbit."""

    altitude_m: float
    inclination_deg: float = 53.0
    raan_deg: float = 0.0
    arg_latitude_deg: float = 0.0
    earth_rotation: bool = True

    @property
    def radius_m(self) -> float:
        return EARTH_RADIUS_M + self.altitude_m

    @property
    def mean_motion_rad_s(self) -> float:
        return float(np.sqrt(MU_EARTH_M3_S2 / self.radius_m**3))

    def eci_m(self, t_s: np.ndarray) -> np.ndarray:
        """Inertial positions (T, 3), metres, at times ``t_s`` (T,), seconds."""
        u = np.radians(self.arg_latitude_deg) + self.mean_motion_rad_s * np.asarray(t_s, float)
        i, o = np.radians(self.inclination_deg), np.radians(self.raan_deg)
        x = np.cos(u) * np.cos(o) - np.sin(u) * np.cos(i) * np.sin(o)
        y = np.cos(u) * np.sin(o) + np.sin(u) * np.cos(i) * np.cos(o)
        return self.radius_m * np.stack([x, y, np.sin(u) * np.sin(i)], axis=-1)

    def ecef_m(self, t_s: np.ndarray) -> np.ndarray:
        """Earth-fixed positions (T, 3), metres (Greenwich on the inertial x axis at t = 0)."""
        t_s = np.asarray(t_s, float)
        theta = EARTH_ROTATION_RAD_S * t_s if self.earth_rotation else np.zeros_like(t_s)
        return np.einsum("tij,tj->ti", _rot_z(theta), self.eci_m(t_s))

    def subsatellite_deg(self, t_s: float = 0.0) -> tuple[float, float]:
        """Geocentric (latitude, longitude) in degrees of the point under the satellite at ``t_s``."""
        p = self.ecef_m(np.array([t_s]))[0]
        return float(np.degrees(np.arcsin(p[2] / np.linalg.norm(p)))), float(np.degrees(np.arctan2(p[1], p[0])))

    def overhead_site_deg(self, t_s: float = 0.0, cross_track_m: float = 0.0) -> tuple[float, float]:
        """A site (lat, lon) in degrees that sees the satellite at its zenith at ``t_s`` (cross_track_m = 0),
        or moved by ``cross_track_m`` along the surface, perpendicular to the ground track (a pass whose
        highest elevation is below 90 deg)."""
        p = self.ecef_m(np.array([t_s - 0.5, t_s + 0.5]))
        r_hat = p.mean(axis=0) / np.linalg.norm(p.mean(axis=0))
        along = p[1] - p[0]
        along -= along.dot(r_hat) * r_hat
        cross = np.cross(r_hat, along / np.linalg.norm(along))
        ang = cross_track_m / EARTH_RADIUS_M
        s = np.cos(ang) * r_hat + np.sin(ang) * cross
        return float(np.degrees(np.arcsin(s[2]))), float(np.degrees(np.arctan2(s[1], s[0])))


@dataclass(frozen=True)
class TLEOrbit:
    """A two-line element set propagated with SGP4 (``sgp4`` package, WGS72 constants as the TLE format
    requires).  Times are seconds from ``epoch_utc`` (a timezone-aware datetime)."""

    line1: str
    line2: str
    epoch_utc: datetime

    def _satrec(self):
        from sgp4.api import WGS72, Satrec

        return Satrec.twoline2rv(self.line1.strip(), self.line2.strip(), WGS72)

    def ecef_m(self, t_s: np.ndarray) -> np.ndarray:
        """Earth-fixed positions (T, 3), metres (TEME rotated by GMST)."""
        from sgp4.api import jday

        sat = self._satrec()
        t_s = np.asarray(t_s, float)
        e = self.epoch_utc
        jd0, fr0 = jday(e.year, e.month, e.day, e.hour, e.minute, e.second + e.microsecond * 1e-6)
        jd = np.full(t_s.shape, jd0)
        fr = fr0 + t_s / 86400.0
        err, r_km, _ = sat.sgp4_array(jd, fr)
        if np.any(err != 0):
            raise ValueError(f"SGP4 propagation failed (error codes {sorted(set(err.tolist()) - {0})})")
        return np.einsum("tij,tj->ti", _rot_z(gmst_rad(jd + fr)), np.asarray(r_km) * 1e3)


def gmst_rad(jd_ut1: np.ndarray) -> np.ndarray:
    """Greenwich mean sidereal time (radians) at Julian dates (UT1 ~ UTC here), IAU 1982 (Vallado)."""
    t = (np.asarray(jd_ut1, float) - 2451545.0) / 36525.0
    sec = 67310.54841 + (876600.0 * 3600.0 + 8640184.812866) * t + 0.093104 * t**2 - 6.2e-6 * t**3
    return np.radians((sec % 86400.0) / 240.0)


def find_culmination_s(orbit, site_ecef: np.ndarray, lat_deg: float, lon_deg: float, search_s: float,
                       min_elevation_deg: float = 10.0, coarse_s: float = 10.0) -> float:
    """Time (s from the orbit's t = 0) of the highest elevation of the first pass in [0, search_s] that
    rises above ``min_elevation_deg``."""
    t = np.arange(0.0, search_s, coarse_s)
    el = azel_deg(look_vectors_enu(orbit.ecef_m(t), site_ecef, lat_deg, lon_deg))[:, 1]
    above = np.nonzero(el > min_elevation_deg)[0]
    if above.size == 0:
        raise ValueError(f"no pass above {min_elevation_deg} deg elevation within {search_s / 3600:.1f} h")
    i = above[0]
    while i + 1 < el.size and el[i + 1] >= el[i]:
        i += 1
    fine = np.linspace(t[max(i - 1, 0)], t[min(i + 1, t.size - 1)], 2001)
    el_f = azel_deg(look_vectors_enu(orbit.ecef_m(fine), site_ecef, lat_deg, lon_deg))[:, 1]
    return float(fine[np.argmax(el_f)])


def circular_tle(orbit: CircularOrbit, epoch_utc: datetime, satnum: int = 99999) -> tuple[str, str]:
    """A TLE (two lines) whose SGP4 mean elements describe ``orbit`` at ``epoch_utc`` (zero drag): for
    tests and for shipping a reproducible pass without a live catalogue."""
    from sgp4.api import WGS72, Satrec
    from sgp4.exporter import export_tle

    epoch = epoch_utc - datetime(1949, 12, 31, tzinfo=timezone.utc)
    # theta at epoch puts the orbit's inertial frame at Greenwich; the RAAN in TEME is the node's
    # longitude plus GMST (both at epoch) -- only for an Earth-fixed interpretation of raan_deg
    from sgp4.api import jday

    jd, fr = jday(epoch_utc.year, epoch_utc.month, epoch_utc.day, epoch_utc.hour, epoch_utc.minute,
                  epoch_utc.second + epoch_utc.microsecond * 1e-6)
    raan = np.radians(orbit.raan_deg) + float(gmst_rad(np.array([jd + fr]))[0])
    n_rad_min = orbit.mean_motion_rad_s * 60.0
    sat = Satrec()
    sat.sgp4init(WGS72, "i", satnum, epoch.total_seconds() / 86400.0, 0.0, 0.0, 0.0, 1e-7,
                 0.0, np.radians(orbit.inclination_deg), np.radians(orbit.arg_latitude_deg), n_rad_min,
                 raan % (2 * np.pi))
    return export_tle(sat)


# ------------------------------------------------------------------------------------- moving frame
def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rodrigues(axis: np.ndarray, angle: float, v: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * np.dot(axis, v) * (1.0 - c)


@dataclass
class MovingFrame:
    """The measuring frame along a track of commanded directions ``c`` (T + 1, 3), unit vectors in the
    AUT's frame.  ``e0``, ``e1`` (T + 1, 3): the parallel-transported tangent axes at each ``c``;
    ``step_deg`` (T, 2): the commanded direction's displacement in step k, degrees, in the frame at k
    (axis 0 along-track at the start, axis 1 cross-track); ``rate_deg_s`` (T,): its angular rate."""

    c: np.ndarray
    step_s: float

    def __post_init__(self) -> None:
        c = _normalise(np.asarray(self.c, float))
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 2:
            raise ValueError("a track needs at least two unit vectors (T + 1, 3)")
        self.c = c
        n = c.shape[0]
        e0 = np.empty_like(c)
        first = c[1] - c[0].dot(c[1]) * c[0]
        if np.linalg.norm(first) < 1e-15:  # a track that starts at rest: any horizontal-ish axis
            first = np.cross([0.0, 0.0, 1.0], c[0])
            if np.linalg.norm(first) < 1e-12:
                first = np.array([1.0, 0.0, 0.0])
        e0[0] = _normalise(first - first.dot(c[0]) * c[0])
        angles = np.arctan2(np.linalg.norm(np.cross(c[:-1], c[1:]), axis=-1), np.einsum("ti,ti->t", c[:-1], c[1:]))
        for k in range(n - 1):  # transport: a loop over the T steps of one track, once per scenario
            axis = np.cross(c[k], c[k + 1])
            norm = np.linalg.norm(axis)
            e = e0[k] if norm < 1e-15 else _rodrigues(axis / norm, angles[k], e0[k])
            e0[k + 1] = _normalise(e - e.dot(c[k + 1]) * c[k + 1])
        self.e0 = e0
        self.e1 = np.cross(c, e0)
        d = c[1:] - np.einsum("ti,ti->t", c[:-1], c[1:])[:, None] * c[:-1]
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        direction = np.where(norm > 1e-15, d / np.where(norm > 0, norm, 1.0), 0.0)
        self.step_deg = np.degrees(angles)[:, None] * np.stack(
            [np.einsum("ti,ti->t", direction, e0[:-1]), np.einsum("ti,ti->t", direction, self.e1[:-1])], -1)
        self.rate_deg_s = np.degrees(angles) / self.step_s

    @property
    def n_steps(self) -> int:
        return self.c.shape[0] - 1

    def offsets_to_vectors(self, offsets_deg: np.ndarray, k: int) -> np.ndarray:
        """Unit vectors (..., 3) of offsets (..., 2) degrees from the commanded direction at step ``k``
        (azimuthal-equidistant: angular distance |offset| towards the offset's direction)."""
        x = np.radians(np.asarray(offsets_deg, float))
        rho = np.sqrt(np.sum(x * x, axis=-1, keepdims=True))
        sinc = np.where(rho > 1e-12, np.sin(rho) / np.where(rho > 0, rho, 1.0), 1.0)
        return np.cos(rho) * self.c[k] + sinc * (x[..., :1] * self.e0[k] + x[..., 1:2] * self.e1[k])

    def vectors_to_offsets(self, vectors: np.ndarray, k: int) -> np.ndarray:
        """Inverse of ``offsets_to_vectors``: offsets (..., 2), degrees, of unit vectors (..., 3)."""
        v = np.asarray(vectors, float)
        a, b = v @ self.e0[k], v @ self.e1[k]
        rho = np.arctan2(np.hypot(a, b), v @ self.c[k])
        s = np.hypot(a, b)
        scale = np.where(s > 1e-15, rho / np.where(s > 0, s, 1.0), 1.0)
        return np.degrees(np.stack([a * scale, b * scale], -1))


# ------------------------------------------------------------------------------------------- tracks
def pass_vectors_enu(orbit, site_lat_deg: float, site_lon_deg: float, times_s: np.ndarray,
                     ellipsoid: bool = False) -> np.ndarray:
    """Lines of sight (T, 3), east/north/up, from a ground site to the satellite at ``times_s``."""
    site = site_ecef_m(site_lat_deg, site_lon_deg, 0.0, ellipsoid=ellipsoid)
    return look_vectors_enu(orbit.ecef_m(times_s), site, site_lat_deg, site_lon_deg)


def scan_vectors(start_azel_deg, end_azel_deg, n: int, step_deg: float | None = None) -> np.ndarray:
    """A great-circle scan at constant rate from ``start`` to ``end`` (az, el in the AUT frame, degrees):
    ``n`` unit vectors (AUT frame: x along the array's u axis, y along v, z along the array normal), ``step_deg``
    apart (then holding at ``end``), or spread evenly from start to end (None)."""
    a, b = aut_vector(np.asarray(start_azel_deg, float)), aut_vector(np.asarray(end_azel_deg, float))
    omega = np.arccos(np.clip(a.dot(b), -1.0, 1.0))
    if omega < 1e-12:
        return np.repeat(a[None], n, axis=0)
    if step_deg is None:
        s = np.linspace(0.0, 1.0, n)[:, None]
    else:
        s = np.minimum(np.arange(n) * np.radians(step_deg) / omega, 1.0)[:, None]
    return (np.sin((1 - s) * omega) * a + np.sin(s * omega) * b) / np.sin(omega)


def aut_vector(azel_deg: np.ndarray) -> np.ndarray:
    """Unit vector (..., 3) of a direction (az, el) in the AUT frame, degrees: (u, v, w) = (cos el sin az,
    sin el, cos el cos az), the convention of ``patterns.direction_cosines`` (normal at az = el = 0)."""
    az, el = np.radians(azel_deg[..., 0]), np.radians(azel_deg[..., 1])
    return np.stack([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)], axis=-1)


def aut_azel_deg(vectors: np.ndarray) -> np.ndarray:
    """(az, el) in degrees (..., 2) of AUT-frame unit vectors (inverse of ``aut_vector``)."""
    v = np.asarray(vectors, float)
    return np.degrees(np.stack([np.arctan2(v[..., 0], v[..., 2]), np.arcsin(np.clip(v[..., 1], -1.0, 1.0))], -1))


def enu_to_aut(vectors_enu: np.ndarray, normal_azel_deg=(0.0, 90.0)) -> np.ndarray:
    """East/north/up unit vectors (..., 3) in the frame of a flat array whose normal points at
    ``normal_azel_deg`` (site azimuth from north, elevation): w along the normal, v towards the zenith's
    side of it (or north for a zenith-facing array), u = v x w completes the right-handed frame."""
    az, el = np.radians(normal_azel_deg[0]), np.radians(normal_azel_deg[1])
    w = np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    up = np.array([0.0, 1.0, 0.0]) if abs(np.sin(el)) > 1 - 1e-9 else np.array([0.0, 0.0, 1.0])
    v = _normalise(up - up.dot(w) * w)
    u = np.cross(v, w)
    return np.stack([vectors_enu @ u, vectors_enu @ v, vectors_enu @ w], axis=-1)


def epoch_plus(epoch_utc: datetime, seconds: float) -> datetime:
    return epoch_utc + timedelta(seconds=float(seconds))
