"""``depoint sweep``: argument parsing and the command (``build_parser`` in cli.py adds it)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..argtypes import positive_int
from ..errors import UserInputError
from ..resources import resolve


def add_sweep_parser(sub) -> argparse.ArgumentParser:
    s = sub.add_parser("sweep", help="Ray Tune + Optuna sweep of the TD3 algorithm (tune/*.yaml)",
                       description="Run a sweep (tune/<sweep>.yaml), continue one (--resume <out>), or show "
                                   "its best trial and the depoint train command that reproduces it "
                                   "(--best <out>).")
    s.add_argument("sweep", nargs="?", help="sweep YAML (tune/*.yaml)")
    s.add_argument("--trials", type=positive_int, default=None, help="number of trials (default: the YAML's)")
    s.add_argument("--concurrent", type=positive_int, default=None, help="trials at a time (default: the YAML's)")
    s.add_argument("--out", default=None, help="sweep folder (default runs/sweeps/<name>; new or empty)")
    s.add_argument("--tracking-uri", default=None,
                   help="MLflow URI (default $MLFLOW_TRACKING_URI or sqlite:///<cwd>/mlflow.db; 'none': off)")
    s.add_argument("--resume", metavar="OUT", default=None, help="continue the sweep in OUT (Tuner.restore)")
    s.add_argument("--best", metavar="OUT", default=None,
                   help="print the trials of OUT, its best trial and the depoint train command for it")
    s.add_argument("--export", metavar="RUN", default=None,
                   help="with --best: write the best trial's checkpoint as a run folder for depoint evaluate "
                        "(needs --trust-pickle: a Tune trial checkpoint is RLlib's pickle format)")
    s.add_argument("--trust-pickle", action="store_true",
                   help="with --export: unpickle the best trial's RLlib checkpoint (only for a sweep folder "
                        "you ran yourself); the run folder it writes holds the safe policy export")
    s.add_argument("--plots", metavar="DIR", default=None,
                   help="with --best: write the metric-per-trial plot and Optuna's parameter importances")
    s.set_defaults(func=cmd_sweep)
    return s




def cmd_sweep(args) -> int:
    # lazy: Ray Tune, RLlib and torch (~3100 modules): the CLI imports this module for its parser
    from . import sweep as sw

    modes = [m for m in ("sweep", "resume", "best") if getattr(args, m)]
    if len(modes) != 1:
        raise UserInputError("sweep needs exactly one of: a sweep YAML, --resume <out>, --best <out>")
    if (args.export or args.plots) and not args.best:
        raise UserInputError("--export and --plots go with --best <out>")
    if args.best:
        sw.print_summary(Path(args.best))
        if args.export:
            if not args.trust_pickle:  # issue 22: nothing is unpickled unless the user says it is trusted
                raise UserInputError(f"--export: the best trial's checkpoint in {args.best!r} is an RLlib "
                                     f"checkpoint (a pickle) that loading would execute; pass --trust-pickle "
                                     f"if this sweep folder is yours (the run folder written then loads from "
                                     f"safetensors + JSON only)")
            sw.export_best(Path(args.best), Path(args.export))
        if args.plots:
            # lazy: Ray and matplotlib (report), only with --plots
            from .report import write_plots

            for p in write_plots(Path(args.best), Path(args.plots)):
                print(f"wrote {p}")
        return 0
    if args.resume:
        if args.trials or args.concurrent or args.out:
            raise UserInputError("--resume continues the sweep as it was started: no --trials/--concurrent/--out")
        sw.resume_sweep(Path(args.resume))
        return 0

    args.sweep = str(resolve(args.sweep, "sweep"))  # a path, or a shipped sweep by name (tune/network.yaml)
    sw.run_sweep(args.sweep, Path(args.out) if args.out else None, args.trials, args.concurrent, args.tracking_uri)
    return 0
