"""The scenario a command runs on, checked before anything starts: used by the commands (``config_cli``,
the CLI) and by ``reproduce``, which loads every row's scenario before Ray starts.  Its own module below
both, so that ``experiments/`` need not import the command line (issue 23)."""

from __future__ import annotations

from typing import Any

from ..env import load_scenario
from ..env.scenario import build_scenario


def load_checked_scenario(source: Any, setting: str | None, n_uavs: int | None = None,
                          env_set: dict[str, Any] | None = None):
    """The scenario a command runs on: the YAML, the setting, then ``n_uavs`` / ``env_set``, validated
    and its physics built (motion, patterns, pattern files): every bad input fails here, before Ray
    starts or a folder is created.  The built physics is cached, so the env reuses it."""
    cfg = load_scenario(source, setting=setting, n_uavs=n_uavs, **dict(env_set or {}))
    build_scenario(cfg)
    return cfg
