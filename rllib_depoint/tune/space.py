"""The sweep's search space as an Optuna define-by-run function, and where its samples land in the config.

Every sample goes to ``TD3Config.depoint_overrides["policy" | "scenario"][<dotted field>]``: the Optuna
parameter of policy field ``td3.actor_lr`` is named ``depoint_overrides/policy/td3.actor_lr``, which Tune
unflattens (``/``) into the trial's config, next to the bases.  ``TD3Config.validate`` then resolves the
dotted fields through ``load_policy_config`` / ``load_scenario`` (pydantic checks every value).

A ``layers`` field is conditional: Optuna samples ``<field>.layers`` and then ``<field>.width_<i>`` for the
layers that exist (define-by-run), kept under ``depoint_overrides/samples/`` for the record; the function
returns the combined list as the field's value (``depoint_overrides/policy/td3.hidden: [w0, w1, ...]``).
"""

from __future__ import annotations

from typing import Any

from .config import Choice, IntRange, Layers, LogUniform, SweepConfig, Uniform, base_values

ROOT_KEY = "depoint_overrides"
SAMPLES = "samples"


def param_key(kind: str, field: str) -> str:
    """Flattened trial-config key of a searched field (kind: "policy" or "scenario")."""
    return f"{ROOT_KEY}/{kind}/{field}"


def sample_key(field: str, what: str) -> str:
    return f"{ROOT_KEY}/{SAMPLES}/{field}.{what}"


def _suggest(trial, name: str, dist) -> Any:
    if isinstance(dist, Uniform):
        return trial.suggest_float(name, dist.low, dist.high)
    if isinstance(dist, LogUniform):
        return trial.suggest_float(name, dist.low, dist.high, log=True)
    if isinstance(dist, IntRange):
        return trial.suggest_int(name, dist.low, dist.high, log=dist.log)
    if isinstance(dist, Choice):
        return trial.suggest_categorical(name, dist.values)
    raise TypeError(f"no Optuna suggestion for {type(dist).__name__}")


class DefineByRun:
    """Optuna define-by-run search space of a sweep (picklable: Tune checkpoints the searcher with it)."""

    def __init__(self, sweep: SweepConfig):
        self.space = {"policy": dict(sweep.space.policy), "scenario": dict(sweep.space.scenario)}

    def __call__(self, trial) -> dict[str, Any] | None:
        combined = {}
        for kind, fields in self.space.items():
            for field, dist in fields.items():
                if isinstance(dist, Layers):
                    n = trial.suggest_int(sample_key(field, "layers"), dist.layers.low, dist.layers.high)
                    widths = [_suggest(trial, sample_key(field, f"width_{i}"), dist.width) for i in range(n)]
                    combined[param_key(kind, field)] = widths
                else:
                    _suggest(trial, param_key(kind, field), dist)
        return combined or None


def defaults_point(sweep: SweepConfig) -> dict[str, Any]:
    """The base values as Optuna parameters (``points_to_evaluate``): the shipped defaults as one trial."""
    point: dict[str, Any] = {}
    base = base_values(sweep)
    for kind, fields in (("policy", sweep.space.policy), ("scenario", sweep.space.scenario)):
        for field, dist in fields.items():
            value = base[kind][field]
            if isinstance(dist, Layers):
                point[sample_key(field, "layers")] = len(value)
                for i, w in enumerate(value):
                    point[sample_key(field, f"width_{i}")] = int(w)
            else:
                point[param_key(kind, field)] = value
    return point


def searched_values(config: dict) -> dict[str, dict[str, Any]]:
    """{"policy": {field: value}, "scenario": {field: value}} of a trial's config (nested or flattened)."""
    ov = config.get(ROOT_KEY)
    if ov is None:  # flattened (e.g. an ExperimentAnalysis dataframe row)
        out: dict[str, dict[str, Any]] = {"policy": {}, "scenario": {}}
        for key, value in config.items():
            parts = key.split("/", 2)
            if len(parts) == 3 and parts[0] == ROOT_KEY and parts[1] in out:
                out[parts[1]][parts[2]] = value
        return out
    return {"policy": dict(ov.get("policy") or {}), "scenario": dict(ov.get("scenario") or {})}
