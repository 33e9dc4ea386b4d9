"""What a checkpoint manifest records beyond its files' hashes, so a swapped or foreign file is caught.

A list of hashes alone proves nothing against whoever can write the folder: they rehash it.  The manifest
(``checkpoints.py``) therefore also records

* ``config_sha256``: the hash of the run's configuration (scenario, policy, seed of ``<run>/config.json``):
  a checkpoint copied in from another run, or a config.json edited after training, no longer matches;
* ``policy_tensors``: name -> [dtype, shape] of the safe policy export's tensors (the safetensors header):
  weights of another network swapped in under a rehashed manifest are caught before they are loaded;
* ``hmac``: an HMAC-SHA256 of the manifest keyed by a secret in the user's config directory
  (``$XDG_CONFIG_HOME/rllib-depoint/checkpoint.key``, default ``~/.config``; created 0600 on the first
  save).  Only a process holding the key can sign, so a signed manifest is one this user's depoint wrote.

Why the HMAC, when loading a policy never unpickles anyway (``run_folder.load_checkpoint_policy``)?
Because one command still must unpickle: ``train --resume`` restores RLlib's full algorithm state (replay
buffer, optimizers), which is pickle.  It resumes a checkpoint signed with the local key without asking and
anything else (a run folder from another machine or user, one written before the signature existed, a
rehashed one) only with ``--trust-pickle``.  The key never leaves the machine; a missing or unreadable
config directory only means "unsigned" (resume then needs the flag), never a failure.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import struct
from pathlib import Path

KEY_NAME = "checkpoint.key"
#: the safetensors header is JSON of at most this size (a bigger one is not a file the project wrote)
_MAX_HEADER = 16 * 2**20


def config_dir() -> Path:
    return Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config") / "rllib-depoint"


def _key(create: bool) -> bytes | None:
    """The user's signing key (32 random bytes); created atomically on first use where ``create``."""
    path = config_dir() / KEY_NAME
    try:
        return path.read_bytes() or None
    except FileNotFoundError:
        if not create:
            return None
    except OSError:
        return None
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = path.with_name(f".{KEY_NAME}.{os.getpid()}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(os.urandom(32))
        try:
            os.link(tmp, path)  # fails if another process made the key first: then use theirs
        except FileExistsError:
            pass
        finally:
            tmp.unlink()
        return path.read_bytes() or None
    except OSError:
        return None


def _canonical(data: dict) -> bytes:
    return json.dumps(data, sort_keys=True, separators=(",", ":")).encode()


def sign(manifest: dict) -> dict:
    """``manifest`` with its ``hmac`` (none where no key can be made)."""
    body = {k: v for k, v in manifest.items() if k != "hmac"}
    key = _key(create=True)
    if key is not None:
        body["hmac"] = hmac.new(key, _canonical(body), hashlib.sha256).hexdigest()
    return body


def signed_here(manifest: dict) -> bool:
    """Whether ``manifest`` carries a valid HMAC made with this user's key."""
    tag, key = manifest.get("hmac"), _key(create=False)
    if not isinstance(tag, str) or key is None:
        return False
    body = {k: v for k, v in manifest.items() if k != "hmac"}
    return hmac.compare_digest(tag, hmac.new(key, _canonical(body), hashlib.sha256).hexdigest())


def run_config_hash(config_json: Path) -> str | None:
    """sha256 of the run's scenario, policy and seed (what determines the checkpoint's networks and data;
    not ``steps``, which ``--resume`` may raise); None where the file is missing or unreadable (the run
    config's own reader reports that)."""
    try:
        saved = json.loads(Path(config_json).read_text())
        return hashlib.sha256(_canonical({k: saved[k] for k in ("scenario", "policy", "seed")})).hexdigest()
    except (OSError, ValueError, KeyError, TypeError):
        return None


def safetensors_header(path: Path) -> dict[str, list] | None:
    """name -> [dtype, shape] from a safetensors file's header (read without loading a tensor); None where
    the file is missing or its header is not safetensors."""
    try:
        with Path(path).open("rb") as fh:
            (size,) = struct.unpack("<Q", fh.read(8))
            if size > _MAX_HEADER:
                return None
            header = json.loads(fh.read(size))
        return {name: [str(t["dtype"]), [int(n) for n in t["shape"]]]
                for name, t in sorted(header.items()) if name != "__metadata__"}
    except (OSError, ValueError, KeyError, TypeError, AttributeError, struct.error):
        return None
