"""One set of defaults (issue 9, BenchMARL-style): every shipped YAML spells out every field of its model,
and equals the model's defaults except where it deliberately overrides them (listed here, per file);
``make_algorithm_config`` of the default scenario and policy equals ``TD3Config()`` on every TD3/GRU
setting; every field of the scenario and policy models documents its unit and range."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rllib_depoint.config_utils import field_descriptions, flatten
from rllib_depoint.env.config import (
    SETTINGS,
    ULAAUT,
    URAAUT,
    ParabolicAUT,
    ScenarioConfig,
    load_scenario,
    load_setting,
)
from rllib_depoint.errors import ConfigError
from rllib_depoint.experiments.reproduce_rows import NETS
from rllib_depoint.policies import PolicyConfig, load_policy_config, make_algorithm_config
from rllib_depoint.policies.algorithm import TD3Config
from rllib_depoint.policies.config import EstimatorSettings, TD3Settings, td3_training_fields

ROOT = Path(__file__).resolve().parents[1]

#: the deliberate differences of each shipped scenario from ScenarioConfig() (the aut section against the
#: defaults of its own kind): dotted field -> the shipped value
SCENARIO_OVERRIDES = {
    "parabolic_1d": {"name": "parabolic_1d"},
    "parabolic_2d": {"name": "parabolic_2d", "geometry.dims": 2, "geometry.n_uavs": 3,
                     "estimator.search_halfwidth_deg": 1.0},
    # the paper's 20-element ULA (the ULAAUT default is a 16-element array), a larger motion RMS
    "ula_1d": {"name": "ula_1d", "aut.n_elements": 20, "motion.rms_deg": 0.8},
    # a 24 x 24 array (URAAUT default 12 x 12)
    "ura_2d": {"name": "ura_2d", "aut.n_x": 24, "aut.n_y": 24, "geometry.dims": 2, "geometry.n_uavs": 3,
               "estimator.search_halfwidth_deg": 1.0},
    # beyond the paper (issue 10): the optional sections against the defaults of their own kind; the grid
    # matcher (a moving track or vehicle-driven motion: no branch-and-bound bounds, the full window anyway)
    "leo_550_dish": {"name": "leo_550_dish", "estimator.matcher": "grid", "geometry.dims": 2, "geometry.n_uavs": 3,
                     "estimator.search_halfwidth_deg": 1.0, "uav.range_m": 200.0, "uav.max_accel_m_s2": 2.0},
    "esa_scan_2d": {"name": "esa_scan_2d", "estimator.matcher": "grid", "aut.n_x": 24, "aut.n_y": 24, "aut.element_exponent_q": 0.65,
                    "geometry.dims": 2, "geometry.n_uavs": 3, "estimator.search_halfwidth_deg": 1.0,
                    "uav.range_m": 50.0},
    "real_uav_1d": {"name": "real_uav_1d", "estimator.matcher": "grid", "uav.range_m": 50.0, "uav.position_error_m": 0.02,
                    "uav.separation_m": 1.0},
    "ship_2d": {"name": "ship_2d", "estimator.matcher": "grid", "geometry.dims": 2, "geometry.n_uavs": 3, "estimator.search_halfwidth_deg": 1.0,
                "motion.los_azimuth_deg": 45.0, "motion.loop.bandwidth_hz": 0.3, "motion.sea_state": 5,
                "motion.components": 3},
    "land_1d": {"name": "land_1d", "estimator.matcher": "grid", "motion.axis": "cross_elevation", "motion.loop.order": 1, "motion.loop.bandwidth_hz": 3.0,
                "motion.bump_amplitude_deg": 0.8},
}
#: the policy YAMLs ship this project's nets and update ratio (reproduce_rows.NETS, what Table I trains; the code
#: keeps Fujimoto's as its defaults) and nothing else that differs from the code
POLICY_OVERRIDES = {"centralized": {"name": "centralized", **NETS},  # the default structure
                    **{name: {"name": name, "structure": name, **NETS} for name in ("ctde_joint", "ctde_local")}}
#: the code's own values of the fields the YAMLs change (Fujimoto's nets and ratio, one env per runner)
FUJIMOTO = {k: getattr(getattr(PolicyConfig(), k.split(".")[0]), k.split(".")[1]) for k in NETS}
AUT_DEFAULTS = {"parabolic": ParabolicAUT, "ula": ULAAUT, "ura": URAAUT}


def _scenario_defaults(raw: dict) -> dict:
    """The model's defaults with the shipped file's kinds: its aut, and the optional sections it uses
    (motion kind, track kind, uav and its gust) at the defaults of their own kind."""
    from rllib_depoint.env.beyond_config import (
        GustConfig,
        LandMotionConfig,
        OrbitTrackConfig,
        ScanTrackConfig,
        ShipMotionConfig,
        UAVConfig,
    )
    from rllib_depoint.env.config import MotionConfig

    motion = {"random_acceleration": MotionConfig, "ship": ShipMotionConfig, "land": LandMotionConfig}
    track = {"orbit": OrbitTrackConfig, "scan": ScanTrackConfig}
    parts = {"aut": AUT_DEFAULTS[raw["aut.kind"]](), "motion": motion[raw.get("motion.kind", "random_acceleration")]()}
    if raw.get("track.kind") is not None:
        parts["track"] = track[raw["track.kind"]]()
    if any(k.startswith("uav.") for k in raw):
        parts["uav"] = UAVConfig(gust=GustConfig() if any(k.startswith("uav.gust.") for k in raw) else None)
    return flatten(ScenarioConfig.model_construct(**parts).model_dump(mode="json"))


def _diff(shipped: dict, defaults: dict) -> dict:
    return {k: v for k, v in shipped.items() if not _same(v, defaults[k])}


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return list(a) == list(b)
    return a == b or (isinstance(a, (int, float)) and isinstance(b, (int, float)) and float(a) == float(b))


def test_every_shipped_file_is_listed():
    shipped = sorted(p.stem for p in (ROOT / "env").glob("*.yaml"))
    assert shipped == sorted(SCENARIO_OVERRIDES), (
        f"list the deliberate overrides of each new scenario in SCENARIO_OVERRIDES: "
        f"{sorted(set(shipped) ^ set(SCENARIO_OVERRIDES))}")
    assert sorted(p.stem for p in (ROOT / "policies").glob("*.yaml")) == sorted(POLICY_OVERRIDES)


@pytest.mark.parametrize("name", sorted(SCENARIO_OVERRIDES))
def test_shipped_scenario_equals_the_defaults_but_for_its_overrides(name):
    raw = flatten(yaml.safe_load((ROOT / "env" / f"{name}.yaml").read_text()))
    # YAML reads 14.25e9 (no sign in the exponent) as a string, which pydantic would coerce: write floats
    assert not [k for k, v in raw.items() if isinstance(v, str) and k not in ("name",)
                and isinstance(flatten(ScenarioConfig().model_dump()).get(k, ""), float)]
    defaults = _scenario_defaults(raw)
    # nothing it names is unknown, and it spells out (at least) every section of the paper's model
    assert set(raw) <= set(defaults), set(raw) - set(defaults)
    paper_sections = ("aut", "geometry", "noise", "estimator", "observation", "action", "reward", "episode")
    assert {k for k in defaults if k.split(".")[0] in paper_sections} <= set(raw)
    assert _diff(raw, defaults) == SCENARIO_OVERRIDES[name]
    # and it loads to exactly that
    loaded = flatten(load_scenario(ROOT / "env" / f"{name}.yaml").model_dump(mode="json"))
    assert _diff(loaded, defaults) == SCENARIO_OVERRIDES[name]


@pytest.mark.parametrize("name", sorted(POLICY_OVERRIDES))
def test_shipped_policy_equals_the_defaults_but_for_its_structure(name):
    raw = flatten(yaml.safe_load((ROOT / "policies" / f"{name}.yaml").read_text()))
    defaults = flatten(PolicyConfig().model_dump(mode="json"))
    assert set(raw) <= set(defaults), set(raw) - set(defaults)
    assert _diff(raw, defaults) == POLICY_OVERRIDES[name]


#: the TD3Config attributes the policy YAML sets: each TD3/GRU setting
TD3_ATTRIBUTES = ["gamma", "tau", "actor_lr", "critic_lr", "train_batch_size_per_learner", "hidden", "policy_delay",
                  "target_noise", "target_noise_clip", "exploration_noise",
                  "num_steps_sampled_before_learning_starts", "updates_per_env_step", "replay_buffer_capacity",
                  "estimator_config", "structure", "metrics_start_step"]


def test_default_policy_builds_exactly_td3config_defaults():
    built = make_algorithm_config(ROOT / "env" / "parabolic_1d.yaml", ROOT / "policies" / "centralized.yaml",
                                  **FUJIMOTO)
    default = TD3Config()
    for attr in TD3_ATTRIBUTES:
        assert getattr(built, attr) == getattr(default, attr), attr
    # as shipped it differs in the nets and the update ratio alone (POLICY_OVERRIDES)
    shipped = make_algorithm_config(ROOT / "env" / "parabolic_1d.yaml", ROOT / "policies" / "centralized.yaml")
    assert [a for a in TD3_ATTRIBUTES if getattr(shipped, a) != getattr(default, a)] == [
        "hidden", "updates_per_env_step", "estimator_config"]
    assert (shipped.hidden, shipped.updates_per_env_step, shipped.estimator_config["hidden"]) == (
        NETS["td3.hidden"], NETS["td3.updates_per_env_step"], NETS["estimator.hidden"])
    assert shipped.num_envs_per_env_runner == NETS["env_runners.num_envs_per_env_runner"]
    # every TD3/GRU field of the schema reaches a TD3Config attribute, none is left out of the comparison
    assert set(td3_training_fields()) | {"structure", "metrics_start_step"} == set(TD3_ATTRIBUTES)
    assert default.estimator_config == EstimatorSettings().model_dump()
    assert default.hidden == TD3Settings().hidden and default.hidden is not TD3Settings().hidden


def test_estimator_config_is_validated_and_stays_a_plain_dict():
    cfg = TD3Config().training(estimator_config={"hidden": 32})
    assert type(cfg.estimator_config) is dict and cfg.estimator_config["hidden"] == 32
    assert cfg.estimator_settings == EstimatorSettings(hidden=32)
    for bad, field in [({"hidden": 0}, "hidden"), ({"hiden": 3}, "hiden"), ({"lr": float("inf")}, "lr"),
                       ({"kind": "lstm"}, "kind"), ({"num_layers": 9}, "num_layers")]:
        with pytest.raises(ConfigError, match=field):
            TD3Config().training(estimator_config=bad)
    # no GRU, no rate: the same rule through the typed model as through the policy YAML
    assert TD3Config().training(estimator_config={"kind": "none"}).estimator_config["use_rate"] is False
    assert load_policy_config({"estimator": {"kind": "none"}}).estimator.use_rate is False
    # a dict assigned past training() is still checked before anything is built
    cfg = make_algorithm_config(ROOT / "env" / "parabolic_1d.yaml", ROOT / "policies" / "centralized.yaml")
    cfg.estimator_config = {**cfg.estimator_config, "epochs": 0}
    with pytest.raises(ValueError, match="epochs"):
        cfg.validate()


@pytest.mark.parametrize("model", [ScenarioConfig, PolicyConfig], ids=lambda m: m.__name__)
def test_every_field_documents_unit_and_range(model):
    docs = field_descriptions(model)
    missing = [k for k, v in docs.items() if len(v) < 12]
    assert not missing, f"fields without a description: {missing}"
    assert len(docs) >= (40 if model is ScenarioConfig else 25)
    numeric = {k for k, v in flatten(ScenarioConfig.model_construct(aut=URAAUT()).model_dump() if model is ScenarioConfig
                                     else model().model_dump()).items()
               if isinstance(v, (int, float, list, tuple)) and not isinstance(v, bool)}
    for key in numeric:
        if key in docs and key not in ("geometry.dims",):
            text = docs[key]
            # a range: [a, b], (a, b], a..b, or (for a free-form count) a bound in words
            assert any(tok in text for tok in ("[", "(", "..", "<=", "<")), (key, text)


def test_settings_are_yaml_overlays_with_a_mapping_accessor():
    assert list(SETTINGS) == ["paper", "project"]
    project = SETTINGS["project"]
    assert project == load_setting("project").overrides
    assert project["action.mode"] == "offset" and project["observation.include_kalman"] is True
    project["action.mode"] = "changed"  # a fresh dict each time: nobody changes the shipped setting
    assert SETTINGS["project"]["action.mode"] == "offset"
    assert "best" not in SETTINGS
    with pytest.raises(KeyError):
        SETTINGS["best"]
    assert load_setting("none").overrides == {}
    with pytest.raises(ConfigError, match="paper, project, none"):
        load_setting("best")
    for name in SETTINGS:
        for scen in SCENARIO_OVERRIDES:
            cfg = load_scenario(ROOT / "env" / f"{scen}.yaml", setting=name)
            applied = flatten(cfg.model_dump(mode="json"))
            assert all(_same(applied[k], v) for k, v in SETTINGS[name].items())


def test_a_bad_setting_file_names_the_field(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("name: mine\noverrides:\n  action.mood: offset\n")
    with pytest.raises(ConfigError, match="overrides.action.mood: not a scenario field"):
        load_setting(bad)
    bad.write_text("name: mine\noverrides:\n  action.mode: jump\n")
    with pytest.raises(ConfigError, match="action.mode"):
        load_setting(bad)
    bad.write_text("name: mine\noverrides:\n  action.mode: step\n  geometry.n_uavs: 3\n")
    assert load_scenario(ROOT / "env" / "parabolic_1d.yaml", setting=str(bad)).geometry.n_uavs == 3
