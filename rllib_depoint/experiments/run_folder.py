"""The run folder's files, written by whoever makes a run (``depoint train``, ``depoint sweep --export``).

A run folder holds ``config.json`` (the resolved scenario and policy, the setting, seed and steps: what
``--resume``, ``evaluate`` and ``register`` read), ``metrics.csv`` and ``checkpoints/``.  This module is the
public way to write its ``config.json``, so that code outside experiments/train.py (the sweep's export of
its best trial) makes the same file the same way.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

CONFIG_FILE = "config.json"


def write_json_atomic(path: Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as indented JSON to ``path`` through a temporary file and a rename, so a reader (or a
    crash) never sees half a file."""
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)
    return path


def write_run_config(folder: Path, config: dict[str, Any]) -> Path:
    """``<folder>/config.json``: ``config`` holds at least ``scenario``, ``policy`` (their ``model_dump()``),
    ``setting``, ``seed`` and ``steps`` (what ``read_run_config`` in experiments/train.py requires)."""
    missing = [k for k in ("scenario", "policy", "setting", "seed", "steps") if k not in config]
    if missing:
        raise ValueError(f"a run's config.json needs {', '.join(missing)}")
    return write_json_atomic(Path(folder) / CONFIG_FILE, config)
