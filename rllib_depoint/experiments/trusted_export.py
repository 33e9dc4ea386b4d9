"""``depoint export-policy RUN --trust-pickle``: the one explicit way to unpickle a checkpoint for its policy.

Every command loads a run's policy from the checkpoint's safe export (``<checkpoint>/policy``:
safetensors + JSON; ``run_folder.load_checkpoint_policy``).  A checkpoint without it (written before the
export existed, or whose export was removed) is refused, with this command as the way out: it opens the
RLlib checkpoint (a pickle: it runs whatever code the file holds, hence the flag, which says the user
trusts where the checkpoint comes from), writes the safe export into the checkpoint and writes its
manifest again, signed (manifest_checks.py).  From then on every command loads the export, never the pickle.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from ..errors import UserInputError
from . import checkpoints
from .run_folder import read_run_config, resolve_run


def export_from_trusted_checkpoint(source: str | Path, trust_pickle: bool = False) -> Path:
    """Write ``<checkpoint>/policy`` of the run or checkpoint ``source`` from its RLlib checkpoint; returns
    the export folder.  ``UserInputError`` without ``trust_pickle`` (nothing is opened then)."""
    # lazy: pulls torch; the CLI imports this module for its parser (export-policy)
    from ..policies.export import export_policy, is_policy_folder

    ckpt, run = resolve_run(source)  # the manifest verifies (hashes, config hash) before anything is opened
    folder = ckpt / "policy"
    if is_policy_folder(folder):
        print(f"{folder} exists already: nothing to export (commands load it, never the pickle)")
        return folder
    if not trust_pickle:
        raise UserInputError(f"export-policy {source}: writing the safe export means unpickling the RLlib "
                             f"checkpoint {str(ckpt)!r}, which runs any code the file holds; pass --trust-pickle "
                             f"only for a checkpoint you trained yourself or otherwise trust")
    if folder.exists() or folder.is_symlink():
        raise UserInputError(f"{str(folder)!r} exists but is not a complete policy export; move it aside first")
    # lazy: pulls RLlib and torch, only once the checkpoint is trusted and unpickled
    from ..policies.inference import load_inference_policy

    saved = read_run_config(run / "config.json")
    policy = load_inference_policy(ckpt)  # the explicit, flagged unpickle
    tmp = ckpt / ".policy.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        export_policy(policy, tmp, scenario=saved["scenario"], policy_name=saved["policy"].get("name"))
        os.replace(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    checkpoints.reseal(ckpt)
    print(f"wrote {folder} (safetensors + JSON); every command now loads it without unpickling")
    return folder


def cmd_export_policy(args) -> int:
    export_from_trusted_checkpoint(args.run, trust_pickle=args.trust_pickle)
    return 0


def add_export_policy_parser(sub) -> None:
    x = sub.add_parser("export-policy",
                       help="write a checkpoint's safe policy export (safetensors + JSON) from its RLlib "
                            "checkpoint, which is unpickled: only with --trust-pickle")
    x.add_argument("run", help="run folder (runs/<name>) or a checkpoint inside one")
    x.add_argument("--trust-pickle", action="store_true",
                   help="unpickle the RLlib checkpoint (runs any code it holds): only for a checkpoint you trust")
    x.set_defaults(func=cmd_export_policy)
