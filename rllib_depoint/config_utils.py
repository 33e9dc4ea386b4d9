"""Shared helpers for typed YAML configs: strict pydantic models and readable validation errors."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Annotated, Any, TypeVar, get_args

import yaml
from pydantic import AllowInfNan, BaseModel, ConfigDict, ValidationError

from .errors import ConfigError, UserInputError

M = TypeVar("M", bound=BaseModel)

#: The one constraint type of every float field of the scenario, policy, setting and sweep schemas: a
#: finite float (``.inf``, ``-.inf`` and ``.nan`` in a YAML, ``nan`` from ``--env-set``, are refused by the
#: field itself, whatever the model's config), ranged by the field's ``Field(ge=/gt=, le=/lt=)``
#: (tests/test_reliability_r2_config.py checks that every float field has both bounds).
Finite = Annotated[float, AllowInfNan(False)]

#: libyaml's parser where PyYAML has it (the same safe constructor, ~10x faster than the pure-Python one)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
#: parsed YAML texts, keyed by the text itself (a file rewritten in place is parsed again); a sweep's corner
#: check loads the same policy YAML hundreds of times (tune/corners.py)
_PARSED: dict[str, Any] = {}
_PARSED_MAX = 256


class StrictModel(BaseModel):
    """Base of every config section: unknown fields are errors (a typo must not be silently ignored), and
    no float field accepts an infinity or NaN (``.inf`` in a YAML would otherwise pass the schema and fail
    much later, in the physics or in a JSON round-trip)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


def _format_errors(exc: ValidationError, source: str, model: type[BaseModel] | None) -> str:
    lines = [f"invalid configuration in {source}:"]
    for err in exc.errors():
        loc = _without_union_tags(model, tuple(err["loc"])) if model is not None else tuple(err["loc"])
        err = {**err, "loc": loc}
        where = ".".join(str(p) for p in loc) or "(top level)"
        got = err.get("input")
        got_txt = "" if isinstance(got, dict) else f" (got {got!r})"
        hint = ""
        if err["type"] == "extra_forbidden" and model is not None:
            allowed = _fields_at(model, err["loc"][:-1])
            if allowed:  # an unknown key: say which keys that section does accept
                hint = f"; allowed fields: {', '.join(allowed)}"
        msg = err["msg"]
        if err["type"] == "value_error":
            # a model validator's message already names its fields and the allowed range
            msg = msg.removeprefix("Value error, ")
            if not err["loc"]:
                lines.append(f"  {msg}")
                continue
        lines.append(f"  {where}: {msg}{got_txt}{hint}")
    return "\n".join(lines)


def _models_in(tp: Any) -> list[type[BaseModel]]:
    """The pydantic models an annotation can hold (through Optional/Union/Annotated/list/tuple/dict)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [tp]
    return [m for arg in get_args(tp) for m in _models_in(arg)]


def _without_union_tags(model: type[BaseModel], loc: tuple) -> tuple:
    """An error location without the tags pydantic inserts for tagged unions (``aut.parabolic.diameter_m``
    -> ``aut.diameter_m``): the user's YAML has no such level."""
    out: list = []
    current = [model]
    for part in loc:
        if isinstance(part, int):
            out.append(part)
            continue
        nxt = [m for c in current if part in c.model_fields for m in _models_in(c.model_fields[part].annotation)]
        if nxt or any(part in c.model_fields for c in current):
            out.append(part)
            current = nxt
            continue
        tagged = [m for m in current if any(f.default == part for f in m.model_fields.values())]
        if tagged and len(current) > 1:
            current = tagged  # a union member's tag: skip it
            continue
        out.append(part)
        current = []
    return tuple(out)


def _fields_at(model: type[BaseModel], loc: tuple) -> list[str] | None:
    """Field names of the (sub)model at an error location; None where it cannot be resolved."""
    current = [model]
    for part in loc:
        if isinstance(part, int):  # list or tuple index: same model(s)
            continue
        nxt = []
        for m in current:
            if part in m.model_fields:
                nxt.extend(_models_in(m.model_fields[part].annotation))
        if not nxt:  # a tagged-union step: the member whose discriminator default is the tag
            nxt = [m for m in current if any(f.default == part for f in m.model_fields.values())]
        if not nxt:
            return None
        current = nxt
    return sorted(current[0].model_fields) if len(current) == 1 else None


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping a config YAML holds -- the one reader of every scenario, policy, setting and sweep file.
    ``ConfigError`` (exit 2) naming the file for a missing or unreadable file, bytes that are not UTF-8
    (with the byte offset and line of the first bad byte: a file saved as Latin-1 or UTF-16 would otherwise
    end in a ``UnicodeDecodeError`` traceback), YAML syntax errors and a document that is not a mapping."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"config file {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")  # strict UTF-8 (a leading byte-order mark is dropped), whatever the locale
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            f"config file {str(path)!r} is not UTF-8 text: byte {exc.start} (line {line}) is "
            f"0x{raw[exc.start]:02x}, {exc.reason}; save the file as UTF-8 (allowed: UTF-8 text, as the "
            f"shipped YAMLs are)") from None
    if text in _PARSED:
        return copy.deepcopy(_PARSED[text])  # callers may change what they get
    try:
        data = yaml.load(text, Loader=_YAML_LOADER)
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {str(path)!r} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(path)!r} must hold a mapping of fields, got {type(data).__name__}")
    if len(_PARSED) >= _PARSED_MAX:
        _PARSED.clear()
    _PARSED[text] = copy.deepcopy(data)
    return data


def deep_update(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_update(out[key], value)
        else:
            out[key] = value
    return out


def source_data(source: Any, model: type[BaseModel]) -> tuple[dict[str, Any], str]:
    """(raw data, where it came from) for a YAML path, a dict or an already-validated config."""
    if isinstance(source, model):
        return source.model_dump(), "config object"
    if isinstance(source, dict):
        return dict(source), "config dict"
    return read_yaml(source), str(source)


def apply_dotted_overrides(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Apply ``{"td3.warmup_steps": 500, "noise": {...}}``-style overrides onto raw config data."""
    for key, value in overrides.items():
        section: dict[str, Any] = {}
        cursor = section
        parts = key.split(".")
        for p in parts[:-1]:
            cursor = cursor.setdefault(p, {})
        cursor[parts[-1]] = value
        data = deep_update(data, section)
    return data


def validated_as_written(model: type[M], data: dict[str, Any], where: str, layers: dict[str, dict[str, Any]],
                         written: bool = True) -> None:
    """Check a YAML (or dict) as written before any setting or override is applied over it, and that no
    dotted override reaches into a section the data switches off (``uav: null``).  Without this a setting
    silently replaces an invalid value (``estimator.refine: maybe`` under the project's
    ``estimator.refine: true``), and ``--env-set uav.max_speed_m_s=3`` on a scenario without real UAVs
    creates a whole default ``uav`` section.  ``layers``: ``{label: dotted overrides}``, in order;
    ``written=False`` for data that is an already-validated config.  ``ConfigError`` names the field and
    what is allowed."""
    if written and any(layers.values()):
        validate(model, data, f"{where} (as written, before {' and '.join(k for k, v in layers.items() if v)})")
    for label, overrides in layers.items():
        for key in overrides:
            off = _switched_off_prefix(model, data, key)
            if off is not None:
                raise ConfigError(
                    f"invalid configuration in {where}:\n  {key} ({label}): the {off} section is off in "
                    f"{where} ({off}: null), so setting one of its fields would switch it on with defaults "
                    f"for every other field; allowed: write the {off} section in the YAML, or give it whole "
                    f"({label} '{off}={{\"field\": value, ...}}')")


def _switched_off_prefix(model: type[BaseModel], data: Any, dotted: str) -> str | None:
    """The dotted section of ``dotted`` (``uav`` of ``uav.max_speed_m_s``) that ``data`` sets to null, or
    leaves out where the model's default is null; None where every section on the way exists."""
    parts = dotted.split(".")
    models: list[type[BaseModel]] = [model]
    cursor: Any = data
    for i, part in enumerate(parts[:-1]):
        infos = [m.model_fields[part] for m in models if part in m.model_fields]
        if not infos:
            return None  # not a field: the schema names it
        given = isinstance(cursor, dict) and part in cursor
        value = cursor.get(part) if isinstance(cursor, dict) else None
        if (given and value is None) or (not given and all(f.default is None and f.default_factory is None
                                                           for f in infos)):
            return ".".join(parts[: i + 1])
        cursor = value if isinstance(value, dict) else {}
        models = [m for f in infos for m in _models_in(f.annotation)]
    return None


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted leaves of nested mappings: ``{"td3": {"tau": 0.005}}`` -> ``{"td3.tau": 0.005}`` (lists,
    tuples and ``None`` are leaves; dotted keys in ``data`` stay dotted)."""
    if not isinstance(data, dict) or (prefix and not data):
        return {prefix: data}
    out: dict[str, Any] = {}
    for key, value in data.items():
        out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def field_descriptions(model: type[BaseModel], prefix: str = "") -> dict[str, str]:
    """Dotted field name -> its ``Field(description=...)``, through nested models (a union's members are
    merged: the first description of a name wins)."""
    out: dict[str, str] = {}
    for name, info in model.model_fields.items():
        key = f"{prefix}.{name}" if prefix else name
        subs = _models_in(info.annotation)
        if subs:
            for sub in subs:
                for k, v in field_descriptions(sub, key).items():
                    out.setdefault(k, v)
        else:
            out[key] = info.description or ""
    return out


def resolve_with_sources(model: type[M], layers: list[tuple[str, dict[str, Any]]], where: str
                         ) -> tuple[M, dict[str, tuple[Any, str]]]:
    """Validate the deep merge of ``layers`` (``[(source label, raw or dotted data), ...]``, lowest
    first) and say where each resolved field came from: ``{dotted field: (value, source)}``, the source
    being the last layer that set the field, ``default`` where none did, or ``derived`` where a validator
    changed the value a layer gave."""
    data: dict[str, Any] = {}
    given: dict[str, tuple[Any, str]] = {}
    for label, layer in layers:
        data = apply_dotted_overrides(data, layer)
        for key, value in flatten(layer).items():
            # a layer that sets a section replaces what lower layers said inside it only key by key
            given[key] = (value, label)
    cfg = validate(model, data, where)
    out: dict[str, tuple[Any, str]] = {}
    for key, value in flatten(cfg.model_dump(mode="json")).items():
        if key in given:
            said, label = given[key]
            same = said == value or (isinstance(said, (list, tuple)) and list(said) == value)
            out[key] = (value, label if same or _loosely_equal(said, value) else "derived")
        else:
            out[key] = (value, "default")
    return cfg, out


def _loosely_equal(a: Any, b: Any) -> bool:
    """YAML values against their validated form (``1`` vs ``1.0``, a relative pattern path made absolute)."""
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return isinstance(a, str) and isinstance(b, str) and Path(b).name == Path(a).name


def validate(model: type[M], data: dict[str, Any], source: str) -> M:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(exc, source, model)) from None


def read_format_json(path: Path, fmt: str, version: int, what: str, hint: str = "") -> dict[str, Any]:
    """A JSON file of this project's formats (an exported policy, a recorded session's sidecar): an object
    whose ``format`` is ``fmt`` and ``format_version`` is ``version``; ``UserInputError`` naming the file
    and the field otherwise (``what``: what the file is, for the message; ``hint``: what to do about an
    unsupported version)."""
    try:
        meta = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise UserInputError(f"{path}: unreadable {what} ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise UserInputError(f"{path}: not a {what} (format {found!r}, expected {fmt!r})")
    if meta.get("format_version") != version:
        raise UserInputError(f"{path}: format_version {meta.get('format_version')!r} is not supported by this "
                             f"version of depoint (supported: {version}){hint}")
    return meta

