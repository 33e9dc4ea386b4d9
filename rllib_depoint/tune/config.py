"""Typed sweep configuration: the schema of ``tune/*.yaml``.

A sweep names its base scenario, policy and measurement-system setting, the fixed dotted overrides
(what ``--env-set`` / ``--set`` would pass), the metric, the budget per trial (env steps, the ASHA grace
period and reduction factor), trials, concurrency, seed, validation episodes and a search space over
dotted policy and scenario fields::

    name: network
    scenario: ../env/parabolic_1d.yaml     # relative paths: to this YAML file's folder
    policy: ../policies/centralized.yaml
    setting: project                       # env/settings/<name>.yaml (default project), or none (YAML as written)
    n_uavs: 2
    fixed: {policy: {td3.warmup_steps: 2000}, scenario: {}}
    metric: validation_rmse_deg            # or validation_match_rmse_deg
    mode: min
    budget: {steps_per_trial: 20000, report_every_steps: 2000, grace_period_steps: 8000, reduction_factor: 2,
             time_budget_s: 3600}
    trials: 20
    concurrency: 2
    seed: 0
    validation: {episodes: 10}
    defaults_trial: true                   # the base values as the first trial (Optuna points_to_evaluate)
    space:
      policy:
        td3.actor_lr: {dist: loguniform, low: 1.0e-4, high: 1.0e-3}
        td3.hidden: {dist: layers, layers: {low: 1, high: 3}, width: {dist: choice, values: [32, 64, 128, 256]}}
        estimator.hidden: {dist: int, low: 16, high: 128, log: true}
      scenario:
        reward.collision_penalty: {dist: uniform, low: 0.0, high: 1.0}
        estimator.prior: {dist: choice, values: [centre, previous]}

Distributions: ``uniform`` / ``loguniform`` (floats), ``int`` (optional ``log``), ``choice`` (numbers,
strings, booleans), and ``layers``: a conditional space (Optuna define-by-run) -- the number of layers,
then one width per layer, combined into a list (``td3.hidden``).  ``load_sweep`` also checks every dotted
field against the real schemas by loading the base policy / scenario with sample values (the bounds of
each range, every choice), so a misspelt or out-of-range field fails here, before Ray starts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from ..config_utils import Finite, StrictModel, read_yaml, validate
from ..errors import ConfigError
from ..resources import DEFAULT_SETTING, shipped_path
from .corners import check_corners
from .distributions import Choice, Distribution, IntRange, Layers, LogUniform, Uniform

#: the most env steps a trial trains (and reports, and gets before ASHA may stop it): 1e8, a typo guard
MAX_STEPS = 100_000_000


class Space(StrictModel):
    #: dotted policy YAML fields (what ``depoint train --set`` accepts)
    policy: dict[str, Distribution] = Field(default_factory=dict)
    #: dotted scenario YAML fields (what ``depoint train --env-set`` accepts)
    scenario: dict[str, Distribution] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _not_empty(self):
        if not self.policy and not self.scenario:
            raise ValueError("the search space is empty: give at least one field under space.policy or "
                             "space.scenario")
        for key, d in self.scenario.items():
            if isinstance(d, Layers):
                raise ValueError(f"space.scenario.{key}: dist 'layers' is for network widths (space.policy)")
        return self


class Fixed(StrictModel):
    policy: dict[str, Any] = Field(default_factory=dict)
    scenario: dict[str, Any] = Field(default_factory=dict)


class Budget(StrictModel):
    #: env steps each trial trains at most
    steps_per_trial: int = Field(ge=100, le=MAX_STEPS)
    #: env steps per Tune iteration: each iteration ends with the validation metric and a checkpoint
    report_every_steps: int = Field(ge=50, le=MAX_STEPS)
    #: ASHA: env steps every trial gets before it can be stopped
    grace_period_steps: int = Field(ge=50, le=MAX_STEPS)
    #: ASHA: keep the best 1/reduction_factor of the trials at each rung
    reduction_factor: Finite = Field(2.0, gt=1, le=100)
    #: wall-clock budget of the whole sweep (Tune's time_budget_s): at the deadline the trials still
    #: running stop where they are and no new trial starts; null: until ``trials`` have run
    time_budget_s: Finite | None = Field(None, gt=0, le=30 * 86400)

    @model_validator(mode="after")
    def _consistent(self):
        if self.report_every_steps % 50:
            raise ValueError(f"report_every_steps ({self.report_every_steps}) must be a multiple of 50 (the "
                             f"rollout fragment length)")
        if self.report_every_steps > self.steps_per_trial:
            raise ValueError(f"report_every_steps ({self.report_every_steps}) exceeds steps_per_trial "
                             f"({self.steps_per_trial})")
        if self.grace_period_steps > self.steps_per_trial:
            raise ValueError(f"grace_period_steps ({self.grace_period_steps}) exceeds steps_per_trial "
                             f"({self.steps_per_trial})")
        return self

    @property
    def iterations(self) -> int:
        return -(-self.steps_per_trial // self.report_every_steps)

    @property
    def grace_iterations(self) -> int:
        return max(1, -(-self.grace_period_steps // self.report_every_steps))


class Validation(StrictModel):
    #: validation episodes (seeds.VALIDATION from its start): the same episodes for every trial
    episodes: int = Field(10, ge=1, le=1000)


class SweepConfig(StrictModel):
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
    description: str = ""
    scenario: str
    policy: str
    #: the base's measurement-system setting, as every command's --setting: a shipped name (env/settings/),
    #: ``none`` or null (the scenario YAML as written); default: the project's, as every command
    setting: str | None = Field(DEFAULT_SETTING, description="measurement-system setting of the base scenario")
    n_uavs: int | None = Field(None, ge=2, le=8)
    fixed: Fixed = Field(default_factory=Fixed)
    metric: Literal["validation_rmse_deg", "validation_match_rmse_deg"] = "validation_rmse_deg"
    mode: Literal["min", "max"] = "min"
    budget: Budget
    trials: int = Field(ge=1, le=10_000)
    concurrency: int = Field(2, ge=1, le=256)
    seed: int = Field(0, ge=0, le=2**32 - 1)  # numpy's and Optuna's seed range
    validation: Validation = Field(default_factory=Validation)
    defaults_trial: bool = True
    space: Space

    # ------------------------------------------------------------------ resolved inputs (after load)
    def scenario_overrides(self) -> dict[str, Any]:
        """The fixed scenario fields in ``depoint train`` order (env/settings.py's ``scenario_layers``): the
        setting's, then ``fixed.scenario``."""
        # lazy: the env stack; the CLI's parser and config validate import this module (pydantic only)
        from ..env.settings import merged_overrides, scenario_layers

        return merged_overrides(scenario_layers(self.setting, env_set=self.fixed.scenario))

    def base_scenario(self, **sampled: Any):
        # lazy: the env stack, as above
        from ..env import load_scenario

        return load_scenario(self.scenario, n_uavs=self.n_uavs, **{**self.scenario_overrides(), **sampled})

    def base_policy(self, **sampled: Any):
        # lazy: policies.config (pydantic models, ~15 ms): the CLI's parser imports this module
        from ..policies import load_policy_config

        return load_policy_config(self.policy, **{**self.fixed.policy, **sampled})


def _resolve(path: str, folder: Path, field: str, where: str) -> str:
    p = Path(path).expanduser()
    if not p.is_absolute():
        p = folder / p
    p = p.resolve()
    if not p.is_file():
        shipped = shipped_path(field, path) if "/" not in path else None
        if shipped is not None:  # a shipped scenario or policy by name (parabolic_1d, centralized)
            return str(shipped.resolve())
        raise ConfigError(f"invalid configuration in {where}:\n  {field}: file {str(p)!r} does not exist "
                          f"(relative paths are read from the sweep file's folder {str(folder)!r}; or name a "
                          f"shipped {field})")
    return str(p)


def _samples(d) -> list[Any]:
    """Values that exercise a distribution's whole range against the schema."""
    if isinstance(d, (Uniform, LogUniform)):
        return [d.low, d.high]
    if isinstance(d, IntRange):
        return [d.low, d.high]
    if isinstance(d, Choice):
        return list(d.values)
    widths = _samples(d.width)
    return [[w] * n for n in (d.layers.low, d.layers.high) for w in (min(widths), max(widths))]


def _dotted_get(model: Any, dotted: str) -> Any:
    cur = model
    for part in dotted.split("."):
        cur = getattr(cur, part)
    return cur


def load_sweep(source: str | Path | dict, **overrides: Any) -> SweepConfig:
    """Read and check a sweep YAML (or dict); ``overrides`` are top-level fields (``trials=4``).

    Raises ``ConfigError`` (exit 2 in the CLI) naming the bad field: unknown fields, empty or inverted
    ranges, unknown distributions, and dotted fields the base policy or scenario does not accept."""
    if isinstance(source, dict):
        data, where, folder = dict(source), "sweep dict", Path.cwd()
    else:
        data, where, folder = read_yaml(source), str(source), Path(source).resolve().parent
        data.setdefault("name", Path(source).stem)
    data.update({k: v for k, v in overrides.items() if v is not None})
    cfg = validate(SweepConfig, data, where)
    if cfg.setting is not None:
        # lazy: the env stack, as above (only for a sweep with a setting)
        from ..env.config import load_setting

        try:
            load_setting(cfg.setting)
        except ConfigError as exc:
            raise ConfigError(f"invalid configuration in {where}:\n  setting: {exc}") from None
    cfg.scenario = _resolve(cfg.scenario, folder, "scenario", where)
    cfg.policy = _resolve(cfg.policy, folder, "policy", where)
    check_fields(cfg, where)
    return cfg


def check_fields(cfg: SweepConfig, where: str) -> None:
    """Load the base policy and scenario with the fixed fields, then with sample values of every searched
    field: the real schemas decide what is a valid dotted field and value."""

    def attempt(kind: str, field: str, loader, value: Any) -> None:
        try:
            loader(**({} if field is None else {field: value}))
        except ConfigError as exc:
            detail = str(exc).split("\n", 1)[-1].strip()
            label = f"fixed.{kind}" if field is None else f"space.{kind}.{field}"
            sample = "" if field is None else f" (sample value {value!r})"
            raise ConfigError(f"invalid configuration in {where}:\n  {label}{sample}: the {kind} "
                              f"{'YAML' if kind == 'policy' else 'scenario'} does not accept it:\n    "
                              + detail.replace("\n", "\n    ")) from None

    attempt("policy", None, cfg.base_policy, None)
    attempt("scenario", None, cfg.base_scenario, None)
    for field, dist in cfg.space.policy.items():
        for value in _samples(dist):
            attempt("policy", field, cfg.base_policy, value)
    for field, dist in cfg.space.scenario.items():
        for value in _samples(dist):
            attempt("scenario", field, cfg.base_scenario, value)
    # the combinations: cross-field constraints (issue 22)
    check_corners("policy", cfg.space.policy, cfg.base_policy, where)
    check_corners("scenario", cfg.space.scenario, cfg.base_scenario, where)
    if cfg.defaults_trial:
        defaults = base_values(cfg)
        for kind, space in (("policy", cfg.space.policy), ("scenario", cfg.space.scenario)):
            for field, dist in space.items():
                value = defaults[kind][field]
                bad = None
                if isinstance(dist, Choice) and value not in dist.values:
                    bad = f"its base value {value!r} is not among the choices {dist.values}"
                if isinstance(dist, Layers):
                    if not dist.layers.low <= len(value) <= dist.layers.high:
                        bad = f"its base value {value} has {len(value)} layers, outside {dist.layers.low}..{dist.layers.high}"
                    elif isinstance(dist.width, Choice) and any(w not in dist.width.values for w in value):
                        bad = f"its base value {value} has widths outside the choices {dist.width.values}"
                if bad:
                    raise ConfigError(f"invalid configuration in {where}:\n  space.{kind}.{field}: {bad}; the "
                                      f"defaults trial (defaults_trial: true) runs the base values: widen the "
                                      f"space or set defaults_trial: false")


def base_values(cfg: SweepConfig) -> dict[str, dict[str, Any]]:
    """The base (shipped) value of every searched field, after the setting and the fixed fields."""
    pol, scen = cfg.base_policy(), cfg.base_scenario()
    return {"policy": {f: _dotted_get(pol, f) for f in cfg.space.policy},
            "scenario": {f: _dotted_get(scen, f) for f in cfg.space.scenario}}
