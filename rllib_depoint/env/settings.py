"""Measurement-system settings (``env/settings/*.yaml``) and the one rule that layers a scenario.

A setting is an overlay of dotted scenario fields (``project``: residual offsets on the CRB-optimal
formation around the Kalman tracker; ``paper``: the paper's step actions).  ``scenario_layers`` is the one
statement of the layering every command, the library and ``depoint config show`` share, lowest first: the
scenario YAML as written, then the setting, then ``--n-uavs`` / ``dims``, then ``--env-set``.
``DEFAULT_SETTING`` (``project``) is the one default: every command's ``--setting``, ``train_run``,
``reproduce``, a sweep's base and ``config validate`` use it unless told otherwise; ``none`` (``NO_SETTING``)
is the scenario YAML as written.  ``load_scenario(source)`` without ``setting=`` re-reads a scenario as
written: that is how a run's recorded (already resolved) scenario is read back.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

from pydantic import Field, model_validator

from ..config_utils import StrictModel, apply_dotted_overrides, field_descriptions, read_yaml, validate
from ..errors import ConfigError
from ..resources import DEFAULT_SETTING, resolve, shipped_names, shipped_path
from .schema import ScenarioConfig

__all__ = ["DEFAULT_SETTING", "NO_SETTING", "SETTINGS", "SettingConfig", "load_setting", "merged_overrides",
           "scenario_layers", "setting_name", "setting_names", "setting_overrides"]

#: ``DEFAULT_SETTING`` (``project``, from resources.py): what every command and ``train_run`` apply unless
#: told otherwise (``--setting``).  ``--setting none``: the scenario YAML as written
NO_SETTING = "none"


class SettingConfig(StrictModel):
    """A measurement-system setting: an overlay of dotted scenario fields (``env/settings/*.yaml``)."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=60,
                      description="the setting's name (--setting NAME), letters, digits, _ . -")
    description: str = Field("", max_length=300, description="one line saying what the setting is")
    overrides: dict[str, Any] = Field(description="dotted scenario fields (action.mode: offset) applied over "
                                                  "the scenario YAML, before --env-set")

    @model_validator(mode="after")
    def _known_fields(self) -> SettingConfig:
        known = field_descriptions(ScenarioConfig)
        for key in self.overrides:
            if key not in known:
                close = sorted(k for k in known if k.split(".")[-1] == key.split(".")[-1])
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                raise ValueError(f"overrides.{key}: not a scenario field{hint}; allowed: dotted fields such as "
                                 f"action.mode, observation.include_estimate, estimator.prior_limit_deg")
        return self


def setting_names() -> list[str]:
    """The shipped settings (``env/settings/*.yaml``), plus ``none``."""
    return [*shipped_names("setting"), NO_SETTING]


def load_setting(name_or_path: str | Path) -> SettingConfig:
    """A shipped setting by name (``project``, ``paper``) or a setting YAML by path; its overrides are
    checked against the schema on the default scenario.  ``ConfigError`` names the bad field."""
    text = str(name_or_path)
    if text == NO_SETTING:
        return SettingConfig(name=NO_SETTING, description="the scenario YAML as written", overrides={})
    path = shipped_path("setting", text) if "/" not in text and not text.endswith(".yaml") else None
    if path is None:
        if "/" not in text and not text.endswith(".yaml"):
            raise ConfigError(f"--setting {text!r}: unknown setting; allowed: {', '.join(setting_names())} "
                              f"(or a setting YAML file)")
        path = resolve(text, "setting")
    return _load_setting_file(str(path), path.stat().st_mtime_ns)


@lru_cache(maxsize=32)
def _load_setting_file(path: str, _mtime_ns: int) -> SettingConfig:
    data = read_yaml(path)
    data.setdefault("name", Path(path).stem)
    cfg = validate(SettingConfig, data, path)
    validate(ScenarioConfig, apply_dotted_overrides({}, cfg.overrides), f"{path} (on the default scenario)")
    return cfg


def setting_overrides(setting: str | Path | None) -> dict[str, Any]:
    """The dotted scenario overrides of a setting (``{}`` for None or ``none``), a fresh dict."""
    if setting is None:
        return {}
    return dict(load_setting(setting).overrides)


def setting_name(setting: str | Path | None) -> str:
    """The name a setting is recorded under (config.json "setting", the first output line)."""
    return NO_SETTING if setting is None else load_setting(setting).name


class _Settings(Mapping):
    """``SETTINGS[name]``: the dotted overrides of a shipped setting, read from ``env/settings/NAME.yaml``
    (the data replaced a dict in this module; the accessor keeps its callers working)."""

    def __getitem__(self, name: str) -> dict[str, Any]:
        if not isinstance(name, str) or shipped_path("setting", name) is None:
            raise KeyError(name)
        return setting_overrides(name)

    def __iter__(self) -> Iterator[str]:
        return iter(shipped_names("setting"))

    def __len__(self) -> int:
        return len(shipped_names("setting"))

    def __repr__(self) -> str:
        return f"SETTINGS({dict(self.items())!r})"


#: Dotted scenario overrides of the measurement-system settings (docs/results/README.md), by name:
#: ``paper`` (UAVs commanded by displacements; the GRU reads positions and powers) and ``project`` (this
#: project's, every command's default: residual offsets on the CRB-optimal formation around the Kalman
#: tracker's prediction; the GRU refines the tracker's estimate). The data: env/settings/*.yaml.
SETTINGS: Mapping[str, dict[str, Any]] = _Settings()



def scenario_layers(setting: str | Path | None = DEFAULT_SETTING, n_uavs: int | None = None,
                    dims: int | None = None, env_set: Mapping[str, Any] | None = None
                    ) -> list[tuple[str, dict[str, Any]]]:
    """The layers applied over a scenario YAML, lowest first, each ``(source label, dotted overrides)``:
    the setting (default ``DEFAULT_SETTING``, the project's; ``none`` or None: nothing), then ``--n-uavs``
    and ``dims``, then ``--env-set`` (dotted fields or whole sections).  The one statement of the layering:
    ``load_scenario`` applies it, ``depoint config show`` names each field's layer from it, and a sweep's
    fixed fields and ``depoint select`` build on it.  Empty layers are left out."""
    overlay = setting_overrides(setting)
    layers = [(f"setting {setting_name(setting)}", overlay)] if overlay else []
    if n_uavs is not None:
        layers.append(("--n-uavs", {"geometry.n_uavs": n_uavs}))
    if dims is not None:
        layers.append(("--dims", {"geometry.dims": dims}))
    if env_set:
        layers.append(("--env-set", dict(env_set)))
    return layers


def merged_overrides(layers: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """The layers as one dict of overrides, later layers winning (a sweep's fixed scenario fields)."""
    out: dict[str, Any] = {}
    for _, overrides in layers:
        out.update(overrides)
    return out
