"""The typed schema of an exported policy's ``policy.json`` (policies/export.py), checked every time an export
is read (``read_policy_meta``: ``load_policy``, ``depoint export --onnx``, ``register``, ``evaluate``).

The JSON is what flight software reads (the ONNX export copies it into its metadata), so an edited or
corrupted field -- ``action.mode: teleport``, a negative ``max_step_deg``, a scale of 7, a weights file
outside the folder -- is refused with the field and its allowed values (``ConfigError``, exit 2) instead of
being copied on unchecked.  The ``scenario`` section is validated with the scenario schema itself, and the
``action`` and ``scenario_summary`` a consumer reads first must say what the scenario says.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field

from ..config_utils import Finite, StrictModel, validate
from ..env.config import ActionConfig, ScenarioConfig
from ..errors import ConfigError
from .config import MAX_LAYERS, MAX_WIDTH, EstimatorSettings, Structure

_Width = Annotated[int, Field(ge=1, le=MAX_WIDTH)]


class ExportAction(ActionConfig):
    """``action``: the scenario's action section plus the step it scales (what an action in [-1, 1] means)."""

    max_step_deg: Finite = Field(gt=0, le=5, description="geometry.max_step_deg of the scenario, degrees, (0, 5]")


class LayoutSummary(StrictModel):
    n_uavs: int = Field(ge=2, le=8)
    dims: Literal[1, 2]
    n_features: int = Field(ge=1, le=100_000)
    horizon: int = Field(ge=1, le=100)
    estimate_at: int | None = Field(None, ge=0, le=100_000)


class ModuleMeta(StrictModel):
    layout: dict[str, Any] = Field(description="the observation layout (env.layout.ObsLayout.to_dict)")
    hidden: list[_Width] = Field(min_length=1, max_length=MAX_LAYERS)
    estimator: EstimatorSettings
    action_dim: int = Field(ge=1, le=16)
    input_index: list[Annotated[int, Field(ge=0, le=100_000)]] | None = None


class ScenarioSummary(StrictModel):
    name: str = Field(min_length=1, max_length=100)
    aut: Literal["parabolic", "ula", "ura", "measured"]
    dims: Literal[1, 2]
    n_uavs: int = Field(ge=2, le=8)
    max_step_deg: Finite = Field(gt=0, le=5)
    action_mode: Literal["step", "offset"]
    action_base: Literal["none", "crb"]
    offset_range_deg: Finite = Field(ge=0, le=10)
    include_estimate: bool
    history: int = Field(ge=1, le=100)
    setting: Literal["project", "paper"]


class PolicyName(StrictModel):
    name: str = Field(min_length=1, max_length=100)
    structure: Structure


class WeightsMeta(StrictModel):
    file: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=100,
                      description="the weights file's name inside the export folder (no path)")
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    tensors: int = Field(ge=0, le=100_000)


class PolicyMeta(StrictModel):
    format: Literal["depoint-policy"]
    format_version: Literal[1]
    structure: Structure
    layout: LayoutSummary
    estimator: EstimatorSettings
    modules: list[ModuleMeta] = Field(min_length=1, max_length=8)
    action: ExportAction | None = None
    scenario_summary: ScenarioSummary | None = None
    scenario: dict[str, Any] | None = None
    policy: PolicyName | None = None
    #: the gates' scales, numbers in [0, 1]: checked by load_policy (inference.checked_residual_scale), whose
    #: message the gate's tests and docs use
    residual_scale: Any = 1.0
    estimate_scale: Any = 1.0
    output: str = Field("", max_length=300)
    weights: WeightsMeta


# the scenario's summary in policy.json: written by the export (export.py), checked here
def setting_of(scenario: dict[str, Any]) -> str:
    """``project`` (offset actions around the measurement it observes) or ``paper`` (everything else)."""
    act, obs = scenario.get("action", {}), scenario.get("observation", {})
    return "project" if act.get("mode") == "offset" and obs.get("include_estimate") else "paper"


def scenario_summary(scenario: dict[str, Any]) -> dict[str, Any]:
    geo, act = scenario["geometry"], scenario["action"]
    return {
        "name": scenario["name"], "aut": scenario["aut"]["kind"], "dims": int(geo["dims"]),
        "n_uavs": int(geo["n_uavs"]), "max_step_deg": float(geo["max_step_deg"]),
        "action_mode": act["mode"], "action_base": act.get("base", "none"),
        "offset_range_deg": float(act.get("offset_range_deg", 0.0)),
        "include_estimate": bool(scenario.get("observation", {}).get("include_estimate", False)),
        "history": int(scenario["episode"]["history"]), "setting": setting_of(scenario),
    }


def check_policy_meta(meta: dict[str, Any], path: str | Path) -> None:
    """``ConfigError`` (exit 2) naming the field of ``policy.json`` at ``path`` that the schema refuses, or
    an ``action`` / ``scenario_summary`` that contradicts the ``scenario`` it was exported with."""
    where = str(path)
    typed = validate(PolicyMeta, meta, where)
    if typed.policy is not None and typed.policy.structure != typed.structure:
        _refuse(where, "policy.structure", typed.policy.structure, f"the export's structure {typed.structure!r}")
    if meta.get("scenario") is None:
        return
    scen = validate(ScenarioConfig, meta["scenario"], f"{where} (its scenario section)").model_dump(mode="json")
    if typed.action is not None:
        want = ExportAction(**scen["action"], max_step_deg=scen["geometry"]["max_step_deg"]).model_dump()
        for key, value in typed.action.model_dump().items():
            if value != want[key]:
                _refuse(where, f"action.{key}", value, f"the scenario's {want[key]!r}")
    if typed.scenario_summary is not None:
        want = ScenarioSummary(**scenario_summary(scen)).model_dump()
        for key, value in typed.scenario_summary.model_dump().items():
            if value != want[key]:
                _refuse(where, f"scenario_summary.{key}", value, f"the scenario's {want[key]!r}")


def _refuse(where: str, field: str, got: Any, allowed: str) -> None:
    raise ConfigError(f"invalid configuration in {where}:\n  {field}: {got!r} contradicts the export's scenario "
                      f"section; allowed: {allowed} (export the policy again from its checkpoint)")
