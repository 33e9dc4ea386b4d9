"""``depoint filter train``, ``depoint filter evaluate`` and ``depoint filter export`` (``add_parsers`` is called by cli.py)."""

from __future__ import annotations

import json
from pathlib import Path

from ..argtypes import finite_float, non_negative_int, positive_finite_float, positive_int
from ..errors import UserInputError
from ..outputs import output_dir
from . import DEFAULT_CACHE  # where generated data sets are cached (gitignored: /runs/)


def cmd_filter_train(args) -> int:
    # lazy: the env stack and torch: the CLI imports this module for its parser (must build fast)
    from ..config_cli import load_checked_scenario
    from .train import TrainSettings, train_filter

    cfg = load_checked_scenario(args.env, args.setting, n_uavs=args.n_uavs, env_set=dict(args.env_set))
    s = TrainSettings(train_episodes=args.train_episodes, val_episodes=args.val_episodes, hidden=args.hidden,
                      max_minutes=args.max_minutes, max_epochs=args.max_epochs, seed=args.seed, threads=args.threads,
                      random_start_fraction=args.random_start_fraction, lr=args.lr, patience=args.patience,
                      lr_schedule=args.lr_schedule)
    # lazy: the env stack; the CLI imports this module for its parser
    from .bayes_base import base_tracker

    base = base_tracker(args.base_tracker, args.base_params, cfg.name)  # None: the Kalman tracker
    if base is not None and base.rotation_deg_per_step and cfg.geometry.dims != 2:
        # checked here, before any data is flown: the scanning controller itself only raises ValueError
        raise UserInputError(f"--base-tracker bayes_scan rotates the formation about a 2D prediction; "
                             f"{cfg.name!r} is {cfg.geometry.dims}D (allowed there: kalman, bayes_powers)")
    with output_dir(Path(args.out), "filter", overwrite=args.overwrite) as tmp:
        train_filter(cfg, tmp, s, Path(args.cache), base=base)
    return 0


def cmd_filter_evaluate(args) -> int:
    import torch

    # lazy: the env stack and torch: only `depoint filter evaluate` pays them
    from ..evaluation.tracker_baselines import TRACKER_BASELINES
    from .baseline import validation_gate
    from .evaluate import evaluate_filter, format_result

    torch.set_num_threads(args.threads)
    cfg, model, meta, base = _checked(args.folder)
    gate = validation_gate(args.folder, model, meta, base, cfg, args.cache)
    if base is not None:  # a filter on the Bayes base flies that filter's formation (bayes_evaluate)
        # lazy: the env stack and torch, only for a filter on the Bayes base
        from .bayes_evaluate import evaluate_bayes_filter, format_bayes_result

        result = evaluate_bayes_filter(args.folder, model, meta, base, args.episodes, args.split, args.scores,
                                       cache_dir=args.cache, gate=gate)
        print(format_bayes_result(result))
        return 0
    trackers = args.trackers or list(TRACKER_BASELINES)
    result = evaluate_filter(args.folder, args.episodes, args.split, trackers, args.tune_episodes,
                             tracker_params=args.tracker_params, scores=args.scores, gate=gate)
    print(format_result(result))
    if args.json:
        print(json.dumps(result, indent=2))
    return 0


def _checked(folder):
    """(scenario, model, meta, base) of the filter in ``folder``, its record checked (``load_checked_filter``)."""
    # lazy: the env stack and torch (the callers have paid them already)
    from ..env import load_scenario
    from .baseline import load_checked_filter
    from .model import load_filter

    _, meta = load_filter(folder)
    if not isinstance(meta.get("scenario"), dict):
        raise UserInputError(f"{folder}: filter.json has no field 'scenario' (the scenario it was trained on)")
    cfg = load_scenario(meta["scenario"])
    return (cfg, *load_checked_filter(folder, cfg))


def cmd_filter_export(args) -> int:
    import torch

    # lazy: the env stack and torch: only `depoint filter export` pays them
    from .baseline import gate_summary, validation_gate
    from .onnx_export import ONNX_FILE, export_filter_onnx

    torch.set_num_threads(args.threads)
    folder = Path(args.folder)
    cfg, model, meta, base = _checked(folder)
    out = folder / ONNX_FILE if args.out is None else Path(args.out)
    if out.exists() and not args.overwrite:
        raise UserInputError(f"--out {out}: exists; pass --overwrite to replace it")
    # the gate the measurement runtime reads: chosen on the filter's own validation episodes, kept beside it
    gate = validation_gate(folder, model, meta, base, cfg, args.cache)
    path = export_filter_onnx(folder, out)
    print(gate_summary(gate))
    print(f"wrote {path} (inputs features {model.n_features}, state [{model.layers}, B, {model.hidden}]; outputs "
          f"correction_deg {model.dims}, new_state) and {folder / 'gate_validation.json'}")
    return 0


def _assignment(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` (a dotted scenario field; the value read as YAML: 3, 0.5, fast, null)."""
    import argparse

    import yaml

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. estimator.matcher=fast), got {text!r}")
    return key, yaml.safe_load(value)


def add_parsers(sub, scenario_file) -> None:
    # lazy: the env stack (numpy, scipy, gymnasium, pettingzoo); the CLI's parser imports this module
    from ..config_cli import add_setting_option
    from ..evaluation.tracker_baselines import TRACKER_BASELINES

    f = sub.add_parser("filter", help="a learned filter (GRU over the whole episode on the Kalman tracker's "
                                      "residual), trained by supervised learning apart from the RL")
    fsub = f.add_subparsers(dest="filter_command", required=True, metavar="ACTION")
    t = fsub.add_parser("train", help="generate training/validation episodes (cached) and train the filter")
    t.add_argument("--env", type=scenario_file, required=True, help="scenario YAML or shipped name")
    add_setting_option(t)
    t.add_argument("--n-uavs", type=positive_int, default=None, help="override geometry.n_uavs")
    t.add_argument("--env-set", type=_assignment, action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario field, dotted (e.g. --env-set estimator.matcher=fast)")
    t.add_argument("--out", required=True, help="folder for filter.safetensors + filter.json")
    t.add_argument("--overwrite", action="store_true", help="replace an existing --out folder's filter")
    t.add_argument("--train-episodes", type=positive_int, default=1000,
                   help="training-seed episodes (default 1000: 10^6 steps of a 1000-step episode)")
    t.add_argument("--val-episodes", type=positive_int, default=50,
                   help="validation-seed episodes for early stopping and model selection (default 50)")
    t.add_argument("--hidden", type=positive_int, default=64, help="GRU width (default 64)")
    t.add_argument("--max-minutes", type=positive_finite_float, default=10.0, help="training time limit")
    t.add_argument("--max-epochs", type=positive_int, default=30)
    t.add_argument("--random-start-fraction", type=finite_float(0.0, 1.0), default=0.5,
                   help="share of training batches from the paper's random UAV starts (default 0.5)")
    t.add_argument("--lr", type=positive_finite_float, default=2e-3, help="Adam step size (default 0.002)")
    t.add_argument("--lr-schedule", choices=["plateau", "cosine"], default="plateau",
                   help="plateau (default): x0.3 when validation stalls for half the patience; cosine: decay to 0 "
                        "over --max-epochs")
    t.add_argument("--patience", type=positive_int, default=4,
                   help="validations (4 per epoch) without improvement before stopping (default 4)")
    t.add_argument("--seed", type=non_negative_int, default=0, help="torch / batching seed (not the data's)")
    t.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1: a shared box)")
    t.add_argument("--cache", default=DEFAULT_CACHE, help=f"data cache folder (default {DEFAULT_CACHE})")
    t.add_argument("--base-tracker", choices=["kalman", "bayes_powers", "bayes_scan"], default="kalman",
                   help="the tracker whose residual the filter learns and whose formation the episodes fly "
                        "(default kalman; bayes_powers: the particle filter on the raw powers; bayes_scan: "
                        "that filter in the scanning formation, the CRB pair rotating about its prediction)")
    t.add_argument("--base-params", default=None,
                   help="a tracker_params JSON (keyed by scenario) to read the base's parameters from "
                        "(default q x4, one level per episode, 4000 particles; bayes_scan 0.2 rad per step)")
    t.set_defaults(func=cmd_filter_train)
    e = fsub.add_parser("evaluate", help="the filter against the tuned classical trackers on paired episodes")
    e.add_argument("folder", help="a depoint filter train --out folder")
    e.add_argument("--episodes", type=positive_int, default=200, help="episodes (default 200)")
    e.add_argument("--split", choices=["test", "validation"], default="test",
                   help="episode seed range (default test: use once)")
    e.add_argument("--trackers", nargs="*", choices=list(TRACKER_BASELINES), default=None,
                   help="tracker baselines beside the Kalman controller (default all)")
    e.add_argument("--tune-episodes", type=positive_int, default=50,
                   help="validation episodes per tuning candidate (default 50; kept in <folder>/tracker_params.json)")
    e.add_argument("--tracker-params", default=None,
                   help="tuned tracker parameters to read (a tracker_params JSON keyed by scenario, e.g. "
                        "benchmarks/trackers_vs_learned.py's; default <folder>/tracker_params.json, tuned if absent)")
    e.add_argument("--scores", default=None,
                   help="per-episode test RMSEs of trackers already flown on these episodes (a scores JSON of "
                        "benchmarks/trackers_vs_learned.py): those trackers are read, not flown again")
    e.add_argument("--cache", default=DEFAULT_CACHE,
                   help=f"data cache folder: the training's validation episodes, read for the gate, and the base's "
                        f"test episodes of a Bayes base (default {DEFAULT_CACHE})")
    e.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    e.add_argument("--json", action="store_true", help="also print the result JSON")
    e.set_defaults(func=cmd_filter_evaluate)
    x = fsub.add_parser("export", help="export the filter's GRU step as ONNX (filter.onnx) and choose its validation "
                                       "gate (gate_validation.json): what depoint measure / serve --learned-filter read")
    x.add_argument("folder", help="a depoint filter train --out folder")
    x.add_argument("--out", default=None, help="ONNX file to write (default <folder>/filter.onnx)")
    x.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    x.add_argument("--cache", default=DEFAULT_CACHE,
                   help=f"training's data cache, read for the gate's validation episodes (default {DEFAULT_CACHE})")
    x.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    x.set_defaults(func=cmd_filter_export)
