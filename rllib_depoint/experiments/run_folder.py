"""The run folder: its file names, how its files are read and written, and how a run's policy is loaded.

A run folder (written by ``depoint train``, ``depoint sweep --export``) holds::

    config.json              the resolved scenario and policy, the setting, seed and steps (what --resume,
                             evaluate and register read)
    metrics.csv              one row per Algorithm.train() iteration
    checkpoints/             hash-manifested checkpoints (checkpoints.py), each with a safe policy export
    residual_gate.json       the actor gate chosen on validation episodes for one checkpoint (residual_gate.py)

Everything that reads a run (evaluate, gate, export, register, measure) comes here, so no command has to
import another command's module to find a run's config, checkpoint or gated policy.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..errors import UserInputError
from .checkpoints import find_checkpoint, verify

CONFIG_FILE = "config.json"
GATE_FILE = "residual_gate.json"
#: the policy's measurement: ``gru`` its GRU, ``kalman`` the Kalman tracker's estimate the GRU refines (the
#: GRU's correction scaled by 0: ``InferencePolicy.estimate_scale``; the same as the Kalman filter on the
#: policy's matches, which is how it is scored)
MEASUREMENTS = ("kalman", "gru")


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
    ``setting``, ``seed`` and ``steps`` (what ``read_run_config`` requires)."""
    missing = [k for k in ("scenario", "policy", "setting", "seed", "steps") if k not in config]
    if missing:
        raise ValueError(f"a run's config.json needs {', '.join(missing)}")
    return write_json_atomic(Path(folder) / CONFIG_FILE, config)


def read_run_config(path: Path) -> dict:
    try:
        saved = json.loads(path.read_text())
        for key in ("scenario", "policy", "seed", "steps"):
            saved[key]  # noqa: B018 - presence check
    except (OSError, ValueError) as exc:
        raise UserInputError(f"{path}: not a readable run config ({exc}); the run folder is damaged") from None
    except (KeyError, TypeError) as exc:
        raise UserInputError(f"{path}: not a depoint run config (missing {exc}); the run folder is damaged or "
                             f"foreign") from None
    return saved


def resolve_run(source: str | Path) -> tuple[Path, Path]:
    """(verified checkpoint folder, run folder) from a run folder or a checkpoint inside one.

    Raises ``UserInputError`` for a missing, truncated, modified or foreign checkpoint or run config
    (before anything is unpickled: see checkpoints.py).
    """
    source = Path(source)
    if not source.exists():
        raise UserInputError(f"{str(source)!r} does not exist: pass a run folder (runs/<name>) or a checkpoint")
    if (source / CONFIG_FILE).is_file():
        found = find_checkpoint(source / "checkpoints")
        if found is None:
            raise UserInputError(f"{str(source)!r} holds no checkpoint yet (its training has not saved one)")
        return found.path, source
    for parent in source.parents:
        if (parent / CONFIG_FILE).is_file():
            return verify(source).path, parent
    raise UserInputError(f"{str(source)!r} is neither a run folder (with config.json and checkpoints/) nor a "
                         f"checkpoint inside one (no config.json above it)")


def check_not_folder(path: Path) -> None:
    """A gate file that is a folder (or another non-file) would be read as "no gate" and the ungated actor
    evaluated: refused instead."""
    if path.exists() and not path.is_file():
        raise UserInputError(f"{path} is not a file (a folder?): the run's residual gate cannot be read or "
                             f"written; move it aside and choose the gate again with depoint gate {path.parent}")


def gate_chosen_for(run: Path, checkpoint: Path) -> bool:
    """Whether ``<run>/residual_gate.json`` was chosen for ``checkpoint`` (a resumed run that trained on
    has a newer checkpoint, so it is chosen again)."""
    try:
        return json.loads((Path(run) / GATE_FILE).read_text()).get("checkpoint") == Path(checkpoint).name
    except (OSError, ValueError, AttributeError):
        return False


def read_gate(run: Path, checkpoint: Path, start: str = "random") -> float:
    """The residual scale chosen for ``checkpoint`` of ``run`` and the ``start`` protocol (1.0: none chosen,
    or for another checkpoint; a gate file from before the per-start gates holds one scale for both)."""
    return read_gate_choice(run, checkpoint, start)[0]


def read_gate_choice(run: Path, checkpoint: Path, start: str = "random") -> tuple[float, float]:
    """(residual scale, estimate scale) chosen for ``checkpoint`` and ``start``: the estimate scale is 0 where
    the gate kept the Kalman tracker's estimate as the measurement, 1 for the GRU (and for files from before
    the measurement gate); (1, 1) where none was chosen or it was chosen for another checkpoint."""
    path = Path(run) / GATE_FILE
    check_not_folder(path)
    if not path.is_file():
        return 1.0, 1.0
    try:
        record = json.loads(path.read_text())
        ckpt = record["checkpoint"]
        chosen = record.get("by_start", {}).get(start, record)
        scale, measurement = chosen["scale"], chosen.get("measurement", "gru")
        if measurement not in MEASUREMENTS:
            raise ValueError(f"measurement {measurement!r}: allowed {', '.join(MEASUREMENTS)}")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UserInputError(f"{path}: unreadable residual gate ({exc}); delete it and choose it again with "
                             f"depoint gate {run}") from None
    # lazy: pulls torch and RLlib; the CLI imports this module and its parser must build fast
    from ..policies.inference import checked_residual_scale  # torch: lazy, so the CLI's parser builds fast

    scale = checked_residual_scale(scale, path, "scale")
    if ckpt != Path(checkpoint).name:
        return 1.0, 1.0
    return scale, 0.0 if measurement == "kalman" else 1.0


def load_checkpoint_policy(checkpoint: Path):
    """The checkpoint's safe export (safetensors + JSON, ``<checkpoint>/policy``): the only way a run's
    policy is loaded.  The RLlib checkpoint beside it is a pickle, which runs whatever code the file holds,
    and its hash manifest does not stop whoever can rewrite the folder, so it is never opened here; a
    checkpoint without the export is refused with the command that writes it, for a checkpoint one trusts."""
    # lazy: pulls torch, as above
    from ..policies.export import is_policy_folder, load_policy  # torch: lazy, as above

    checkpoint = Path(checkpoint)
    if not is_policy_folder(checkpoint / "policy"):
        run = checkpoint.parent.parent
        raise UserInputError(
            f"{str(checkpoint)!r} has no safe policy export (policy/policy.json + policy/policy.safetensors); "
            f"depoint loads policies only from that and never unpickles a checkpoint to get one. If you trust "
            f"where this checkpoint comes from (you trained it), write the export once with: depoint "
            f"export-policy {run} --trust-pickle")
    return load_policy(checkpoint / "policy")


def load_run_policy(checkpoint: Path, run: Path, start: str = "random"):
    """A run's policy as it measures: the checkpoint's actor with the run's residual gate for ``start``."""
    policy = load_checkpoint_policy(checkpoint)
    policy.residual_scale, policy.estimate_scale = read_gate_choice(run, checkpoint, start)
    return policy
