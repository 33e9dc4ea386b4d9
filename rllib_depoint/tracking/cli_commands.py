"""``depoint register``, ``depoint export`` and ``depoint evaluate models:/...`` (wired into ``cli.py``)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..errors import UserInputError
from ..experiments.run_folder import load_run_policy, resolve_run
from ..outputs import check_output_target, output_dir

_URI_HELP = "MLflow tracking/registry URI (default $MLFLOW_TRACKING_URI or sqlite:///mlflow.db)"


def is_model_uri(source: str) -> bool:
    return str(source).startswith("models:")


def cmd_register(args) -> int:
    # lazy: torch and the env stack (registry): the CLI imports this module for its parser
    from .registry import register_run

    reg = register_run(args.run, name=args.name, tracking_uri=args.tracking_uri)
    print(f"registered {reg.model_uri} (standard evaluation: the delivered measurement's RMSE {reg.rmse_deg:.5f} deg)")
    print(f"champion: {reg.reason}" if reg.champion else f"not champion: {reg.reason}")
    return 0


def cmd_evaluate_model(args) -> int:
    """``depoint evaluate models:/<name>@<alias>``: the registered policy on test episodes, like a run."""
    # lazy: torch, the env stack and matplotlib: only `evaluate models:/...` pays them
    from ..experiments.evaluate import evaluate_policy
    from .registry import downloaded_policy, parse_model_uri

    name, alias, version = parse_model_uri(args.source)
    out = Path(args.out) if args.out else Path(f"eval_{name}_{alias or 'v' + version}")
    check_output_target(out, overwrite=args.overwrite)
    with downloaded_policy(args.source, getattr(args, "tracking_uri", None)) as (folder, mv):
        print(f"{args.source} -> {mv.name} version {mv.version}")
        with output_dir(out, "evaluate", overwrite=args.overwrite) as tmp:
            evaluate_policy(folder, episodes=args.episodes, out=tmp, baselines=tuple(args.baselines),
                            split=getattr(args, "split", "test"), start=getattr(args, "start", "random"))
    print(f"wrote {out}/")
    return 0


def _load_source(source: str, tracking_uri: str | None, stack):
    """An InferencePolicy from a run folder, a checkpoint, an exported policy folder or a model URI."""
    # lazy: pulls torch and the env stack, once a policy is loaded
    from ..policies.export import is_policy_folder, load_policy

    if is_model_uri(source):
        # lazy: torch and the env stack (registry), only for a models:/ URI
        from .registry import downloaded_policy

        folder, _ = stack.enter_context(downloaded_policy(source, tracking_uri))
        return load_policy(folder)
    if is_policy_folder(source):
        return load_policy(source)

    ckpt, run = resolve_run(source)
    # the checkpoint's safe export (or, before it existed, the manifest-verified RLlib checkpoint), gated
    return load_run_policy(ckpt, run)


def cmd_export(args) -> int:
    import contextlib

    # lazy: pulls torch (ONNX export): only `depoint export` pays for it
    from ..policies.onnx_export import export_onnx, is_depoint_onnx

    target = Path(args.onnx)
    if target.suffix != ".onnx":
        raise UserInputError(f"--onnx {args.onnx!r}: the file name must end in .onnx")
    if target.is_dir():
        raise UserInputError(f"--onnx {args.onnx!r} is a folder: give a file path (e.g. policy.onnx)")
    if target.exists():
        if not args.overwrite:
            raise UserInputError(f"--onnx {args.onnx!r} exists: pass --overwrite to replace it")
        if not is_depoint_onnx(target):
            raise UserInputError(f"--onnx {args.onnx!r} exists and was not written by depoint export: refusing to "
                                 f"replace it")
    if not target.parent.is_dir() or not os.access(target.parent, os.W_OK):
        raise UserInputError(f"--onnx {args.onnx!r}: folder {str(target.parent)!r} does not exist or is not writable")
    with contextlib.ExitStack() as stack:
        policy = _load_source(args.source, args.tracking_uri, stack)
        export_onnx(policy, target)
    print(f"wrote {target} (input obs (B, H, F) float32 -> actions (B, N*d) in [-1, 1]"
          f"{', estimate_deg (B, d)' if policy.has_estimator else ''}; batch dimension dynamic)")
    return 0


def add_evaluate_options(e: argparse.ArgumentParser) -> None:
    """Extra options of ``depoint evaluate`` for a registered model as its source."""
    e.add_argument("--tracking-uri", default=None, help=_URI_HELP + " (for a models:/ source)")


def add_parsers(sub) -> None:
    r = sub.add_parser("register", help="register a run's policy in the MLflow model registry (champion rule)")
    r.add_argument("run", help="run folder (runs/<name>) or a checkpoint inside one")
    r.add_argument("--name", default=None,
                   help="registered model name (default depoint-<scenario>-<dims>d-<N>uav)")
    r.add_argument("--tracking-uri", default=None, help=_URI_HELP)
    r.set_defaults(func=cmd_register)

    x = sub.add_parser("export", help="export a policy for flight (ONNX: GRU + featurizer + actor, one graph)")
    x.add_argument("source", help="run folder, checkpoint, exported policy folder or models:/<name>@<alias>")
    x.add_argument("--onnx", required=True, help="ONNX file to write (e.g. policy.onnx)")
    x.add_argument("--overwrite", action="store_true", help="replace an ONNX file depoint export wrote before")
    x.add_argument("--tracking-uri", default=None, help=_URI_HELP + " (for a models:/ source)")
    x.set_defaults(func=cmd_export)
