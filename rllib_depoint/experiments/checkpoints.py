"""Crash-safe checkpoints of a training run, each with a manifest of hashes.

Layout inside ``<run>/checkpoints/``::

    ckpt-000012/                    one ``Algorithm.save_to_path`` plus depoint_manifest.json
    latest -> ckpt-000012           a symlink: the one pointer to the current checkpoint

Saving writes ``ckpt-N.partial``, hashes and fsyncs every file, renames it to ``ckpt-N``, then points
``latest`` at it with a single ``rename`` of a new symlink over the old one (atomic on POSIX), and only
then deletes older checkpoints.  Whatever point a crash interrupts, ``find_checkpoint`` finds a complete
checkpoint: the one ``latest`` names if it is intact, otherwise the newest ``ckpt-N`` whose manifest
verifies.  The manifest is also what loading trusts: a file the manifest does not list, one whose hash
differs, a checkpoint of another run configuration or policy tensors of another shape are refused
(manifest_checks.py).  Hashes do not stop whoever can rewrite the folder, so nothing but ``train --resume``
ever unpickles a checkpoint: policies load from the safe export in ``<checkpoint>/policy`` (safetensors +
JSON), and ``--resume`` unpickles only a manifest signed with this user's key, or with ``--trust-pickle``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import UserInputError
from ..outputs import sha256_file
from . import manifest_checks

MANIFEST = "depoint_manifest.json"
#: the safe policy export every checkpoint holds (policies/export.py), relative to the checkpoint
POLICY_WEIGHTS = "policy/policy.safetensors"
LATEST = "latest"
#: 2: with the run's config hash, the policy export's tensor header and an HMAC (manifest_checks.py);
#: format 1 manifests (hashes only) still verify, without those checks
FORMAT = 2
_NAME = re.compile(r"^ckpt-(\d{6,})$")
#: test hook: ``DEPOINT_FAULT_AT=<point>`` kills the process with SIGKILL at that point of ``save``
FAULT_ENV = "DEPOINT_FAULT_AT"
FAULT_POINTS = ("written", "manifest", "renamed", "linked", "pruned")


class CheckpointError(UserInputError):
    """A checkpoint is missing, truncated, modified or not one the project wrote."""


@dataclass(frozen=True)
class Checkpoint:
    path: Path
    iteration: int
    env_steps: int
    #: the manifest carries a valid HMAC of this user's key: written by this user's depoint
    signed: bool = False


def _fault(point: str) -> None:
    if os.environ.get(FAULT_ENV) == point:
        os.kill(os.getpid(), signal.SIGKILL)


#: the same hook for other places: train.py's loop calls ``fault("metrics-<iteration>")`` after an
#: iteration's metrics are written and logged, before its checkpoint (tests/test_faults.py)
fault = _fault




def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() or p.is_symlink())


def _fsync_tree(folder: Path) -> None:
    for p in _files(folder):
        with p.open("rb") as fh:
            os.fsync(fh.fileno())
    for d in sorted({p.parent for p in _files(folder)} | {folder}):
        _fsync_dir(d)


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_manifest(folder: Path, iteration: int, env_steps: int, config_json: Path) -> None:
    files = {str(p.relative_to(folder)): sha256_file(p) for p in _files(folder) if p != folder / MANIFEST}
    data = {"format": FORMAT, "iteration": int(iteration), "env_steps": int(env_steps), "files": files,
            "config_sha256": manifest_checks.run_config_hash(config_json),
            "policy_tensors": manifest_checks.safetensors_header(folder / POLICY_WEIGHTS)}
    tmp = folder / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest_checks.sign(data), indent=1))
    os.replace(tmp, folder / MANIFEST)


def reseal(path: Path) -> Checkpoint:
    """Write the manifest of a verified checkpoint again after files were added to it on purpose
    (``depoint export-policy --trust-pickle`` adds its safe export); returns it verified."""
    old = verify(path, allow_extra=True)
    _write_manifest(old.path, old.iteration, old.env_steps, old.path.parent.parent / "config.json")
    _fsync_tree(old.path)
    return verify(old.path)


def save(root: Path, iteration: int, env_steps: int, write: Callable[[Path], None]) -> Checkpoint:
    """Write a new checkpoint with ``write(folder)`` and make it ``latest`` (see module docstring)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"ckpt-{iteration:06d}"
    try:  # this iteration is saved already (e.g. a stop right after a periodic save): the same state
        verify(final)
    except CheckpointError:
        shutil.rmtree(final, ignore_errors=True)
        partial = root / f"{final.name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        write(partial)
        _fault("written")
        _write_manifest(partial, iteration, env_steps, root.parent / "config.json")
        _fsync_tree(partial)
        _fault("manifest")
        partial.rename(final)
        _fsync_dir(root)
        _fault("renamed")
    link = root / f"{LATEST}.tmp"
    if link.is_symlink() or link.exists():
        shutil.rmtree(link) if link.is_dir() and not link.is_symlink() else link.unlink()
    current = root / LATEST
    if current.is_dir() and not current.is_symlink():  # the pre-manifest layout: a folder, not a pointer
        current.rename(root / "latest.old")
    link.symlink_to(final.name)
    os.replace(link, root / LATEST)
    _fsync_dir(root)
    _fault("linked")
    for old in root.iterdir():  # older checkpoints, interrupted saves, the pre-manifest layout
        if old.name in (LATEST, final.name):
            continue
        if _NAME.match(old.name) or old.name.endswith(".partial") or old.name in ("latest.old", "latest.tmp"):
            shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink()
        elif old.name == "latest.json":
            old.unlink()
    _fault("pruned")
    return Checkpoint(final, int(iteration), int(env_steps))


def verify(path: Path, allow_extra: bool = False) -> Checkpoint:
    """The checkpoint at ``path`` if its manifest lists exactly its files with matching hashes, and (format
    2) was written for the run it sits in (config hash) with the policy tensors it records.

    ``allow_extra``: files the manifest does not list are tolerated (only ``reseal`` uses it)."""
    path = Path(path)
    manifest = path / MANIFEST
    if not path.is_dir():
        raise CheckpointError(f"{str(path)!r} is not a checkpoint folder")
    if not manifest.is_file():
        raise CheckpointError(f"{str(path)!r} has no {MANIFEST}: it was not written by this version of depoint "
                              f"(or its save was interrupted); refusing to unpickle it")
    try:
        data = json.loads(manifest.read_text())
        listed = dict(data["files"])
        iteration, env_steps = int(data["iteration"]), int(data["env_steps"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{manifest}: unreadable manifest ({exc})") from None
    present = {str(p.relative_to(path)) for p in _files(path)} - {MANIFEST}
    extra = sorted(present - set(listed))
    if extra and not allow_extra:
        raise CheckpointError(f"{str(path)!r}: files not in its manifest: {extra[:5]}; refusing to load it")
    missing = sorted(set(listed) - present)
    if missing:
        raise CheckpointError(f"{str(path)!r} is truncated: {len(missing)} file(s) missing, e.g. {missing[0]}")
    for rel, digest in listed.items():
        if sha256_file(path / rel) != digest:
            raise CheckpointError(f"{str(path / rel)!r} differs from the checkpoint's manifest (modified or "
                                  f"truncated); refusing to load it")
    _check_recorded(path, data)
    return Checkpoint(path, iteration, env_steps, signed=manifest_checks.signed_here(data))


def _check_recorded(path: Path, data: dict) -> None:
    """The format-2 fields: the run's config hash and the policy export's tensor header."""
    recorded = data.get("config_sha256")
    if recorded is not None:
        current = manifest_checks.run_config_hash(path.parent.parent / "config.json")
        if current is not None and current != recorded:
            raise CheckpointError(f"{str(path)!r} was written for another run configuration than "
                                  f"{str(path.parent.parent / 'config.json')!r} (config_sha256 differs): a checkpoint "
                                  f"copied from another run, or an edited config.json; refusing to load it")
    tensors = data.get("policy_tensors")
    if tensors is not None and manifest_checks.safetensors_header(path / POLICY_WEIGHTS) != tensors:
        raise CheckpointError(f"{str(path / POLICY_WEIGHTS)!r}: its tensors' names, dtypes or shapes differ from "
                              f"the checkpoint's manifest (policy_tensors); refusing to load it")


def find_checkpoint(root: Path) -> Checkpoint | None:
    """The current checkpoint under ``root``, recovering from an interrupted save; None if there is none.

    Raises ``CheckpointError`` if checkpoints exist but none of them verifies.
    """
    root = Path(root)
    if not root.is_dir():
        return None
    latest = root / LATEST
    errors = []
    if latest.is_symlink() or latest.is_dir():
        try:
            return verify(latest.resolve())
        except CheckpointError as exc:
            errors.append(str(exc))
    candidates = sorted((p for p in root.iterdir() if _NAME.match(p.name) and p.is_dir()),
                        key=lambda p: int(_NAME.match(p.name).group(1)), reverse=True)
    for cand in candidates:
        try:
            return verify(cand)
        except CheckpointError as exc:
            errors.append(str(exc))
    if errors:
        raise CheckpointError(f"no intact checkpoint in {str(root)!r}: " + "; ".join(errors[:3]))
    return None
