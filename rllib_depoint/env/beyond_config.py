"""Scenario sections beyond the paper (issue 10): a moving commanded direction (``track``: a satellite pass
or an ESA scan profile), real UAVs (``uav``: speed and acceleration limits, GNSS/RTK error, gusts and the
separation in metres at a range), and vehicle-driven de-pointing (``motion.kind: ship | land`` beside the
paper's ``random_acceleration``).  Every section is off by default: the paper's scenarios do not change.

Units: angles in degrees, distances in metres (``altitude_km`` and ``cross_track_km`` in kilometres, as
orbits are given), rates per second.  The physics is in ``physics.orbit``, ``physics.uav``,
``physics.vehicle`` and ``physics.esa_scan``; how the env uses it in ``env.beyond``.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal, Union

from pydantic import Field, field_validator, model_validator

from ..config_utils import Finite, StrictModel

#: a direction's (azimuth, elevation), degrees: azimuth [-360, 360], elevation [-90, 90]
AzEl = tuple[Annotated[Finite, Field(ge=-360, le=360)], Annotated[Finite, Field(ge=-90, le=90)]]
#: a scan direction (az, el) in the AUT frame, degrees, each within 80 deg of the array normal
ScanAzEl = tuple[Annotated[Finite, Field(ge=-80, le=80)], Annotated[Finite, Field(ge=-80, le=80)]]


# ------------------------------------------------------------------------------------------ tracks
class _TrackBase(StrictModel):
    start_s: Finite | None = Field(None, ge=-7200, le=7200, description=(
        "episode start relative to the pass's culmination, seconds, [-7200, 7200]; null: the episode is "
        "centred on the culmination"))
    aut_normal_azel_deg: AzEl = Field((0.0, 90.0), description=(
        "planar arrays (aut.kind ura) only: the array normal's (azimuth from north, elevation) at the site, "
        "degrees; (0, 90): a flat array facing the zenith, u east, v north"))


class OrbitTrackConfig(_TrackBase):
    """A circular orbit seen from a ground site under it (physics.orbit.CircularOrbit)."""

    kind: Literal["orbit"] = Field("orbit", description="track type: a circular orbit over a ground site")
    altitude_km: Finite = Field(550.0, ge=150, le=40_000, description="orbit altitude, km, [150, 40000]")
    inclination_deg: Finite = Field(53.0, ge=0, le=180, description="orbit inclination, degrees, [0, 180]")
    raan_deg: Finite = Field(0.0, ge=-360, le=360, description="right ascension of the ascending node at "
                                                              "t = 0 (Greenwich then on the inertial x axis), "
                                                              "degrees")
    arg_latitude_deg: Finite = Field(20.0, ge=-360, le=360, description=(
        "argument of latitude at the culmination, degrees: where on the orbit the pass happens (the site's "
        "latitude is asin(sin(arg) sin(inclination)))"))
    earth_rotation: bool = Field(True, description="the site turns with the Earth (false: the textbook "
                                                   "non-rotating zenith rate sqrt(mu / r) / h)")
    cross_track_km: Finite = Field(0.0, ge=-3000, le=3000, description=(
        "the site's distance from the ground track, km, [-3000, 3000]: 0 is a zenith pass"))


class TLETrackConfig(_TrackBase):
    """A two-line element set propagated offline with SGP4, seen from a site (WGS84)."""

    kind: Literal["tle"] = Field("tle", description="track type: a TLE propagated with SGP4")
    line1: str = Field(description="TLE line 1 (69 characters)")
    line2: str = Field(description="TLE line 2 (69 characters)")
    epoch_utc: datetime = Field(description="search the first pass from this UTC time (ISO 8601)")
    site_lat_deg: Finite = Field(ge=-90, le=90, description="site geodetic latitude, degrees")
    site_lon_deg: Finite = Field(ge=-180, le=360, description="site longitude, degrees east")
    min_elevation_deg: Finite = Field(10.0, ge=0, lt=90, description="a pass must rise above this, degrees")
    search_hours: Finite = Field(24.0, gt=0, le=240, description="how far after epoch_utc to search, hours")

    @field_validator("line1", "line2")
    @classmethod
    def _tle_line(cls, v: str) -> str:
        if len(v.strip()) < 60:
            raise ValueError("a TLE line has 69 characters")
        return v


class ScanTrackConfig(StrictModel):
    """An ESA scan profile: the commanded direction sweeps a great circle at ``rate_deg_s`` from
    ``start_deg`` to ``end_deg`` (az, el in the AUT's frame: normal at (0, 0)), then holds there."""

    kind: Literal["scan"] = Field("scan", description="track type: an ESA scan profile")
    start_deg: ScanAzEl = Field((-50.0, 0.0), description="commanded (az, el) at the start, "
                                                                      "degrees in the AUT frame, |.| <= 80")
    end_deg: ScanAzEl = Field((50.0, 0.0), description="commanded (az, el) at the end, degrees, "
                                                                  "|.| <= 80")
    rate_deg_s: Finite = Field(1.0, gt=0, le=90, description="scan rate, deg/s, (0, 90]")

    @field_validator("start_deg", "end_deg")
    @classmethod
    def _in_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if max(abs(v[0]), abs(v[1])) > 80:
            raise ValueError("scan directions must lie within 80 deg of the array normal")
        return v


TrackConfig = Annotated[Union[OrbitTrackConfig, TLETrackConfig, ScanTrackConfig], Field(discriminator="kind")]


# -------------------------------------------------------------------------------------------- UAVs
class GustConfig(StrictModel):
    rms_m: Finite = Field(0.15, ge=0, le=20, description=(
        "stationary RMS of the gust displacement (position-hold error in wind) per axis, metres, [0, 20]"))
    time_constant_s: Finite = Field(1.5, gt=0, le=600, description=(
        "correlation time of the gust displacement, seconds, (0, 600]"))


class UAVConfig(StrictModel):
    """Real UAVs at ``range_m`` from the AUT (physics.uav); angle = distance / range."""

    range_m: Finite = Field(60.0, gt=1, le=100_000, description="distance AUT - UAVs, metres (far field)")
    max_speed_m_s: Finite = Field(3.0, gt=0, le=100, description="the UAV's own speed limit, m/s, (0, 100]")
    max_accel_m_s2: Finite | None = Field(3.0, gt=0, le=100, description=(
        "the UAV's acceleration limit, m/s^2, (0, 100]; null: unlimited"))
    position_error_m: Finite = Field(0.0, ge=0, le=10, description=(
        "GNSS/RTK position error, metres RMS per axis, [0, 10] (replaces noise.position_error_deg)"))
    separation_m: Finite | None = Field(None, ge=0, le=1000, description=(
        "UAVs closer than this count as a collision pair, metres; null: geometry.collision_distance_deg"))
    gust: GustConfig | None = Field(None, description="wind gusts (OU displacement, physics.uav); null: calm")


# ------------------------------------------------------------------------------------ vehicle motion
class LoopConfig(StrictModel):
    order: Literal[1, 2] = Field(2, description="1: type-1 loop s/(s+w); 2: type-2 PI loop")
    bandwidth_hz: Finite = Field(1.0, gt=0, le=20, description="loop bandwidth (order 1) or natural frequency "
                                                              "(order 2), Hz, (0, 20]")
    damping: Finite = Field(0.7, gt=0, le=5, description="order 2: damping ratio, (0, 5]")


class _VehicleMotionBase(StrictModel):
    step_s: Finite = Field(0.1, gt=0, le=10, description="time step of the simulation, seconds, (0, 10]")
    los_azimuth_deg: Finite = Field(90.0, ge=-360, le=360, description=(
        "line of sight's bearing relative to the bow/front, degrees towards port"))
    los_elevation_deg: Finite = Field(30.0, ge=0, le=90, description="line of sight's elevation, degrees")
    axis: Literal["cross_elevation", "elevation"] = Field("elevation", description="1D scenarios: the axis measured")
    loop: LoopConfig = Field(default_factory=LoopConfig, description="the antenna's tracking loop")


class ShipMotionConfig(_VehicleMotionBase):
    """A ship's roll and pitch through the tracking loop (physics.vehicle.ShipMotion)."""

    kind: Literal["ship"] = Field("ship", description="de-pointing model: a ship's roll and pitch")
    sea_state: int | None = Field(4, ge=1, le=6, description=(
        "sea state 1-6: roll and pitch amplitudes from physics.vehicle.SEA_STATES unless given below"))
    roll_amplitude_deg: Finite | None = Field(None, ge=0, le=45, description="roll amplitude, degrees")
    roll_period_s: Finite = Field(10.0, gt=0.5, le=60, description="roll period, seconds")
    pitch_amplitude_deg: Finite | None = Field(None, ge=0, le=30, description="pitch amplitude, degrees")
    pitch_period_s: Finite = Field(6.0, gt=0.5, le=60, description="pitch period, seconds")
    yaw_amplitude_deg: Finite = Field(0.0, ge=0, le=30, description="yaw amplitude, degrees")
    yaw_period_s: Finite = Field(12.0, gt=0.5, le=120, description="yaw period, seconds")
    components: int = Field(1, ge=1, le=16, description="sinusoids per degree of freedom (1: regular sea)")
    period_spread: Finite = Field(0.15, ge=0, lt=1, description="irregular sea: relative spread of the periods")

    @model_validator(mode="after")
    def _amplitudes(self) -> ShipMotionConfig:
        if self.sea_state is None and (self.roll_amplitude_deg is None or self.pitch_amplitude_deg is None):
            raise ValueError("motion: give sea_state or both roll_amplitude_deg and pitch_amplitude_deg")
        return self


class LandMotionConfig(_VehicleMotionBase):
    """A land vehicle's turns and bumps through the tracking loop (physics.vehicle.LandVehicleMotion)."""

    kind: Literal["land"] = Field("land", description="de-pointing model: a land vehicle's turns and bumps")
    turns_per_min: Finite = Field(2.0, ge=0, le=60, description="turns per minute on average, [0, 60] and "
                                                               "< 60 / turn_duration_s (one at a time)")
    turn_rate_deg_s: Finite = Field(15.0, ge=0, le=90, description="yaw rate during a turn, deg/s")
    turn_duration_s: Finite = Field(4.0, gt=0, le=60, description="duration of a turn, seconds")
    steering_time_s: Finite = Field(0.5, ge=0, le=10, description="first-order steering lag, seconds")
    bumps_per_s: Finite = Field(0.3, ge=0, le=10, description="bumps per second (Poisson)")
    bump_amplitude_deg: Finite = Field(0.5, ge=0, le=20, description="RMS peak attitude of a bump, degrees")
    bump_freq_hz: Finite = Field(1.5, gt=0, le=50, description="suspension natural frequency, Hz, (0, 50] and "
                                                               "below the Nyquist frequency 0.5 / step_s")
    bump_damping: Finite = Field(0.3, gt=0, lt=1, description="suspension damping ratio, (0, 1)")

    @model_validator(mode="after")
    def _turns_fit(self) -> LandMotionConfig:
        if self.turns_per_min * self.turn_duration_s >= 60.0:
            raise ValueError(f"motion: {self.turns_per_min:g} turns of {self.turn_duration_s:g} s per minute do "
                             f"not fit one at a time: allowed turns_per_min < {60.0 / self.turn_duration_s:.3g}")
        if self.bump_freq_hz * self.step_s >= 0.5:
            raise ValueError(f"motion.bump_freq_hz {self.bump_freq_hz:g} is above the Nyquist frequency of "
                             f"step_s {self.step_s:g} s: allowed < {0.5 / self.step_s:g} Hz")
        return self
