"""The scenario schema: the typed sections of the YAML files in ``env/`` (``ScenarioConfig``).

A scenario names the AUT (its pattern; env/aut_schema.py), the test geometry, the probe noise, the de-pointing motion, the
estimator, the reward and the episode.  Loading one (a YAML, a setting, overrides) is env/config.py's
``load_scenario``; the measurement-system settings are env/settings.py.  Every field documents its unit and range
(``Field(description=...)``; ``depoint config show`` prints them).  Besides each field's own range the
model rejects physically impossible combinations (``ScenarioConfig._physics``): a collision distance no
formation fits in the test area, a search window or step wider than the area, steering outside the
array's scan range, a dish whose beam never drops 3 dB inside the modelled extent, an unstable motion
discretisation.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Union

from pydantic import Discriminator, Field, Tag, model_validator

from ..config_utils import Finite, StrictModel
from .aut_schema import ULAAUT, URAAUT, AUTConfig, MeasuredAUT, ParabolicAUT  # noqa: F401  (re-exported)
from .beyond_config import LandMotionConfig, ShipMotionConfig, TrackConfig, UAVConfig
from .limits import (
    DISH_U3,
    MAX_CANDIDATES,
    MIN_DISH_EXTENT_DEG,
    SCAN_LIMIT_DEG,
    SPEED_OF_LIGHT_M_S,
    max_collision_distance_deg,
)
from .plausibility import check_beyond_plausible


class GeometryConfig(StrictModel):
    dims: Literal[1, 2] = Field(1, description="angular dimensions: 1 (a 1D cut) or 2 (azimuth/elevation)")
    n_uavs: int = Field(2, ge=2, le=8, description="probe UAVs, 2..8")
    area_halfwidth_deg: Finite = Field(
        5.0, gt=0, le=30, description="UAVs stay inside [-area, area] degrees per axis around the nominal "
                                      "(evaluation) direction, (0, 30]")
    max_step_deg: Finite = Field(0.1, gt=0, le=5, description="the largest displacement a UAV makes in one "
                                                             "step, degrees per axis, (0, 5] and <= the area's "
                                                             "width")
    collision_distance_deg: Finite = Field(
        0.1, ge=0, le=10, description="UAVs closer than this count as a collision pair (paper: 0.1), degrees, "
                                      "[0, 10]; n_uavs of them must fit into the area that far apart")


class NoiseConfig(StrictModel):
    peak_snr_db: Finite = Field(30.0, ge=-20, le=100, description="SNR of a probe at the beam peak, dB, "
                                                                 "[-20, 100]")
    n_samples: int = Field(1, ge=1, le=10_000, description="power samples averaged per measurement, 1..10000")
    extra_sigma_db: Finite = Field(0.0, ge=0, le=20, description="extra Gaussian measurement noise (scintillation, "
                                                                "calibration), dB RMS, [0, 20]")
    position_error_deg: Finite = Field(0.0, ge=0, le=1, description="UAV position error (e.g. RTK), degrees RMS "
                                                                   "per axis, [0, 1]: the probe measures at a "
                                                                   "slightly wrong place")


class MotionConfig(StrictModel):
    kind: Literal["random_acceleration"] = Field(
        "random_acceleration", description="de-pointing model: random_acceleration (the paper's, this section); "
                                           "ship or land: driven by the vehicle through a tracking loop "
                                           "(env/beyond_config.py)")
    step_s: Finite = Field(0.1, gt=0, le=10, description="time step of the simulation, seconds, (0, 10]")
    natural_freq_hz: Finite = Field(0.05, gt=0, le=10, description="natural frequency of the de-pointing "
                                                                  "oscillator, Hz, (0, 10]; the discretisation "
                                                                  "needs natural_freq_hz * step_s < 1/pi and "
                                                                  "below the damping's stability limit")
    damping: Finite = Field(0.5, gt=0, le=10, description="damping ratio of the de-pointing oscillator, (0, 10]")
    rms_deg: Finite = Field(0.6, ge=0, le=10, description="stationary RMS de-pointing per axis, degrees, [0, 10]")

    def stability_limit(self) -> float:
        """The largest natural_freq_hz * step_s of a stable semi-implicit Euler step at this damping:
        with x = 2 pi f dt, A has det 1 - 2 zeta x and trace 2 - x^2 - 2 zeta x, so |eigenvalues| < 1
        iff x^2 + 4 zeta x < 4 (which implies zeta x < 1 and x < 2)."""
        z = self.damping
        return 2.0 * (math.sqrt(z * z + 1.0) - z) / (2.0 * math.pi)

    @model_validator(mode="after")
    def _stable(self) -> MotionConfig:
        fdt, limit = self.natural_freq_hz * self.step_s, self.stability_limit()
        if not fdt < limit:
            raise ValueError(
                f"natural_freq_hz * step_s = {fdt:.4g} makes the de-pointing discretisation unstable at "
                f"damping {self.damping:g}: allowed natural_freq_hz * step_s < {limit:.4g} "
                f"(< 1/pi = 0.3183 at zero damping); lower the frequency or the step")
        return self


def _motion_kind(value: Any) -> str:
    """The motion section's kind; a section without one is the paper's random-acceleration model."""
    if isinstance(value, dict):
        return value.get("kind", "random_acceleration")
    return getattr(value, "kind", "random_acceleration")


#: ``motion``: the paper's random-acceleration model, or a vehicle-driven one (issue 10)
MotionUnion = Annotated[Union[Annotated[MotionConfig, Tag("random_acceleration")],
                              Annotated[ShipMotionConfig, Tag("ship")], Annotated[LandMotionConfig, Tag("land")]],
                        Discriminator(_motion_kind)]


class EstimatorConfig(StrictModel):
    search_halfwidth_deg: Finite = Field(1.5, gt=0, le=30, description="candidate window half-width around the "
                                                                      "prior, degrees per axis, (0, 30] and <= "
                                                                      "geometry.area_halfwidth_deg")
    prior: Literal["centre", "previous", "nominal"] = Field(
        "centre", description="centre of the search window: the UAV formation's centre; or the previous "
                              "estimate (tracks further but, once a sidelobe match pulls it off the main lobe, "
                              "it may never come back); or the nominal direction 0 (a fixed window: it needs a "
                              "half-width of ~3x the motion RMS, and cannot be dragged away by a formation "
                              "that follows its own estimate)")
    prior_limit_deg: Finite | None = Field(
        None, gt=0, le=30, description="clip the window's centre to [-limit, limit] per axis, degrees, (0, 30] "
                                       "and <= geometry.area_halfwidth_deg: the plausible de-pointing range (a "
                                       "few motion RMS), so a formation that starts far from the beam still "
                                       "searches where the beam can be (acquisition); null: unclipped")
    refine: bool = Field(False, description="parabolic sub-grid refinement of the best candidate, per axis")
    matcher: Literal["fast", "grid"] = Field(
        "fast", description="how the best candidate is found: fast -- branch and bound "
                            "(physics/fast_matcher.py): exactly the grid search's point, bounding blocks of "
                            "candidates so that few are evaluated (2D dish and planar array, batches of 8+ "
                            "envs; otherwise the full window); grid -- the reference: the cost of every "
                            "candidate of the window")
    gain_offset: Literal["unknown", "calibrated"] = Field(
        "unknown", description="the AUT's received level (EIRP, path loss, probe gain): unknown -- matched as a "
                               "free common offset, so N probes determine N - 1 unknowns (2 probes cannot fix "
                               "a 2D de-pointing in one step); or calibrated -- measured before the test (e.g. "
                               "a pass through the beam peak), known to within calibration_error_db")
    calibration_error_db: Finite = Field(0.2, ge=0, le=10, description="RMS error of a calibrated reference "
                                                                      "level, dB, [0, 10], drawn once per "
                                                                      "episode (gain_offset: calibrated)")


class BayesPowersTrackerConfig(StrictModel):
    """The particle filter on the raw powers as the observation's tracker (``observation.tracker:
    bayes_powers``; ``physics/trackers/particle.py``); the defaults are the 2-UAV 2D unknown-level row's
    tuned ones (docs/results/trackers/tracker_params_2d_2uav.json)."""

    q_scale: Finite = Field(4.0, gt=0, le=1e4, description="process noise of its random-acceleration model "
                                                          "over the scenario's, (0, 10000]")
    level_memory: Finite = Field(1.0, ge=0, le=1, description="how long the unknown received level is taken "
                                                             "to stay the same: 0 a new level every step, 1 "
                                                             "one per episode, [0, 1]")
    n_particles: int = Field(4000, ge=100, le=100_000, description="particles per env, 100..100000 (fewer: "
                                                                   "faster, and lost lock more often)")


class ObservationConfig(StrictModel):
    include_estimate: bool = Field(
        False, description="append the pattern matcher's de-pointing estimate (d columns, degrees) to every "
                           "observation row. Off in the paper's setting (positions, powers, evaluation angle); "
                           "on, the GRU starts from the measurement the test system makes anyway instead of "
                           "re-deriving it from raw powers")
    include_kalman: bool = Field(
        False, description="also append a Kalman tracker's filtered de-pointing and its standard deviation (2 d "
                           "columns, degrees; physics.kalman: the exact motion model, each match weighted by its "
                           "CRB): the classical optimum on the matches, which the GRU then refines as a "
                           "residual (needs include_estimate)")
    tracker: Literal["kalman", "bayes_powers"] = Field(
        "kalman", description="the tracker of include_kalman's columns and of action.anchor kalman: kalman -- "
                              "the Kalman filter on each step's match; bayes_powers -- the particle filter on "
                              "the raw probe powers (observation.bayes_powers; the model-based limit of the "
                              "2-UAV 2D rows, ~4-6 ms per env step at 4000 particles)")
    bayes_powers: BayesPowersTrackerConfig = Field(default_factory=BayesPowersTrackerConfig,
                                                   description="the bayes_powers tracker's parameters")


class ActionConfig(StrictModel):
    mode: Literal["step", "offset"] = Field(
        "step", description="what an action in [-1, 1] per axis means: step (the paper's setting) -- a "
                            "displacement of action * geometry.max_step_deg; offset -- the UAV's next position "
                            "relative to the latest measured de-pointing, estimate + action * offset_range_deg "
                            "with the offsets' mean removed (the formation is centred on the measurement), "
                            "reached no faster than geometry.max_step_deg per axis and step (the paper's "
                            "'position to go in the next time step' in the frame of the measurement; needs "
                            "observation.include_estimate)")
    offset_range_deg: Finite = Field(2.0, gt=0, le=10, description="offset mode: the offset of action 1, "
                                                                  "degrees per axis, (0, 10] and <= the "
                                                                  "area's width")
    base: Literal["none", "crb"] = Field(
        "none", description="offset mode only: none -- the action is the offset itself; crb -- the action is a "
                            "residual on the CRB-optimal centred formation (residual policy learning: action 0 "
                            "is the classical formation, and the actor learns what improves on it)")
    anchor: Literal["match", "kalman"] = Field(
        "match", description="offset mode only: the measurement the formation is built around: match -- the "
                             "latest per-step match; kalman -- the Kalman tracker's prediction of the "
                             "de-pointing at the next step (where the beam will be when the UAVs arrive; needs "
                             "observation.include_kalman)")
    base_radius_scale: Finite = Field(
        1.0, gt=0, le=10, description="action.base crb: the base formation's offsets from the beam times this, "
                                      "(0, 10] (1: the CRB-optimal pair; a turning pair commanded wider keeps up with "
                                      "its turn at the UAVs' speed limit: evaluation/bayes_scan.py)")
    base_rotation_deg_per_step: Finite = Field(
        0.0, ge=-180, le=180, description="action.base crb, 2D: the base formation turned about the beam by this "
                                          "many degrees per step (a conical scan; 0: fixed), [-180, 180]")


class RewardConfig(StrictModel):
    start_step: int = Field(50, ge=0, le=100_000, description="first step of an episode that is rewarded and "
                                                              "scored (the de-pointing RMSE counts steps >= "
                                                              "it), 0..100000 and < episode.length")
    collision_penalty: Finite = Field(0.1, ge=0, le=100, description="reward penalty per colliding UAV pair "
                                                                    "and step (degrees of error it is worth), "
                                                                    "[0, 100]")


class EpisodeConfig(StrictModel):
    length: int = Field(1000, ge=2, le=100_000, description="steps per episode (then truncated), 2..100000")
    history: int = Field(5, ge=1, le=100, description="observation rows per agent observation (the GRU's "
                                                      "window, oldest first; padded at an episode's start), 1..100")


class ScenarioConfig(StrictModel):
    name: str = Field("scenario", min_length=1, max_length=100,
                      description="scenario name (run folder and MLflow experiment depoint/<name>), 1-100 chars")
    aut: AUTConfig = Field(default_factory=ParabolicAUT, description="the antenna under test (kind: parabolic, "
                                                                     "ula, ura or measured)")
    geometry: GeometryConfig = Field(default_factory=GeometryConfig, description="test geometry and UAVs")
    noise: NoiseConfig = Field(default_factory=NoiseConfig, description="probe measurement noise")
    motion: MotionUnion = Field(default_factory=MotionConfig, description="de-pointing motion of the AUT beam "
                                                                          "(kind: random_acceleration, ship, land)")
    estimator: EstimatorConfig = Field(default_factory=EstimatorConfig, description="the pattern matcher")
    observation: ObservationConfig = Field(default_factory=ObservationConfig, description="observation columns")
    action: ActionConfig = Field(default_factory=ActionConfig, description="what an action means")
    reward: RewardConfig = Field(default_factory=RewardConfig, description="reward, eq. (5)-(7)")
    episode: EpisodeConfig = Field(default_factory=EpisodeConfig, description="episode length and history")
    track: TrackConfig | None = Field(None, description=(
        "a moving commanded direction (kind: orbit, tle or scan; env/beyond_config.py); null: fixed, as in "
        "the paper"))
    uav: UAVConfig | None = Field(None, description=(
        "real UAVs: speed/acceleration limits, GNSS error, gusts and separation in metres at a range; "
        "null: the paper's perfect control"))

    def is_residual(self) -> bool:
        """Whether actions are a residual on a base formation (``action.mode: offset`` with an
        ``action.base``): the one test of "a residual policy" (the env's base formation, the residual gate,
        evaluate's zero-residual condition)."""
        return self.action.mode == "offset" and self.action.base != "none"

    @model_validator(mode="after")
    def _dims_match_aut(self) -> ScenarioConfig:
        if self.aut.kind == "ula" and self.geometry.dims != 1:
            raise ValueError("aut.kind 'ula' is a 1D array: geometry.dims must be 1 (use 'ura' for 2D)")
        if self.aut.kind == "ura" and self.geometry.dims != 2:
            raise ValueError("aut.kind 'ura' is a 2D array: geometry.dims must be 2 (use 'ula' for 1D)")
        if self.reward.start_step >= self.episode.length:
            raise ValueError("reward.start_step must be smaller than episode.length")
        if self.action.mode == "offset" and not self.observation.include_estimate:
            raise ValueError("action.mode 'offset' places UAVs relative to the measured de-pointing: set "
                             "observation.include_estimate: true so the policy observes it (allowed: "
                             "action.mode 'step' with either setting)")
        if self.observation.include_kalman and not self.observation.include_estimate:
            raise ValueError("observation.include_kalman filters the matcher's estimate: set "
                             "observation.include_estimate: true as well")
        if self.action.anchor == "kalman" and not self.observation.include_kalman:
            raise ValueError("action.anchor 'kalman' builds the formation around the Kalman tracker's "
                             "prediction: set observation.include_kalman: true (or action.anchor: match)")
        if self.action.base != "none" and self.action.mode != "offset":
            raise ValueError(f"action.base {self.action.base!r} is a formation for offset actions: set "
                             "action.mode: offset, or action.base: none")
        if self.observation.tracker != "kalman" and not self.observation.include_kalman:
            raise ValueError(f"observation.tracker {self.observation.tracker!r} is the tracker of the "
                             "include_kalman columns: set observation.include_kalman: true (or tracker: kalman)")
        turned = self.action.base_rotation_deg_per_step != 0 or self.action.base_radius_scale != 1
        if turned and not self.is_residual():
            raise ValueError("action.base_rotation_deg_per_step / base_radius_scale shape the base formation: "
                             "set action.mode: offset and action.base: crb (or leave them at 0 / 1)")
        if self.action.base_rotation_deg_per_step != 0 and self.geometry.dims != 2:
            raise ValueError(f"action.base_rotation_deg_per_step {self.action.base_rotation_deg_per_step:g}: a "
                             f"formation turns about the beam in 2D only (geometry.dims {self.geometry.dims}); "
                             "allowed 0 in 1D")
        return self

    @model_validator(mode="after")
    def _physics(self) -> ScenarioConfig:
        """Combinations no measurement can have, each named with its allowed range."""
        g, a = self.geometry, self.geometry.area_halfwidth_deg
        width = 2.0 * a
        if g.max_step_deg > width:
            raise ValueError(f"geometry.max_step_deg {g.max_step_deg:g} is larger than the test area "
                             f"(2 * geometry.area_halfwidth_deg = {width:g} deg): allowed (0, {width:g}]")
        fits = max_collision_distance_deg(g.dims, g.n_uavs, a)
        if g.collision_distance_deg > fits:
            raise ValueError(
                f"geometry.collision_distance_deg {g.collision_distance_deg:g} deg: no formation of "
                f"{g.n_uavs} UAVs fits into the {g.dims}D test area (half-width {a:g} deg) that far apart, so "
                f"every step would collide: allowed [0, {fits:.4g}] (or a larger geometry.area_halfwidth_deg)")
        est = self.estimator
        if est.search_halfwidth_deg > a:
            raise ValueError(f"estimator.search_halfwidth_deg {est.search_halfwidth_deg:g}: the search window "
                             f"is wider than the test area (geometry.area_halfwidth_deg {a:g}): allowed (0, {a:g}]")
        if est.prior_limit_deg is not None and est.prior_limit_deg > a:
            raise ValueError(f"estimator.prior_limit_deg {est.prior_limit_deg:g} lies outside the test area "
                             f"(geometry.area_halfwidth_deg {a:g}): allowed (0, {a:g}] or null")
        step = self.aut.candidate_step_deg if self.aut.kind == "measured" else (
            0.01 if self.aut.kind == "ula" else 0.05)
        n_cand = (2 * round(est.search_halfwidth_deg / step) + 1) ** g.dims
        if n_cand > MAX_CANDIDATES:
            top = ((MAX_CANDIDATES ** (1.0 / g.dims)) - 1) / 2 * step
            raise ValueError(f"estimator.search_halfwidth_deg {est.search_halfwidth_deg:g} gives {n_cand} "
                             f"candidates of {step:g} deg per step (at most {MAX_CANDIDATES}): allowed (0, "
                             f"{top:.3g}] in {g.dims}D")
        if self.action.mode == "offset" and self.action.offset_range_deg > width:
            raise ValueError(f"action.offset_range_deg {self.action.offset_range_deg:g} is larger than the test "
                             f"area (2 * geometry.area_halfwidth_deg = {width:g} deg): allowed (0, {width:g}]")
        aut = self.aut
        if aut.kind == "parabolic":
            extent = max(MIN_DISH_EXTENT_DEG, width + 1.0)
            hpbw = aut.hpbw_deg()
            if hpbw is None or hpbw / 2.0 > extent:
                lam = SPEED_OF_LIGHT_M_S / aut.frequency_hz
                d_min = DISH_U3[aut.taper_p] * lam / (math.pi * math.sin(math.radians(extent)))
                got = "never drops 3 dB" if hpbw is None else f"drops 3 dB only {hpbw / 2:.3g} deg off axis"
                raise ValueError(
                    f"aut.diameter_m {aut.diameter_m:g} at aut.frequency_hz {aut.frequency_hz:g}: the dish is so "
                    f"small for its wavelength ({lam * 100:.3g} cm) that its pattern {got}, beyond the modelled "
                    f"{extent:g} deg: allowed aut.diameter_m >= {d_min:.3g} m at this frequency and taper")
            if hpbw < 2 * 0.05:
                raise ValueError(
                    f"aut.diameter_m {aut.diameter_m:g} at aut.frequency_hz {aut.frequency_hz:g}: the beam (HPBW "
                    f"{hpbw:.3g} deg) is narrower than two steps of the 0.05 deg reference pattern, which cannot "
                    f"resolve it: allowed a half-power beamwidth >= 0.1 deg (a smaller dish or lower frequency)")
        if aut.kind == "ula":
            reach = abs(aut.evaluation_angle_deg) + a + 0.5  # the steering library spans area + 0.5 deg
            if reach > SCAN_LIMIT_DEG:
                top = SCAN_LIMIT_DEG - a - 0.5
                raise ValueError(
                    f"aut.evaluation_angle_deg {aut.evaluation_angle_deg:g}: the beam is steered over "
                    f"evaluation +- (geometry.area_halfwidth_deg + 0.5) = up to {reach:g} deg, outside the array's "
                    f"scan range +-{SCAN_LIMIT_DEG:g} deg: allowed |evaluation_angle_deg| <= {max(top, 0):g} at "
                    f"this area")
        if aut.kind == "ura":
            az, el = (abs(x) + a for x in aut.evaluation_angle_deg)
            off = math.degrees(math.acos(min(1.0, math.cos(math.radians(az)) * math.cos(math.radians(el)))))
            if off > SCAN_LIMIT_DEG:
                raise ValueError(
                    f"aut.evaluation_angle_deg {tuple(aut.evaluation_angle_deg)}: with the de-pointing over the "
                    f"test area (+-{a:g} deg per axis) the beam is steered up to {off:.3g} deg from the array "
                    f"normal, outside the array's scan range {SCAN_LIMIT_DEG:g} deg: allowed evaluation angles "
                    f"with (|az| + area, |el| + area) within {SCAN_LIMIT_DEG:g} deg of the normal")
        return self

    @model_validator(mode="after")
    def _beyond(self) -> ScenarioConfig:
        """The beyond-the-paper sections (env/beyond_config.py) against the rest of the scenario."""
        if self.track is not None:
            if self.aut.kind == "ula":
                raise ValueError("track: a moving commanded direction is modelled for a dish (aut.kind parabolic "
                                 "or measured) or a planar array (ura), not the 1D ULA library")
            if self.track.kind == "scan":
                if self.aut.kind != "ura":
                    raise ValueError("track.kind scan steers an ESA: set aut.kind ura (or use an orbit/tle track)")
                a = self.geometry.area_halfwidth_deg
                for end in (self.track.start_deg, self.track.end_deg):
                    off = math.degrees(math.acos(math.cos(math.radians(end[0])) * math.cos(math.radians(end[1]))))
                    if off + a > SCAN_LIMIT_DEG:
                        raise ValueError(
                            f"track: the scan reaches {off:.3g} deg from the array normal, and with the test area "
                            f"(+-{a:g} deg) the beam leaves the scan range {SCAN_LIMIT_DEG:g} deg: allowed scan "
                            f"ends within {SCAN_LIMIT_DEG - a:g} deg of the normal")
        if self.uav is not None and self.noise.position_error_deg > 0:
            raise ValueError("noise.position_error_deg: with a uav section the position error is "
                             "uav.position_error_m (metres at uav.range_m); set noise.position_error_deg: 0")
        check_beyond_plausible(self)  # horizon, far field, formation fit (issue 22)
        return self

