"""Issue 22, configuration validation: every case is a bad input a user can give, and each must end with
exit code 2 (CLI) or ``ConfigError`` (library) naming the field and what is allowed -- never a traceback,
never exit 0 on an impossible value, never a setting or override silently replacing what the YAML says.
docs/reliability.md ("Round 2 (issue 22): configuration") lists the cases and their messages."""

from __future__ import annotations

import json
import math
import shutil
import typing
from pathlib import Path

import annotated_types as at
import pytest
import yaml
from pydantic import AllowInfNan, BaseModel

from rllib_depoint.cli import main
from rllib_depoint.config_utils import _models_in, read_yaml
from rllib_depoint.env import load_scenario
from rllib_depoint.env.config import ScenarioConfig, SettingConfig
from rllib_depoint.errors import ConfigError
from rllib_depoint.policies import load_policy_config
from rllib_depoint.policies.config import PolicyConfig
from rllib_depoint.tune.config import SweepConfig, load_sweep
from rllib_depoint.tune.corners import MAX_CORNERS, corners

ROOT = Path(__file__).resolve().parents[1]


def _yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _scenario(tmp_path: Path, base: str, **dotted) -> Path:
    """A copy of a shipped scenario with dotted fields changed (written into ``tmp_path``)."""
    data = yaml.safe_load((ROOT / "env" / f"{base}.yaml").read_text())
    for key, value in dotted.items():
        cur = data
        *parts, last = key.split(".")
        for p in parts:
            cur = cur[p]
        cur[last] = value
    return _yaml(tmp_path / f"{base}_changed.yaml", data)


def _fails(capsys, argv: list[str], *needles: str) -> str:
    """Run the CLI; it must exit 2 with every needle in its error message."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


# ------------------------------------------------------------------------------ 1. non-UTF-8 YAML
@pytest.mark.parametrize("kind", ["scenario", "policy", "sweep"])
def test_a_non_utf8_yaml_names_the_file_and_the_byte_offset(tmp_path, capsys, kind):
    bad = tmp_path / f"latin1_{kind}.yaml"
    text = (ROOT / {"scenario": "env/parabolic_1d.yaml", "policy": "policies/centralized.yaml",
                    "sweep": "tune/reward.yaml"}[kind]).read_bytes()
    bad.write_bytes(b"# caf\xe9 au lait\n" + text)  # a Latin-1 comment: byte 5 of line 1
    _fails(capsys, ["config", "validate", str(bad), "--kind", kind], str(bad), "not UTF-8", "byte 5 (line 1)",
           "0xe9")
    with pytest.raises(ConfigError, match="byte 5"):
        read_yaml(bad)


def test_commands_refuse_a_non_utf8_scenario_and_utf16_too(tmp_path, capsys):
    utf16 = tmp_path / "utf16.yaml"
    utf16.write_bytes((ROOT / "env" / "parabolic_1d.yaml").read_text().encode("utf-16"))
    _fails(capsys, ["baseline", "--env", str(utf16), "--episodes", "1"], str(utf16), "byte 0 (line 1)",
           "save the file as UTF-8")
    _fails(capsys, ["config", "show", "--env", str(utf16)], "not UTF-8")
    bom = tmp_path / "bom.yaml"  # UTF-8 with a byte-order mark is UTF-8: accepted
    bom.write_bytes(b"\xef\xbb\xbf" + (ROOT / "env" / "parabolic_1d.yaml").read_bytes())
    assert read_yaml(bom)["name"] == "parabolic_1d"


# ------------------------------------------------------------------- 2. physical plausibility
def test_a_leo_pass_below_the_horizon_all_episode_is_refused(tmp_path, capsys):
    path = _scenario(tmp_path, "leo_550_dish", **{"track.altitude_km": 150.0, "track.cross_track_km": 3000.0})
    err = _fails(capsys, ["config", "validate", str(path)], "below the horizon at 1001 of the episode's 1001 steps",
                 "track.cross_track_km 3000", "track.altitude_km 150", "allowed |track.cross_track_km| < 1370")
    assert "point into the ground" in err
    with pytest.raises(ConfigError, match="horizon"):
        load_scenario(path, setting="none")


def test_a_pass_partly_below_the_horizon_names_its_visible_part(tmp_path, capsys):
    # 550 km zenith pass: above the horizon for +-381 s around the culmination; a 1000 s episode from 0 s
    path = _scenario(tmp_path, "leo_550_dish", **{"track.start_s": 0.0, "episode.length": 10000})
    _fails(capsys, ["config", "validate", str(path)], "above the horizon from -381 s to 381 s",
           "episode.length <= 7620", "track.start_s >= -381")
    path = _scenario(tmp_path, "leo_550_dish", **{"track.start_s": 300.0})  # 100 s from 300 s: ends at 400 s
    _fails(capsys, ["config", "validate", str(path)], "allowed track.start_s in [-381, 281] s")
    # inside the visible part: valid
    ok = _scenario(tmp_path, "leo_550_dish", **{"track.start_s": 200.0})
    assert main(["config", "validate", str(ok)]) == 0


def test_a_real_uav_range_inside_the_dishs_near_field_is_refused(tmp_path, capsys):
    path = _scenario(tmp_path, "real_uav_1d", **{"uav.range_m": 2.0})
    _fails(capsys, ["config", "validate", str(path)], "uav.range_m 2 m", "2 D^2 / lambda = 34.2 m",
           "allowed uav.range_m >= 34.2 m")
    assert main(["config", "validate", str(_scenario(tmp_path, "real_uav_1d", **{"uav.range_m": 35.0}))]) == 0


def test_a_real_uav_separation_that_fits_no_formation_is_refused_in_metres_and_degrees(tmp_path, capsys):
    path = _scenario(tmp_path, "real_uav_1d", **{"uav.separation_m": 1000.0})
    _fails(capsys, ["config", "validate", str(path)], "uav.separation_m 1000 m at uav.range_m 50 m is 1146 deg",
           "geometry.area_halfwidth_deg 5 deg, 8.73 m wide", "allowed uav.separation_m <= 8.73 m (10 deg)")
    # 3 UAVs in 1D need two gaps: 4.36 m at 50 m is the most
    path = _scenario(tmp_path, "real_uav_1d", **{"uav.separation_m": 5.0, "geometry.n_uavs": 3})
    _fails(capsys, ["config", "validate", str(path)], "allowed uav.separation_m <= 4.36 m (5 deg)")


def test_env_set_into_a_section_the_scenario_switches_off_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    _fails(capsys, ["train", "--env", "parabolic_1d", "--policy", "centralized", "--env-set", "uav.max_speed_m_s=3",
                    "--out", str(out)], "uav.max_speed_m_s (--env-set)", "the uav section is off", "(uav: null)",
           "give it whole")
    assert not out.exists()  # refused before any folder was made
    _fails(capsys, ["config", "show", "--env", "parabolic_1d", "--env-set", "track.altitude_km=550"],
           "track.altitude_km (--env-set)", "the track section is off")
    # the section given whole is a deliberate choice: accepted, with the user's value
    assert main(["config", "show", "--env", "parabolic_1d", "--env-set", 'uav={"range_m": 60}', "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario"]["uav.range_m"]["value"] == 60
    # a scenario that has the section: its fields can be overridden
    cfg = load_scenario(ROOT / "env" / "real_uav_1d.yaml", **{"uav.max_speed_m_s": 4.0})
    assert cfg.uav.max_speed_m_s == 4.0


# ------------------------------------------------------------ 3. one finite, ranged float type
#: float fields whose range is another field's: a sweep's range ends and choices (loaded at the corners)
_RANGE_OF_ANOTHER_FIELD = {("Uniform", "low"), ("Uniform", "high"), ("LogUniform", "low"), ("LogUniform", "high"),
                           ("Choice", "values")}


def _float_annotations(tp) -> list:
    """Each place in an annotation where a float is: the Annotated[...] (or bare float) that holds it."""
    if tp is float:
        return [tp]
    if typing.get_origin(tp) is typing.Annotated and typing.get_args(tp)[0] is float:
        return [tp]
    return [x for a in typing.get_args(tp) if not (isinstance(a, type) and issubclass(a, BaseModel))
            for x in _float_annotations(a)]


def _float_fields():
    seen, out = set(), []

    def walk(model):
        if model in seen:
            return
        seen.add(model)
        for name, info in model.model_fields.items():
            for sub in _models_in(info.annotation):
                walk(sub)
            places = _float_annotations(info.annotation)
            if places:
                out.append((model, name, info, places))

    for m in (ScenarioConfig, SettingConfig, PolicyConfig, SweepConfig):
        walk(m)
    return out


def _bounds(meta) -> tuple[bool, bool]:
    lo = any(isinstance(x, (at.Ge, at.Gt)) for x in meta)
    hi = any(isinstance(x, (at.Le, at.Lt)) for x in meta)
    return lo, hi


def test_every_float_field_of_the_schemas_is_finite_and_ranged():
    fields = _float_fields()
    assert len(fields) > 80  # the walk reaches the nested sections
    for model, name, info, places in fields:
        for place in places:
            # ``x: Finite = Field(...)``: pydantic moves Finite's metadata onto the field
            meta = info.metadata if place is float else typing.get_args(place)[1:]
            assert any(isinstance(m, AllowInfNan) and not m.allow_inf_nan for m in meta), \
                f"{model.__name__}.{name}: not Finite"
            if (model.__name__, name) in _RANGE_OF_ANOTHER_FIELD:
                continue
            element = [b for m in meta if hasattr(m, "metadata") for b in m.metadata]
            lo, hi = _bounds([*info.metadata, *element])
            assert lo and hi, f"{model.__name__}.{name}: no {'lower' if not lo else 'upper'} bound"


#: int fields whose range is another field's: a sweep's int range ends
_INT_RANGE_OF_ANOTHER_FIELD = {("IntRange", "low"), ("IntRange", "high"), ("Choice", "values")}


def test_every_int_field_of_the_schemas_is_ranged():
    """A typo (``trials: 1000000000``, ``steps_per_trial: 2e12``) is refused by name, not run."""
    seen, checked = set(), 0

    def walk(model):
        nonlocal checked
        if model in seen:
            return
        seen.add(model)
        for name, info in model.model_fields.items():
            for sub in _models_in(info.annotation):
                walk(sub)
            is_int = info.annotation is int or typing.get_args(info.annotation)[:1] == (int,) or \
                any(a is int for a in typing.get_args(info.annotation))
            if not is_int or (model.__name__, name) in _INT_RANGE_OF_ANOTHER_FIELD:
                continue
            lo, hi = _bounds(info.metadata)
            assert lo and hi, f"{model.__name__}.{name}: no {'lower' if not lo else 'upper'} bound"
            checked += 1

    for m in (ScenarioConfig, SettingConfig, PolicyConfig, SweepConfig):
        walk(m)
    assert checked > 25
    data = yaml.safe_load((ROOT / "tune" / "reward.yaml").read_text())
    data.update(scenario=str(ROOT / "env" / "parabolic_1d.yaml"), policy=str(ROOT / "policies" / "centralized.yaml"),
                trials=10**9)
    with pytest.raises(ConfigError, match="trials: Input should be less than or equal to 10000"):
        load_sweep(data)


def _float_paths(data: dict, model) -> list[str]:
    """Dotted paths of the float fields present in validated ``data`` of ``model``."""
    out = []
    for key, value in data.items():
        if isinstance(value, dict):
            out += [f"{key}.{p}" for p in _float_paths(value, model)]
        elif isinstance(value, float) and not isinstance(value, bool):
            out.append(key)
    return out


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_every_float_field_refuses_inf_and_nan_naming_it(bad):
    for base in ("parabolic_1d", "real_uav_1d", "leo_550_dish", "ship_2d", "esa_scan_2d", "ula_1d"):
        cfg = load_scenario(ROOT / "env" / f"{base}.yaml")
        for path in _float_paths(cfg.model_dump(), ScenarioConfig):
            with pytest.raises(ConfigError, match=path.replace(".", r"\.")):
                load_scenario(ROOT / "env" / f"{base}.yaml", setting="none", **{path: bad})
    pol = load_policy_config(ROOT / "policies" / "centralized.yaml")
    for path in _float_paths(pol.model_dump(), PolicyConfig):
        with pytest.raises(ConfigError, match=path.replace(".", r"\.")):
            load_policy_config(ROOT / "policies" / "centralized.yaml", **{path: bad})
    data = yaml.safe_load((ROOT / "tune" / "reward.yaml").read_text())
    data["space"]["scenario"]["reward.collision_penalty"]["high"] = bad
    data.update(scenario=str(ROOT / "env" / "parabolic_1d.yaml"), policy=str(ROOT / "policies" / "centralized.yaml"))
    with pytest.raises(ConfigError, match="reward.collision_penalty"):
        load_sweep(data)


# ------------------------------------------------------------------ 4. a sweep's whole space
def _sweep(tmp_path: Path, scenario_space: dict, **extra) -> Path:
    return _yaml(tmp_path / "cross.yaml", {
        "name": "cross", "scenario": str(ROOT / "env" / "parabolic_1d.yaml"),
        "policy": str(ROOT / "policies" / "centralized.yaml"),
        "budget": {"steps_per_trial": 1000, "report_every_steps": 500, "grace_period_steps": 500},
        "trials": 2, "space": {"scenario": scenario_space}, **extra})


CROSS = {"episode.length": {"dist": "int", "low": 100, "high": 1000},
         "reward.start_step": {"dist": "int", "low": 0, "high": 900}}


def test_config_validate_checks_a_sweeps_corners(tmp_path, capsys):
    path = _sweep(tmp_path, CROSS)
    _fails(capsys, ["config", "validate", str(path)], "space.scenario (episode.length, reward.start_step)",
           "the corner episode.length=100, reward.start_step=900", "reward.start_step must be smaller than "
           "episode.length", "after Tune started")
    # each range alone is fine: only their combination fails
    for field in CROSS:
        assert main(["config", "validate", str(_sweep(tmp_path, {field: CROSS[field]}))]) == 0
    # a categorical choice is a corner too: a search window wider than the smaller test area
    path = _sweep(tmp_path, {"geometry.area_halfwidth_deg": {"dist": "choice", "values": [3.0, 5.0]},
                             "estimator.search_halfwidth_deg": {"dist": "uniform", "low": 0.5, "high": 4.0}})
    _fails(capsys, ["config", "validate", str(path)],
           "the corner geometry.area_halfwidth_deg=3.0, estimator.search_halfwidth_deg=4.0",
           "estimator.search_halfwidth_deg 4: the search window is wider than the test area")


def test_the_sweep_command_runs_the_same_check_before_tune_starts(tmp_path, capsys):
    out = tmp_path / "sweep_out"
    _fails(capsys, ["sweep", str(_sweep(tmp_path, CROSS)), "--out", str(out), "--tracking-uri", "none"],
           "the corner episode.length=100, reward.start_step=900")
    assert not out.exists()


def test_corners_are_every_combination_then_capped():
    two = corners({"a": _dist(0, 1), "b": _dist(0, 1)})
    assert sorted(tuple(c.values()) for c in two) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    from rllib_depoint.tune.config import Choice

    many = {f"x{i}": _dist(0, 1) for i in range(12)}
    many["c"] = Choice(dist="choice", values=["p", "q", "r"])
    got = corners(many)
    assert len(got) == MAX_CORNERS + 2 * 2  # the numeric corners, then each other choice at both extremes
    assert {c["c"] for c in got} == {"p", "q", "r"}
    assert {"x0": 1, "x11": 1, "c": "r"}.items() <= next(c for c in got if c["c"] == "r" and c["x0"] == 1).items()


def _dist(low, high):
    from rllib_depoint.tune.config import IntRange

    return IntRange(dist="int", low=low, high=high)


@pytest.mark.system  # every shipped YAML, each scenario's physics built: ~15 s
def test_the_shipped_sweeps_scenarios_and_policies_still_validate(capsys):
    for folder in ("env", "env/settings", "policies", "tune"):
        for path in sorted((ROOT / folder).glob("*.yaml")):
            assert main(["config", "validate", str(path)]) == 0, capsys.readouterr().err


# -------------------------------------------------- 5. a setting never replaces an invalid value
def test_a_setting_does_not_hide_an_invalid_yaml_value(tmp_path, capsys):
    path = _scenario(tmp_path, "parabolic_1d", **{"estimator.refine": "maybe"})
    for setting in ("project", "paper", "none"):  # both settings set estimator.refine; none leaves it
        _fails(capsys, ["baseline", "--env", str(path), "--episodes", "1", "--setting", setting],
               "estimator.refine", "valid boolean", "'maybe'")
    _fails(capsys, ["config", "validate", str(path)], "estimator.refine")
    _fails(capsys, ["config", "show", "--env", str(path)], "as written, before setting project", "estimator.refine")
    # an --env-set over an invalid value does not hide it either
    with pytest.raises(ConfigError, match="as written"):
        load_scenario(path, setting="none", **{"estimator.refine": True})


def test_a_set_override_does_not_hide_an_invalid_policy_value(tmp_path, capsys):
    data = yaml.safe_load((ROOT / "policies" / "centralized.yaml").read_text())
    data["td3"]["tau"] = "fast"
    path = _yaml(tmp_path / "bad_policy.yaml", data)
    out = tmp_path / "run"
    _fails(capsys, ["train", "--env", "parabolic_1d", "--policy", str(path), "--set", "td3.tau=0.01",
                    "--out", str(out)], "td3.tau", "as written, before --set")
    assert not out.exists()


# ----------------------------------------------------------- 6. policy.json checked on every read
@pytest.fixture(scope="module")
def export(tmp_path_factory):
    """A real (untrained, tiny) policy export of the 1D dish in the project setting, built without Ray."""
    from rllib_depoint.env import obs_layout
    from rllib_depoint.policies.config import EstimatorSettings
    from rllib_depoint.policies.export import ActingModule, export_policy
    from rllib_depoint.policies.inference import InferencePolicy

    cfg = load_scenario(ROOT / "env" / "parabolic_1d.yaml", setting="project")
    lay = obs_layout(cfg)
    mc = {"layout": lay.to_dict(), "hidden": [8], "estimator": EstimatorSettings(hidden=4).model_dump(),
          "action_dim": lay.n_uavs * lay.dims, "input_index": None}
    policy = InferencePolicy([ActingModule(mc)], lay.n_uavs, lay.dims)
    policy.structure = "centralized"
    return export_policy(policy, tmp_path_factory.mktemp("export") / "policy", scenario=cfg)


def _edited(export: Path, tmp_path: Path, edit) -> Path:
    folder = tmp_path / "edited"
    shutil.copytree(export, folder)
    meta = json.loads((folder / "policy.json").read_text())
    edit(meta)
    (folder / "policy.json").write_text(json.dumps(meta))
    return folder


@pytest.mark.parametrize("edit, needles", [
    (lambda m: m["action"].update(mode="teleport"), ["action.mode", "'step' or 'offset'", "'teleport'"]),
    (lambda m: m["action"].update(mode="step"), ["action.mode", "contradicts", "the scenario's 'offset'"]),
    (lambda m: m["action"].update(max_step_deg=-1), ["action.max_step_deg", "greater than 0"]),
    (lambda m: m["scenario"]["action"].update(mode="teleport"), ["its scenario section", "action.mode"]),
    (lambda m: m["scenario_summary"].update(n_uavs=5), ["scenario_summary.n_uavs", "contradicts"]),
    (lambda m: m.update(residual_scale=7), ["residual_scale 7: allowed a number in [0, 1]"]),
    (lambda m: m.update(estimate_scale=float("nan")), ["estimate_scale nan: allowed a number in [0, 1]"]),
    (lambda m: m["weights"].update(file="../../victim.safetensors"), ["weights.file", "should match pattern"]),
    (lambda m: m.update(structure="swarm"), ["structure", "'centralized', 'ctde_joint' or 'ctde_local'"]),
    (lambda m: m.update(flight_mode="aggressive"), ["flight_mode", "Extra inputs are not permitted"]),
])
def test_an_edited_policy_json_is_refused_before_it_reaches_the_onnx_metadata(export, tmp_path, capsys, edit,
                                                                               needles):
    folder = _edited(export, tmp_path, edit)
    onnx = tmp_path / "policy.onnx"
    _fails(capsys, ["export", str(folder), "--onnx", str(onnx)], str(folder / "policy.json"), *needles)
    assert not onnx.exists()


def test_a_valid_export_still_loads(export):
    from rllib_depoint.policies.export import load_policy, read_policy_meta

    # what export_onnx copies into the ONNX metadata is this checked meta (tests/test_export.py writes the
    # ONNX files of valid exports)
    assert load_policy(export).meta == read_policy_meta(export)
    assert read_policy_meta(export)["action"]["mode"] == "offset"
