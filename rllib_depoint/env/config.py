"""Typed scenario configuration: the schema of the YAML files in ``env/``.

A scenario names the AUT (its pattern), the test geometry, the probe noise, the de-pointing motion, the
estimator, the reward and the episode.  ``load_scenario`` reads a YAML path or a dict, applies overrides
(e.g. ``n_uavs``), validates, and raises ``ConfigError`` naming any bad field and its allowed values.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import Field, model_validator

from ..config_utils import StrictModel, apply_dotted_overrides, deep_update, source_data, validate
from ..errors import ConfigError


class ParabolicAUT(StrictModel):
    """Parabolic dish, (1 - r^2)^p aperture illumination."""

    kind: Literal["parabolic"] = "parabolic"
    diameter_m: float = Field(0.6, gt=0)
    frequency_hz: float = Field(14.25e9, gt=0)
    taper_p: int = Field(1, ge=0, le=4)


class ULAAUT(StrictModel):
    """Uniform linear array steered to ``evaluation_angle_deg`` + de-pointing (1D only)."""

    kind: Literal["ula"] = "ula"
    n_elements: int = Field(16, ge=2, le=512)
    spacing_wl: float = Field(0.5, gt=0, le=4)
    taper: Literal["uniform", "taylor"] = "uniform"
    taylor_sidelobe_db: float = Field(-30.0, lt=0)
    element_exponent_q: float = Field(1.0, ge=0)
    evaluation_angle_deg: float = Field(5.0, ge=-60, le=60)


class URAAUT(StrictModel):
    """Rectangular planar array (2D electronically steered)."""

    kind: Literal["ura"] = "ura"
    n_x: int = Field(12, ge=2, le=128)
    n_y: int = Field(12, ge=2, le=128)
    spacing_wl: float = Field(0.5, gt=0, le=4)
    taper: Literal["uniform", "taylor"] = "uniform"
    taylor_sidelobe_db: float = Field(-30.0, lt=0)
    element_exponent_q: float = Field(1.0, ge=0)
    evaluation_angle_deg: tuple[float, float] = (0.0, 5.0)


class MeasuredAUT(StrictModel):
    """A measured pattern file (CSV or NPZ, see ``rllib_depoint.physics.pattern_file``)."""

    kind: Literal["measured"] = "measured"
    path: str
    candidate_step_deg: float = Field(0.05, gt=0)


AUTConfig = Annotated[Union[ParabolicAUT, ULAAUT, URAAUT, MeasuredAUT], Field(discriminator="kind")]


class GeometryConfig(StrictModel):
    dims: Literal[1, 2] = 1
    n_uavs: int = Field(2, ge=2, le=8)
    #: UAVs stay inside [-area, area] degrees per axis around the nominal (evaluation) direction
    area_halfwidth_deg: float = Field(5.0, gt=0)
    #: the largest displacement a UAV makes in one step, degrees per axis
    max_step_deg: float = Field(0.1, gt=0)
    #: UAVs closer than this count as a collision pair (paper: 0.1 deg)
    collision_distance_deg: float = Field(0.1, ge=0)


class NoiseConfig(StrictModel):
    peak_snr_db: float = Field(30.0, ge=-20, le=100)
    n_samples: int = Field(1, ge=1)
    extra_sigma_db: float = Field(0.0, ge=0)
    #: UAV position error (e.g. RTK), degrees RMS per axis: the probe measures at a slightly wrong place
    position_error_deg: float = Field(0.0, ge=0)


class MotionConfig(StrictModel):
    step_s: float = Field(0.1, gt=0)
    natural_freq_hz: float = Field(0.05, gt=0)
    damping: float = Field(0.5, gt=0)
    rms_deg: float = Field(0.6, ge=0)


class EstimatorConfig(StrictModel):
    #: candidate window half-width around the prior, degrees per axis
    search_halfwidth_deg: float = Field(1.5, gt=0)
    #: centre of the search window: the UAV formation's centre, or the previous estimate (tracks further
    #: but, once a sidelobe match pulls it off the main lobe, it may never come back), or the nominal
    #: direction 0 (a fixed window: it needs a half-width of ~3x the motion RMS, and cannot be dragged
    #: away by a formation that follows its own estimate)
    prior: Literal["centre", "previous", "nominal"] = "centre"
    #: clip the window's centre to [-limit, limit] per axis, degrees: the plausible de-pointing range
    #: (a few motion RMS). A formation that starts far from the beam then still searches where the beam
    #: can be, instead of around itself (acquisition); null: unclipped
    prior_limit_deg: float | None = Field(None, gt=0)
    refine: bool = False
    #: the AUT's received level (EIRP, path loss, probe gain) is ``unknown``: matched as a free common
    #: offset, so N probes determine N - 1 unknowns (2 probes cannot fix a 2D de-pointing in one step);
    #: or ``calibrated``: measured before the test (e.g. a pass through the beam peak), known to within
    #: ``calibration_error_db``
    gain_offset: Literal["unknown", "calibrated"] = "unknown"
    #: RMS error (dB) of a calibrated reference level, drawn once per episode
    calibration_error_db: float = Field(0.2, ge=0)


class ObservationConfig(StrictModel):
    #: append the pattern matcher's de-pointing estimate (d columns, degrees) to every observation row.
    #: Off in the paper's setting (positions, powers, evaluation angle); on, the GRU starts from the
    #: measurement the test system makes anyway instead of re-deriving it from raw powers.
    include_estimate: bool = False
    #: also append a Kalman tracker's filtered de-pointing and its standard deviation (2 d columns,
    #: degrees; ``physics.kalman``: the exact motion model, each match weighted by its CRB): the classical
    #: optimum on the matches, which the GRU then refines as a residual (needs ``include_estimate``)
    include_kalman: bool = False


class ActionConfig(StrictModel):
    #: what an action in [-1, 1] per axis means:
    #: ``step`` (the paper's setting): a displacement of ``action * geometry.max_step_deg``;
    #: ``offset``: the UAV's next position relative to the latest measured de-pointing, ``estimate +
    #: action * offset_range_deg`` with the offsets' mean removed (the formation is centred on the
    #: measurement), reached no faster than ``geometry.max_step_deg`` per axis and step.
    #: ``offset`` is the paper's "position to go in the next time step" in the frame of the measurement,
    #: so the actor learns a formation instead of a tracking controller (needs
    #: ``observation.include_estimate`` so that the policy sees that frame).
    mode: Literal["step", "offset"] = "step"
    offset_range_deg: float = Field(2.0, gt=0)
    #: ``offset`` only: ``none`` -- the action is the offset itself; ``crb`` -- the action is a residual
    #: on the CRB-optimal centred formation (residual policy learning: action 0 is the classical
    #: formation, and the actor learns what improves on it)
    base: Literal["none", "crb"] = "none"
    #: ``offset`` only: the measurement the formation is built around: ``match`` -- the latest per-step
    #: match; ``kalman`` -- the Kalman tracker's prediction of the de-pointing at the next step (where the
    #: beam will be when the UAVs arrive; needs ``observation.include_kalman``)
    anchor: Literal["match", "kalman"] = "match"


class RewardConfig(StrictModel):
    start_step: int = Field(50, ge=0)
    collision_penalty: float = Field(0.1, ge=0)


class EpisodeConfig(StrictModel):
    length: int = Field(1000, ge=2)
    history: int = Field(5, ge=1)


class ScenarioConfig(StrictModel):
    name: str = "scenario"
    aut: AUTConfig = Field(default_factory=ParabolicAUT)
    geometry: GeometryConfig = Field(default_factory=GeometryConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    estimator: EstimatorConfig = Field(default_factory=EstimatorConfig)
    observation: ObservationConfig = Field(default_factory=ObservationConfig)
    action: ActionConfig = Field(default_factory=ActionConfig)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    episode: EpisodeConfig = Field(default_factory=EpisodeConfig)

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
        return self


#: Dotted scenario overrides of the two measurement-system settings (docs/results/README.md): the paper's
#: (UAVs commanded by displacements; the GRU reads positions and powers) and this project's (actions are
#: residuals on the CRB-optimal formation around the latest measurement; the GRU refines that measurement).
SETTINGS: dict[str, dict[str, Any]] = {
    "paper": {"action.mode": "step", "action.base": "none", "observation.include_estimate": False,
              "estimator.prior_limit_deg": None},
    "project": {"action.mode": "offset", "action.base": "crb", "action.offset_range_deg": 0.5,
                "observation.include_estimate": True, "estimator.prior_limit_deg": 1.5},
}


def with_step_actions(cfg: ScenarioConfig) -> ScenarioConfig:
    """The same physics with the paper's step actions: what the classical controllers (which command
    displacements) run on beside a policy trained with another action parametrisation."""
    return cfg.model_copy(update={"action": ActionConfig()})


def load_scenario(source: str | Path | dict[str, Any] | ScenarioConfig, **overrides: Any) -> ScenarioConfig:
    """Scenario from a YAML path, a dict or a config; ``n_uavs=`` and ``dims=`` override the geometry,
    other keyword arguments are dotted paths or top-level sections (``{"noise": {"peak_snr_db": 20}}``).
    """
    data, where = source_data(source, ScenarioConfig)
    for key in ("n_uavs", "dims"):
        if key in overrides and overrides[key] is not None:
            data = deep_update(data, {"geometry": {key: overrides.pop(key)}})
        else:
            overrides.pop(key, None)
    data = apply_dotted_overrides(data, overrides)
    cfg = validate(ScenarioConfig, data, where)
    if cfg.aut.kind == "measured":
        path = Path(cfg.aut.path)
        if not path.is_absolute() and not isinstance(source, (dict, ScenarioConfig)):
            path = (Path(source).parent / path).resolve()
        if not path.is_file():
            raise ConfigError(f"invalid configuration in {where}:\n  aut.path: pattern file {str(path)!r} does not exist")
        cfg.aut.path = str(path)
    return cfg
