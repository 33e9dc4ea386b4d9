"""Typed scenario configuration: loading a scenario YAML (``load_scenario``), and the public names of the
scenario subsystem, which lives in three modules:

* ``env/schema.py``: the schema of the YAML files in ``env/`` (``ScenarioConfig`` and its sections; every
  field documents its unit and range, ``depoint config show`` prints them), with the physical limits of
  ``env/limits.py``;
* ``env/settings.py``: the measurement-system settings (``env/settings/*.yaml``), the one default
  (``DEFAULT_SETTING``) and the one layering rule (``scenario_layers``);
* here: ``load_scenario`` (a YAML path, a dict or a config, a setting and overrides: validated, raising
  ``ConfigError`` naming any bad field and its allowed values) and ``with_step_actions``.

Everything is importable from here as before the split (``from rllib_depoint.env.config import ...``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..config_utils import apply_dotted_overrides, source_data, validate, validated_as_written
from ..errors import ConfigError
from .limits import (  # noqa: F401  (re-exported)
    DISH_U3,
    MAX_CANDIDATES,
    MIN_DISH_EXTENT_DEG,
    SCAN_LIMIT_DEG,
    SPEED_OF_LIGHT_M_S,
    max_collision_distance_deg,
)
from .schema import (  # noqa: F401  (re-exported)
    ULAAUT,
    URAAUT,
    ActionConfig,
    AUTConfig,
    EpisodeConfig,
    EstimatorConfig,
    GeometryConfig,
    MeasuredAUT,
    MotionConfig,
    MotionUnion,
    NoiseConfig,
    ObservationConfig,
    ParabolicAUT,
    RewardConfig,
    ScenarioConfig,
)
from .settings import (  # noqa: F401  (re-exported)
    DEFAULT_SETTING,
    NO_SETTING,
    SETTINGS,
    SettingConfig,
    load_setting,
    scenario_layers,
    setting_name,
    setting_names,
    setting_overrides,
)


def with_step_actions(cfg: ScenarioConfig) -> ScenarioConfig:
    """The same physics with the paper's step actions: what the classical controllers (which command
    displacements) run on beside a policy trained with another action parametrisation.  The observation's
    tracker is the Kalman filter there: each classical controller carries its own tracker, and a policy's
    particle filter (``observation.tracker: bayes_powers``, several ms per env step) would only slow them."""
    observation = cfg.observation.model_copy(update={"tracker": "kalman"})
    return cfg.model_copy(update={"action": ActionConfig(), "observation": observation})


def load_scenario(source: str | Path | dict[str, Any] | ScenarioConfig, *, setting: str | Path | None = None,
                  **overrides: Any) -> ScenarioConfig:
    """Scenario from a YAML path, a dict or a config, with the layers of ``settings.scenario_layers`` over
    it: ``setting=`` a measurement-system setting (``project``, ``paper``, a setting YAML), then ``n_uavs=`` /
    ``dims=``, then the other keyword arguments (dotted paths or top-level sections, ``{"noise":
    {"peak_snr_db": 20}}``).  Without ``setting=`` the scenario is read as written: how a run's recorded,
    already resolved scenario is read back.  What a command runs on takes the one default,
    ``DEFAULT_SETTING`` (``project``): the CLI's ``--setting``, ``train_run(setting=)``, ``reproduce`` and a
    sweep's base all default to it.
    """
    data, where = source_data(source, ScenarioConfig)
    extra = {k: v for k, v in overrides.items() if k not in ("n_uavs", "dims")}
    layers = scenario_layers(setting, overrides.get("n_uavs"), overrides.get("dims"), extra)
    validated_as_written(ScenarioConfig, data, where, dict(layers), written=not isinstance(source, ScenarioConfig))
    for _, layer in layers:
        data = apply_dotted_overrides(data, layer)
    cfg = validate(ScenarioConfig, data, where)
    if cfg.aut.kind == "measured":
        path = Path(cfg.aut.path)
        if not path.is_absolute() and not isinstance(source, (dict, ScenarioConfig)):
            path = (Path(source).parent / path).resolve()
        if not path.is_file():
            raise ConfigError(f"invalid configuration in {where}:\n  aut.path: pattern file {str(path)!r} does not exist")
        cfg.aut.path = str(path)
    return cfg
