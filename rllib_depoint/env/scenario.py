"""Build the physics objects of a scenario from its typed config."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from ..errors import ConfigError, UserInputError
from ..physics.crb import crb_rmse_deg, optimal_static_formation
from ..physics.estimator import PatternMatcher
from ..physics.fast_matcher import FastPatternMatcher
from ..physics.measurement import ProbeNoise
from ..physics.motion import DepointingMotion
from ..physics.pattern_file import load_pattern_file
from ..physics.patterns import ParabolicDish, Pattern, PlanarArray, UniformLinearArray
from .beyond import build_beyond, collision_distance_deg, reference_view_index, tracker_motion
from .config import ObservationConfig, ScenarioConfig, with_step_actions


def build_pattern(cfg: ScenarioConfig) -> Pattern:
    aut, dims = cfg.aut, cfg.geometry.dims
    # the reference tables must cover every probe position for any de-pointing in the search range
    extent = 2.0 * cfg.geometry.area_halfwidth_deg + 1.0
    if aut.kind == "parabolic":
        return ParabolicDish(dims=dims, diameter_m=aut.diameter_m, frequency_hz=aut.frequency_hz,
                             taper_p=aut.taper_p, reference_extent_deg=max(30.0, extent))
    if aut.kind == "ula":
        return UniformLinearArray(n_elements=aut.n_elements, spacing_wl=aut.spacing_wl, taper=aut.taper,
                                  taylor_sidelobe_db=aut.taylor_sidelobe_db,
                                  element_exponent_q=aut.element_exponent_q,
                                  evaluation_angle_deg=aut.evaluation_angle_deg,
                                  library_halfwidth_deg=cfg.geometry.area_halfwidth_deg + 0.5)
    if aut.kind == "ura":
        return PlanarArray(n_x=aut.n_x, n_y=aut.n_y, spacing_wl=aut.spacing_wl, taper=aut.taper,
                           taylor_sidelobe_db=aut.taylor_sidelobe_db, element_exponent_q=aut.element_exponent_q,
                           evaluation_angle_deg=tuple(aut.evaluation_angle_deg))
    pattern = load_pattern_file(aut.path, candidate_step_deg=aut.candidate_step_deg)
    if pattern.dims != dims:
        raise ConfigError(f"aut.path: pattern file is {pattern.dims}D but geometry.dims is {dims}")
    return pattern


@dataclass
class Scenario:
    """The physics of one scenario: pattern, probe noise, motion and estimator."""

    cfg: ScenarioConfig
    pattern: Pattern
    noise: ProbeNoise
    motion: DepointingMotion
    matcher: PatternMatcher
    #: the beyond-the-paper physics (env/beyond.py: track, real UAVs, vehicle motion); None in the paper's
    beyond: Any = None

    @property
    def dims(self) -> int:
        return self.cfg.geometry.dims

    @property
    def n_uavs(self) -> int:
        return self.cfg.geometry.n_uavs

    def crb_rmse_deg(self, positions_deg, depointing_deg, pattern: Pattern | None = None) -> np.ndarray:
        """Cramer-Rao bound (degrees RMS) of one step's measurement with this scenario's estimator (with
        ``pattern``: the pattern of the current step, e.g. an ESA's current steering)."""
        return crb_rmse_deg(self.pattern if pattern is None else pattern, self.noise, positions_deg,
                            depointing_deg, self.matcher.known_offset)

    @property
    def evaluation_angle_deg(self) -> np.ndarray | None:
        if self.cfg.aut.kind in ("ula", "ura"):
            return np.atleast_1d(np.asarray(self.cfg.aut.evaluation_angle_deg, dtype=float))
        return None


def build_scenario(cfg: ScenarioConfig) -> Scenario:
    """The physics of ``cfg`` (cached per scenario).  A ``ValueError`` the physics raises while building
    (motion, patterns, pattern files: a combination the schema let through) becomes a ``ConfigError``
    naming the scenario's field, like every other bad input (CLI exit 2)."""
    with _as_config_error(cfg):
        return _build_cached(cfg.model_dump_json())


#: the section of the scenario each physics object is built from, for the error message
_BUILT_FROM = {"DepointingMotion": "motion", "PatternMatcher": "estimator", "ProbeNoise": "noise"}


class _as_config_error:
    def __init__(self, cfg: ScenarioConfig):
        self.cfg = cfg

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None or not issubclass(kind, ValueError) or isinstance(exc, UserInputError):
            return False
        frames = []
        while tb is not None:
            frames.append(tb.tb_frame.f_locals.get("self"))
            tb = tb.tb_next
        section = next((_BUILT_FROM[type(o).__name__] for o in reversed(frames)
                        if type(o).__name__ in _BUILT_FROM), "aut")
        raise ConfigError(f"invalid configuration of scenario {self.cfg.name!r}:\n  {section}: {exc} (the "
                          f"physics rejected this combination; `depoint config show` lists the resolved "
                          f"fields)") from None


def _check_beam(pattern: Pattern, cfg: ScenarioConfig) -> None:
    """The beam must drop 3 dB below its peak inside the modelled extent on both sides (a flat measured
    file, or an array too small to form a beam, cannot be matched); the dish is checked by the schema."""
    if cfg.aut.kind == "parabolic":
        return
    extent = max(30.0, 2.0 * cfg.geometry.area_halfwidth_deg + 1.0)
    t = np.linspace(-extent, extent, 4001)
    direction = np.zeros((t.size, pattern.dims))
    direction[:, 0] = t
    cut = pattern.gain_db(direction, np.zeros(pattern.dims))
    peak = cut[t.size // 2]
    if not (cut[: t.size // 2].min() <= peak - 3.0103 and cut[t.size // 2 + 1:].min() <= peak - 3.0103):
        what = "pattern file" if cfg.aut.kind == "measured" else f"{cfg.aut.kind.upper()} pattern"
        raise ConfigError(f"invalid configuration of scenario {cfg.name!r}:\n  aut: the {what} never drops 3 dB "
                          f"below its peak within +-{extent:g} deg of the beam axis: there is no beam to "
                          f"measure the de-pointing of (allowed: a pattern whose half-power beamwidth is "
                          f"below {2 * extent:g} deg)")


@lru_cache(maxsize=16)
def _build_cached(cfg_json: str) -> Scenario:
    # Pattern libraries take ~0.1-1 s to tabulate; envs of the same scenario share them.
    cfg = ScenarioConfig.model_validate_json(cfg_json)
    pattern = build_pattern(cfg)
    _check_beam(pattern, cfg)
    noise = ProbeNoise(peak_snr_db=cfg.noise.peak_snr_db, n_samples=cfg.noise.n_samples,
                       extra_sigma_db=cfg.noise.extra_sigma_db)
    if cfg.motion.kind == "random_acceleration":
        motion = DepointingMotion(dims=cfg.geometry.dims, step_s=cfg.motion.step_s,
                                  natural_freq_hz=cfg.motion.natural_freq_hz, damping=cfg.motion.damping,
                                  rms_deg=cfg.motion.rms_deg)
    else:  # a vehicle-driven de-pointing: the tracker keeps a moment-matched random-acceleration model
        motion = tracker_motion(cfg)
    beyond = build_beyond(cfg)
    if beyond is not None and beyond.views is not None:
        pattern = beyond.views[reference_view_index(beyond)]  # a steered array: mid-episode steering
    # the fast matcher returns the grid search's point (it falls back to it where it has no bounds)
    matcher_cls = FastPatternMatcher if cfg.estimator.matcher == "fast" else PatternMatcher
    matcher = matcher_cls(pattern, search_halfwidth_deg=cfg.estimator.search_halfwidth_deg,
                          search_range_deg=cfg.geometry.area_halfwidth_deg, refine=cfg.estimator.refine,
                          known_offset=cfg.estimator.gain_offset == "calibrated")
    return Scenario(cfg, pattern, noise, motion, matcher, beyond)


@lru_cache(maxsize=32)
def _formation_cached(cfg_json: str, prior_rms_deg: float | None) -> np.ndarray:
    cfg = ScenarioConfig.model_validate_json(cfg_json)
    sc = build_scenario(cfg)
    prior = sc.motion.rms_deg if prior_rms_deg is None else prior_rms_deg
    with _as_config_error(cfg):
        return optimal_static_formation(sc.pattern, sc.noise, cfg.geometry.n_uavs, prior_rms_deg=prior,
                                        area_halfwidth_deg=cfg.geometry.area_halfwidth_deg,
                                        min_separation_deg=collision_distance_deg(cfg),
                                        known_offset=cfg.estimator.gain_offset == "calibrated")


def crb_formation_deg(cfg: ScenarioConfig, prior_rms_deg: float | None = None) -> np.ndarray:
    """CRB-optimal formation (N, d), degrees, with the CRB averaged over de-pointings of RMS
    ``prior_rms_deg`` (default: the scenario's motion RMS; 0: the beam exactly at the formation centre).
    Computed once per scenario (a few seconds of Nelder-Mead) and cached."""
    # the formation depends on the physics only: one cache entry whatever the observation and actions
    neutral = with_step_actions(cfg).model_copy(update={"observation": ObservationConfig()})
    return _formation_cached(neutral.model_dump_json(), prior_rms_deg).copy()
