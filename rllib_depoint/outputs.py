"""Output folders the project writes, and the rule that keeps it from deleting anything else.

Every folder a command creates (``baseline --out``, ``evaluate --out``, ``demo --out``, a training run)
gets a marker file, ``.depoint-output.json``, listing the kind of output and every file the project wrote
into it.  The rule, for a folder that already exists:

* empty: used as if it were new;
* not a folder (a regular file in the way): an error before anything runs;
* not writable (permission bits, a process without CAP_DAC_OVERRIDE, a read-only file system, a full
  disk: ``check_writable`` writes and removes a probe file): an error before anything runs;
* holds files but no marker (someone else's folder, the current directory, a mistyped path): refused;
* holds an earlier output of the project: refused unless ``--overwrite``, and then only the files the
  marker lists are replaced or removed; anything else in the folder is left where it is.

New output is written into a temporary sibling folder and moved into place only when the command
succeeded, so a failure leaves nothing half-written.  Folders are created with the user's umask.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Iterator

from .errors import UserInputError

MARKER = ".depoint-output.json"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _apply_umask(path: Path) -> None:
    # mkdtemp makes 0700 folders; outputs get the mode a plain mkdir would give them
    path.chmod(0o777 & ~_umask())


def _read_marker(folder: Path) -> dict | None:
    marker = folder / MARKER
    if not marker.is_file():
        return None
    try:
        data = json.loads(marker.read_text())
        files = data["files"]
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise ValueError("files must be a list of paths")
        if not isinstance(data.get("sha256", {}), dict):
            raise ValueError("sha256 must map paths to hashes")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UserInputError(f"{folder / MARKER}: unreadable output marker ({exc}); move the folder aside or "
                             f"choose another --out") from None
    return data


def _inside(folder: Path, rel: str) -> bool:
    """``rel`` names a regular file inside ``folder``: relative, no ``..``, no symlink on the way out."""
    p = Path(rel)
    if not rel or p.is_absolute() or ".." in p.parts or rel != p.as_posix():
        return False
    path = folder / p
    try:
        path.resolve(strict=True).relative_to(folder.resolve(strict=True))
    except (OSError, ValueError):  # missing, a loop, or resolving outside the folder
        return False
    return path.is_file() and not path.is_symlink()


def _own_files(folder: Path) -> list[str] | None:
    """Files of ``folder`` the command wrote, by its marker (relative paths), or None where it has no marker.

    An entry counts only where it is a relative path to a regular file inside the folder (no ``..``, no
    absolute path, no symlink leading out) whose sha256 is the one the marker recorded when it was written:
    a marker edited to list ``../victim.txt``, a file the user changed since, and a marker from before the
    hashes are ignored with a warning, never deleted."""
    data = _read_marker(folder)
    if data is None:
        return None
    hashes, own, ignored = data.get("sha256", {}), [], []
    for rel in data["files"]:
        ok = _inside(folder, rel) and isinstance(hashes.get(rel), str) and sha256_file(folder / rel) == hashes[rel]
        (own if ok else ignored).append(rel)
    if ignored:
        warnings.warn(f"{folder / MARKER}: {len(ignored)} listed file(s) ignored and kept (outside the folder, "
                      f"changed since depoint wrote them, or without a recorded hash): {ignored[:5]}", stacklevel=3)
    return own


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() or p.is_symlink())


def write_marker(folder: Path, kind: str, files: list[str] | None = None) -> None:
    """Record ``files`` (default: every file now in ``folder``) as the project's own."""
    files = sorted(f for f in (_listing(folder) if files is None else files) if f != MARKER)
    hashes = {f: sha256_file(folder / f) for f in files if (folder / f).is_file() and not (folder / f).is_symlink()}
    (folder / MARKER).write_text(json.dumps({"kind": kind, "files": files, "sha256": hashes}, indent=1))


#: free space below which an output folder is refused (a full disk): a run folder with a checkpoint needs more
MIN_FREE_BYTES = 32 * 2**20


def check_writable(folder: str | Path, flag: str = "--out", target: str | Path | None = None) -> None:
    """Raise ``UserInputError`` unless a file can really be written in the existing folder ``folder``.

    ``os.access`` answers for the permission bits only (and for root, which these machines run as, it
    answers yes); a probe file (created, written, synced and removed) also meets a read-only file system,
    an ACL, a process without CAP_DAC_OVERRIDE and a full disk.  Less than ``MIN_FREE_BYTES`` free counts
    as a full disk too."""
    folder = Path(folder)
    shown = f"{flag} {str(target if target is not None else folder)!r}"
    fd, probe = None, None
    try:
        fd, probe = tempfile.mkstemp(prefix=".depoint-write-test-", dir=folder)
        os.write(fd, b"\0" * 4096)
        os.fsync(fd)
    except OSError as exc:
        reason = "the disk is full" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else exc.strerror
        raise UserInputError(f"{shown}: cannot write in {str(folder)!r} ({reason}); nothing was written. "
                             f"Choose a folder you can write to") from None
    finally:
        if fd is not None:
            os.close(fd)
        if probe is not None:
            with contextlib.suppress(OSError):
                os.unlink(probe)
    free = shutil.disk_usage(folder).free
    if free < MIN_FREE_BYTES:
        raise UserInputError(f"{shown}: only {free / 2**20:.1f} MiB free on the file system of {str(folder)!r} "
                             f"(at least {MIN_FREE_BYTES // 2**20} MiB needed); nothing was written. Free some "
                             f"space or choose another folder")


def check_output_target(path: str | Path, overwrite: bool = False, flag: str = "--out") -> Path:
    """Raise ``UserInputError`` (before any work starts) if ``path`` may not receive new output."""
    final = Path(path)
    if final.exists() and not final.is_dir():
        raise UserInputError(f"{flag} {str(final)!r} is a file, not a folder: choose a folder path")
    parent = final.parent if not final.exists() else final
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise UserInputError(f"{flag} {str(final)!r}: {str(parent)!r} is a file, so the folder cannot be created")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserInputError(f"{flag} {str(final)!r}: {str(parent)!r} is not writable")
    check_writable(parent, flag, final)
    if final.is_dir() and any(final.iterdir()):
        own = _read_marker(final)
        if own is None:
            raise UserInputError(
                f"{flag} {str(final)!r} is not empty and was not written by depoint; nothing was changed. "
                f"Choose a new or empty folder (e.g. {flag} {final / 'depoint_out'})")
        if not overwrite:
            raise UserInputError(f"{flag} {str(final)!r} holds an earlier depoint output; pass --overwrite to "
                                 f"replace its files, or choose another {flag}")
    return final


@contextlib.contextmanager
def output_dir(path: str | Path, kind: str, overwrite: bool = False, flag: str = "--out") -> Iterator[Path]:
    """Yield a fresh temporary folder; on success its files replace the project's own files in ``path``.

    On failure the temporary folder is removed and ``path`` is left exactly as it was.
    """
    final = check_output_target(path, overwrite, flag)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    _apply_umask(tmp)
    try:
        yield tmp
        write_marker(tmp, kind)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if not final.exists():
        tmp.rename(final)
        return
    if not any(final.iterdir()):
        final.rmdir()
        tmp.rename(final)
        return
    # an earlier output of ours (checked above): replace our files, keep everyone else's
    old = set(_own_files(final) or [])
    new = _listing(tmp)
    real = final.resolve()
    for rel in new:  # checked before anything moves: a symlinked subfolder of ``final`` would carry the new
        # files out of it, and a folder where the command writes a file is not the command's to remove
        try:
            (final / rel).parent.resolve().relative_to(real)
            problem = "is a folder where depoint writes a file" if (final / rel).is_dir() else None
        except ValueError:
            problem = "leads outside the folder (a symlink)"
        if problem:
            shutil.rmtree(tmp, ignore_errors=True)
            raise UserInputError(f"{flag} {str(final)!r}: {rel!r} {problem}; nothing was changed")
    for rel in new:
        dest = final / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / rel, dest)
    for rel in sorted(old - set(new)):  # checked by _own_files: inside the folder, as the command wrote it
        (final / rel).unlink()
    _remove_empty_dirs(final)
    shutil.rmtree(tmp, ignore_errors=True)
    write_marker(final, kind, new)  # what this run wrote; files of others stay unlisted


def _remove_empty_dirs(root: Path) -> None:
    for d in sorted((p for p in root.rglob("*") if p.is_dir() and not p.is_symlink()), key=lambda p: -len(p.parts)):
        with contextlib.suppress(OSError):
            d.rmdir()  # only succeeds where empty


def fresh_run_folder(path: str | Path, flag: str = "--out") -> Path:
    """A training run folder must be new or empty (a run writes into it in place, for ``--resume``)."""
    final = Path(path)
    if final.is_dir() and any(final.iterdir()):
        if (final / "config.json").is_file() or (final / "checkpoints").is_dir():
            raise UserInputError(f"{flag} {str(final)!r} already holds a run; pass --resume to continue it or "
                                 f"choose another {flag}")
        raise UserInputError(f"{flag} {str(final)!r} is not empty and is not a depoint run; nothing was changed. "
                             f"Choose a new or empty folder")
    return check_output_target(final, flag=flag)


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file, read in 1 MiB blocks (checkpoint manifests, the safe policy export)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
