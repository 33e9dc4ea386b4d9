"""``depoint config show|validate``, the one setting rule (every command defaults to the project's setting,
names it in its first output line), and shipped YAMLs found by bare name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from rllib_depoint.cli import build_parser, main
from rllib_depoint.env.config import DEFAULT_SETTING, SETTINGS
from rllib_depoint.resources import resolve, shipped_dir, shipped_names

ROOT = Path(__file__).resolve().parents[1]


def _show(capsys, *argv) -> dict:
    assert main(["config", "show", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_show_names_each_fields_source(capsys):
    out = _show(capsys, "--env", "parabolic_1d", "--policy", "ctde_joint", "--n-uavs", "3",
                "--env-set", "noise.peak_snr_db=25", "--set", "td3.warmup_steps=100", "--set", "estimator.kind=none")
    assert out["setting"] == "project"
    scen, pol = out["scenario"], out["policy"]
    assert scen["name"] == {"value": "parabolic_1d", "source": "yaml"}
    assert scen["action.mode"] == {"value": "offset", "source": "setting project"}
    assert scen["estimator.prior_limit_deg"] == {"value": 1.5, "source": "setting project"}
    assert scen["geometry.n_uavs"] == {"value": 3, "source": "--n-uavs"}
    assert scen["noise.peak_snr_db"] == {"value": 25, "source": "--env-set"}
    assert pol["structure"] == {"value": "ctde_joint", "source": "yaml"}
    assert pol["td3.warmup_steps"] == {"value": 100, "source": "--set"}
    # estimator.kind none switches the rate off: the YAML said true, a validator changed it
    assert pol["estimator.use_rate"] == {"value": False, "source": "derived"}
    # every field of the models is listed
    from rllib_depoint.config_utils import flatten
    from rllib_depoint.env import load_scenario

    assert set(scen) == set(flatten(load_scenario(ROOT / "env" / "parabolic_1d.yaml").model_dump()))


def test_show_defaults_setting_none_and_text_form(tmp_path, capsys):
    minimal = tmp_path / "minimal.yaml"
    minimal.write_text("name: minimal\ngeometry:\n  n_uavs: 3\n")
    out = _show(capsys, "--env", str(minimal), "--setting", "none")
    assert out["setting"] == "none"
    assert out["scenario"]["geometry.n_uavs"]["source"] == "yaml"
    assert out["scenario"]["aut.diameter_m"] == {"value": 0.6, "source": "default"}
    assert out["scenario"]["action.mode"] == {"value": "step", "source": "default"}
    assert out["policy_file"] == str(resolve("centralized", "policy"))  # the default policy
    assert main(["config", "show", "--env", "ula_1d", "--setting", "paper", "--describe"]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0] == "setting: paper"
    row = next(line for line in text if line.strip().startswith("aut.n_elements"))
    assert row.split()[1:3] == ["20", "yaml"] and "2..512" in row
    assert any(line.split()[:3] == ["action.mode", "step", "setting"] for line in text)


@pytest.mark.parametrize("path", sorted((ROOT / "env").glob("*.yaml")) + sorted((ROOT / "policies").glob("*.yaml"))
                         + sorted((ROOT / "env" / "settings").glob("*.yaml")) + sorted((ROOT / "tune").glob("*.yaml")),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_validate_accepts_every_shipped_yaml(path, capsys):
    assert main(["config", "validate", str(path)]) == 0
    out = capsys.readouterr().out
    kind = {"env": "scenario", "policies": "policy", "settings": "setting", "tune": "sweep"}[path.parent.name]
    assert out.startswith(f"ok: {path}: {kind} ")


@pytest.mark.parametrize("text, kind, needle", [
    ("aut:\n  kind: parabolic\n  diameter_m: 0.005\n", None, "never drops 3 dB"),
    ("geometry:\n  collision_distance_deg: .inf\n", None, "geometry.collision_distance_deg: Input should be a finite"),
    ("motion:\n  natural_freq_hz: 4.0\n", None, "allowed natural_freq_hz * step_s <"),
    ("td3:\n  hidden: [64, 0]\n", None, "td3.hidden.1: Input should be greater than or equal to 1"),
    ("structure: decentral\n", None, "structure"),
    ("name: s\noverrides:\n  action.modes: step\n", None, "overrides.action.modes: not a scenario field"),
    ("name: s\nscenario: nowhere.yaml\npolicy: x.yaml\nbudget: {}\ntrials: 1\nspace: {}\n", None, "budget"),
    ("estimator:\n  search_halfwidth_deg: 9\n", None, "search window is wider than the test area"),
    ("estimator:\n  hidden: 9999\n", None, "estimator.hidden: Input should be less than or equal to 1024"),
    ("name: x\n", None, "cannot tell whether this is a scenario, policy, setting or sweep"),
    ("name: x\n", "policy", None),  # valid once the kind is given
    ("- 1\n", None, "mapping"),
    ("aut: [unclosed\n", None, "not valid YAML"),
    ("\x00\x01binary", None, "config file"),
])
def test_validate_rejects_bad_files_with_exit_2(tmp_path, capsys, text, kind, needle):
    path = tmp_path / "candidate.yaml"
    path.write_bytes(text.encode())
    code = main(["config", "validate", str(path), *(["--kind", kind] if kind else [])])
    captured = capsys.readouterr()
    if needle is None:
        assert code == 0 and captured.out.startswith("ok:")
    else:
        assert code == 2 and needle in captured.err, captured.err


def test_validate_checks_scenarios_in_the_setting_too(tmp_path, capsys):
    # valid as written (step actions), impossible in the project setting (window centre beyond the area)
    path = tmp_path / "small.yaml"
    data = yaml.safe_load((ROOT / "env" / "parabolic_1d.yaml").read_text())
    data["geometry"]["area_halfwidth_deg"] = 1.2
    data["estimator"]["search_halfwidth_deg"] = 1.0
    path.write_text(yaml.safe_dump(data))
    assert main(["config", "validate", str(path), "--setting", "none"]) == 0
    assert "valid as written" in capsys.readouterr().out
    assert main(["config", "validate", str(path)]) == 2
    assert "estimator.prior_limit_deg 1.5 lies outside the test area" in capsys.readouterr().err


def _default_setting(argv: list[str]) -> str:
    args = build_parser().parse_args(argv)
    return args.setting


@pytest.mark.parametrize("argv", [["baseline", "--env", "parabolic_1d"], ["train", "--env", "parabolic_1d"],
                                  ["demo"], ["reproduce"], ["config", "show"]], ids=lambda a: a[0])
def test_every_command_defaults_to_the_project_setting(argv):
    assert DEFAULT_SETTING == "project" and _default_setting(argv) == "project"
    assert _default_setting([*argv, "--setting", "paper"]) == "paper"
    assert _default_setting([*argv, "--setting", "none"]) == "none"
    with pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--setting", "best"])


def test_sweeps_base_defaults_to_the_project_setting():
    from rllib_depoint.tune.config import SweepConfig

    assert SweepConfig.model_fields["setting"].default == "project"


def test_baseline_and_reproduce_name_the_setting_in_their_first_line(tmp_path, capsys):
    assert main(["baseline", "--env", "parabolic_1d", "--controller", "static", "--episodes", "2"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == "baseline: static on parabolic_1d, setting project, 2 test episodes"
    assert main(["baseline", "--env", "parabolic_1d", "--controller", "static", "--episodes", "2",
                 "--setting", "none"]) == 0
    assert "setting none" in capsys.readouterr().out.splitlines()[0]
    assert main(["reproduce", "--report-only", "--rows", "1d_static_parabolic", "1d_uav_parabolic_paper",
                 "--runs", str(tmp_path / "runs"), "--results", str(tmp_path / "results"), "--episodes", "2"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == "reproduce: 2 rows, setting project (1d_uav_parabolic_paper: paper)"


def test_reproduce_rows_take_the_commands_setting():
    from rllib_depoint.experiments.reproduce_rows import ROWS, TABLE1

    fixed = {r.key: r.setting for r in TABLE1 if r.setting}
    assert fixed == {"1d_uav_parabolic_paper": "paper", "1d_uav_parabolic_nogru": "paper"}
    # no row carries a copy of a setting's fields: the setting is data (env/settings/), applied per run
    for row in TABLE1:
        assert not set(row.env_overrides) & set(SETTINGS["project"]), row.key
    assert ROWS["2d_2uav_rate_cal"].env_overrides == {"estimator.gain_offset": "calibrated"}


def test_shipped_files_resolve_by_bare_name_and_by_folder_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # outside the checkout: env/... does not exist here
    for kind, folder, name in [("scenario", "env", "parabolic_1d"), ("policy", "policies", "centralized"),
                               ("setting", "env/settings", "paper"), ("sweep", "tune", "network")]:
        expected = (shipped_dir(kind) / f"{name}.yaml").resolve()
        assert name in shipped_names(kind)
        for text in (name, f"{name}.yaml", f"{folder}/{name}.yaml"):
            assert resolve(text, kind) == expected
    # a file the user gives wins over a shipped one of the same name
    own = tmp_path / "env" / "parabolic_1d.yaml"
    own.parent.mkdir()
    own.write_text("name: mine\n")
    assert resolve("env/parabolic_1d.yaml", "scenario") == Path("env/parabolic_1d.yaml")
    with pytest.raises(ValueError, match="shipped: .*parabolic_1d"):
        resolve("parabolic_3d", "scenario")
    with pytest.raises(SystemExit) as exc:
        main(["config", "show", "--env", "nowhere", "--json"])
    assert exc.value.code == 2


def test_a_sweep_names_its_base_by_shipped_name(tmp_path, capsys):
    from rllib_depoint.tune.config import load_sweep

    path = tmp_path / "mine.yaml"
    path.write_text("name: mine\nscenario: parabolic_1d\npolicy: centralized.yaml\n"
                    "budget: {steps_per_trial: 1000, report_every_steps: 500, grace_period_steps: 500}\n"
                    "trials: 2\nspace:\n  policy:\n    td3.actor_lr: {dist: loguniform, low: 1.0e-4, high: 1.0e-3}\n")
    sweep = load_sweep(path)
    assert sweep.scenario == str(resolve("parabolic_1d", "scenario")) and sweep.setting == "project"
    assert sweep.policy == str(resolve("centralized", "policy"))
    assert sweep.scenario_overrides()["action.mode"] == "offset"
    path.write_text(path.read_text().replace("scenario: parabolic_1d", "scenario: parabolic_9d"))
    assert main(["config", "validate", str(path)]) == 2
    assert "or name a shipped scenario" in capsys.readouterr().err
