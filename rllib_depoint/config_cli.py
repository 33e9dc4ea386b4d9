"""``depoint config show`` / ``depoint config validate``, and the setting rule every command shares.

The setting rule: every command that builds a scenario (``baseline``, ``train``, ``demo``, ``reproduce``'s
rows, a sweep's base) applies the same measurement-system setting unless told otherwise -- the project's
(``env/settings/project.yaml``) -- with ``--setting paper|project`` (or a setting YAML), and ``--setting
none`` for the scenario YAML as written.  Layers, lowest first: the model's defaults, the scenario YAML,
the setting, then ``--n-uavs`` / ``--env-set`` (policy: defaults, the policy YAML, ``--set``).  Each command
names its setting in the first line it prints, and a training records it in ``config.json``
(``"setting": name``).

``config show`` prints the fully resolved scenario and policy with each field's source (``default``,
``yaml``, ``setting <name>``, ``--n-uavs`` / ``--env-set`` / ``--set``, or ``derived`` where a validator
changed a value); ``config validate FILE`` checks a scenario, policy, setting or sweep YAML (the kind from
its content, or ``--kind``) without running anything: exit 0 when valid, 2 (with the field and its allowed
range) when not.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from .config_utils import field_descriptions, flatten, read_yaml, resolve_with_sources
from .env.config import (
    DEFAULT_SETTING,
    EstimatorConfig,
    ScenarioConfig,
    load_setting,
    setting_name,
    setting_names,
)
from .env.settings import scenario_layers
from .errors import ConfigError, UserInputError
from .experiments.scenario_input import load_checked_scenario  # noqa: F401 (the commands import it from here)
from .resources import arg_type, default_policy, default_scenario, resolve, shipped_path
from .tune.config import load_sweep

KINDS = ("scenario", "policy", "setting", "sweep")


# ------------------------------------------------------------------------------- the setting option
def setting_arg(text: str) -> str:
    """argparse ``type=`` of ``--setting``: a shipped setting name, ``none``, or a setting YAML path."""
    try:
        load_setting(text)
    except UserInputError as exc:
        looks_like_file = "/" in text or text.endswith(".yaml")
        detail = str(exc) if looks_like_file and Path(text).is_file() else (
            f"invalid choice: {text!r} (choose from {', '.join(setting_names())}, or a setting YAML file)")
        raise argparse.ArgumentTypeError(detail) from None
    return text


def add_setting_option(parser: argparse.ArgumentParser, what: str = "the scenario") -> None:
    """``--setting NAME`` with the shared default (the project's)."""
    parser.add_argument(
        "--setting", type=setting_arg, default=DEFAULT_SETTING, metavar="NAME",
        help=f"measurement-system setting applied over {what} before --env-set (env/settings/*.yaml, "
             f"docs/results/README.md): project (default), paper, none (the YAML as written), or a setting YAML")


def setting_label(setting: str | None) -> str:
    """``project`` / ``paper`` / ``none`` / a custom setting's name, for first lines and config.json."""
    return setting_name(setting)


# ------------------------------------------------------------------------------------ config show
def _scenario_layers(env: str, setting: str | None, n_uavs: int | None, env_set: dict[str, Any]):
    return [("yaml", read_yaml(env)), *scenario_layers(setting, n_uavs, env_set=env_set)]


def resolved_sources(env: str, policy: str | None, setting: str | None, n_uavs: int | None = None,
                     env_set: dict[str, Any] | None = None, policy_set: dict[str, Any] | None = None
                     ) -> dict[str, Any]:
    """``{"setting": name, "scenario": {field: (value, source)}, "policy": {...} | None}`` -- what
    ``config show`` prints.  Raises ``ConfigError`` like the commands themselves would."""
    # lazy: policies.config (pydantic models, ~15 ms): `depoint baseline` imports config_cli, not it
    from .policies.config import PolicyConfig

    cfg = load_checked_scenario(env, setting, n_uavs, env_set)  # the real thing: paths, physics, errors
    _, scen = resolve_with_sources(ScenarioConfig, _scenario_layers(env, setting, n_uavs, env_set or {}), env)

    for key, value in flatten(cfg.model_dump(mode="json")).items():  # e.g. a measured file's absolute path
        scen[key] = (value, scen.get(key, (None, "default"))[1])
    out: dict[str, Any] = {"setting": setting_label(setting), "scenario_file": str(env), "scenario": scen,
                           "policy_file": None, "policy": None}
    if policy is not None:
        layers = [("yaml", read_yaml(policy))]
        if policy_set:
            layers.append(("--set", dict(policy_set)))
        _, pol = resolve_with_sources(PolicyConfig, layers, policy)
        out.update(policy_file=str(policy), policy=pol)
    return out


def _format_value(value: Any) -> str:
    return json.dumps(value) if not isinstance(value, str) else value


def format_sources(resolved: dict[str, Any], describe: bool = False) -> str:
    # lazy: policies.config (pydantic models, ~15 ms): `depoint baseline` imports config_cli, not it
    from .policies.config import PolicyConfig

    lines = [f"setting: {resolved['setting']}"]
    for part, model in (("scenario", ScenarioConfig), ("policy", PolicyConfig)):
        fields = resolved[part]
        if fields is None:
            continue
        docs = field_descriptions(model) if describe else {}
        lines.append(f"{part}: {resolved[part + '_file']}")
        width = max(len(k) for k in fields) + 2
        vwidth = min(28, max(len(_format_value(v)) for v, _ in fields.values())) + 2
        for key, (value, source) in fields.items():
            line = f"  {key:<{width}}{_format_value(value):<{vwidth}}{source}"
            if describe and docs.get(key):
                line += f"  -- {docs[key]}"
            lines.append(line)
    return "\n".join(lines)


def cmd_config_show(args) -> int:
    resolved = resolved_sources(args.env or default_scenario(), args.policy or default_policy(), args.setting,
                                args.n_uavs, dict(args.env_set), dict(args.set))
    if args.json:
        as_json = {k: ({f: {"value": v, "source": s} for f, (v, s) in val.items()} if isinstance(val, dict) else val)
                   for k, val in resolved.items()}
        print(json.dumps(as_json, indent=2))
    else:
        print(format_sources(resolved, describe=args.describe))
    return 0


# -------------------------------------------------------------------------------- config validate
_SCENARIO_KEYS = {"aut", "geometry", "noise", "motion", "observation", "action", "reward", "episode"}
_POLICY_KEYS = {"structure", "td3"}
_SWEEP_KEYS = {"space", "budget", "trials", "metric", "fixed"}


def detect_kind(data: dict[str, Any], path: Path) -> str:
    """The kind of a config YAML from its keys (a policy has td3/structure, a sweep space/budget/trials, a
    setting overrides, a scenario aut/geometry/...), else from its folder (env/settings, env, policies,
    tune); ``ConfigError`` when neither tells."""
    keys = set(data)
    if keys & _SWEEP_KEYS:
        return "sweep"
    if "overrides" in keys:
        return "setting"
    if keys & _POLICY_KEYS:
        return "policy"
    if keys & _SCENARIO_KEYS:
        return "scenario"
    est = data.get("estimator")
    if isinstance(est, dict) and est:
        # lazy: policies.config (pydantic models, ~15 ms): `depoint baseline` imports config_cli, not it
        from .policies.config import EstimatorSettings

        if set(est) <= set(EstimatorSettings.model_fields) and not set(est) <= set(EstimatorConfig.model_fields):
            return "policy"
        if set(est) <= set(EstimatorConfig.model_fields):
            return "scenario"
    parts = path.resolve().parts
    for folder, kind in (("settings", "setting"), ("env", "scenario"), ("policies", "policy"), ("tune", "sweep")):
        if len(parts) > 1 and parts[-2] == folder:
            return kind
    raise ConfigError(f"{path}: cannot tell whether this is a scenario, policy, setting or sweep YAML (none of "
                      f"their sections is there); give --kind {'|'.join(KINDS)}")


def validate_file(path: str | Path, kind: str | None = None, setting: str | None = None) -> tuple[str, str]:
    """Check a config YAML without running anything; returns (kind, a one-line summary), raises
    ``ConfigError`` naming the bad field."""
    path = Path(path)
    data = read_yaml(path)
    kind = kind or detect_kind(data, path)
    if kind == "scenario":
        cfg = load_checked_scenario(path, None)
        checked = ["as written"]
        setting = DEFAULT_SETTING if setting is None else setting
        if setting != "none":
            load_checked_scenario(path, setting)
            checked.append(f"in the {setting_label(setting)} setting")
        aut = cfg.aut.kind
        return kind, (f"scenario {cfg.name!r} ({aut} AUT, {cfg.geometry.dims}D, {cfg.geometry.n_uavs} UAVs): "
                      f"valid {' and '.join(checked)}")
    if kind == "policy":
        # lazy: policies.config (pydantic models, ~15 ms): `depoint baseline` imports config_cli, not it
        from .policies import load_policy_config

        pol = load_policy_config(path)
        return kind, (f"policy {pol.name!r} ({pol.structure}, estimator {pol.estimator.kind}, hidden "
                      f"{pol.td3.hidden}): valid")
    if kind == "setting":
        st = load_setting(str(path.resolve()))  # a path (with a "/"): never taken for a shipped name
        return kind, f"setting {st.name!r} ({len(st.overrides)} scenario fields): valid on the default scenario"
    if kind == "sweep":
        sw = load_sweep(path)
        n = len(sw.space.policy) + len(sw.space.scenario)
        return kind, (f"sweep {sw.name!r} ({n} searched fields, {sw.trials} trials, base setting "
                      f"{getattr(sw, 'setting', None) or 'none'}): valid, every searched field checked "
                      f"against the schemas")
    raise ConfigError(f"--kind {kind!r}: allowed {', '.join(KINDS)}")


def _config_file(text: str) -> str:
    """A path, or a shipped name of any kind (``parabolic_1d``, ``centralized``, ``network``)."""
    if Path(text).expanduser().is_file():
        return text
    for kind in KINDS:
        if shipped_path(kind, Path(text).name) is not None:
            try:
                return str(resolve(text, kind))
            except UserInputError:
                continue
    raise argparse.ArgumentTypeError(f"file {text!r} does not exist (give a path, or the name of a shipped "
                                     f"scenario, policy, setting or sweep)")


def cmd_config_validate(args) -> int:
    kind, summary = validate_file(args.file, args.kind, args.setting)
    print(f"ok: {args.file}: {summary}")
    return 0


# ------------------------------------------------------------------------------------------ parser
def add_config_parser(sub, override_type, n_uavs_type) -> None:
    """``depoint config show|validate`` (``override_type`` parses KEY=VALUE, as train's --set does)."""
    c = sub.add_parser("config", help="show the resolved configuration with each field's source, or validate a YAML")
    csub = c.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    s = csub.add_parser("show", help="the fully resolved scenario and policy, each field with its source "
                                     "(default, yaml, setting, override)")
    s.add_argument("--env", type=arg_type("scenario"), default=None,
                   help="scenario YAML or shipped name (default parabolic_1d)")
    s.add_argument("--policy", type=arg_type("policy"), default=None,
                   help="policy YAML or shipped name (default centralized)")
    add_setting_option(s)
    s.add_argument("--n-uavs", type=n_uavs_type, default=None, help="override geometry.n_uavs")
    s.add_argument("--set", type=override_type, action="append", default=[], metavar="KEY=VALUE",
                   help="override a policy field, dotted (as train --set)")
    s.add_argument("--env-set", type=override_type, action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, dotted (as train --env-set)")
    s.add_argument("--json", action="store_true", help="machine-readable: {field: {value, source}}")
    s.add_argument("--describe", action="store_true", help="add each field's description (unit, range)")
    s.set_defaults(func=cmd_config_show)

    v = csub.add_parser("validate", help="check a scenario, policy, setting or sweep YAML without running anything "
                                         "(exit 2 on bad input)")
    v.add_argument("file", type=_config_file, help="the YAML (or a shipped name)")
    v.add_argument("--kind", choices=KINDS, default=None, help="what the file is (default: from its content)")
    v.add_argument("--setting", type=setting_arg, default=None, metavar="NAME",
                   help="scenario files: also check them in this setting (default: project)")
    v.set_defaults(func=cmd_config_validate)

