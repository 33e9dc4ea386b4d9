"""``depoint``: the command-line entry point.

Bad input (a config field, a YAML or pattern file, a checkpoint, a flag) ends with a message naming what
is wrong and exit code 2, and leaves no half-written output folder behind.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import UserInputError
from .outputs import check_output_target, check_writable, fresh_run_folder, output_dir

EXIT_BAD_INPUT = 2


def _scenario(args):
    # lazy: the env stack (numpy, scipy, gymnasium, pettingzoo, ~2 s): kept off `import rllib_depoint.cli`
    from .config_cli import load_checked_scenario

    return load_checked_scenario(args.env, args.setting, getattr(args, "n_uavs", None))


def cmd_baseline(args) -> int:
    # lazy: the env stack and matplotlib (experiments.baseline): only `depoint baseline` pays them
    from .config_cli import setting_label
    from .experiments.baseline import evaluate_controllers

    cfg = _scenario(args)
    print(f"baseline: {' '.join(args.controller)} on {cfg.name}, setting {setting_label(args.setting)}, "
          f"{args.episodes} {args.split} episodes", flush=True)
    if args.out:
        with output_dir(args.out, "baseline", overwrite=args.overwrite) as tmp:
            evaluate_controllers(cfg, args.controller, args.episodes, tmp, split=args.split)
        print(f"wrote {args.out}/")
    else:
        evaluate_controllers(cfg, args.controller, args.episodes, None, split=args.split)
    return 0


# the Ray a command runs on: ray_runtime.ray_session, looked up at call time (tests patch it there)
from . import ray_runtime  # noqa: E402
from .argtypes import non_negative_finite_float, non_negative_int, positive_int  # noqa: E402


def cmd_demo(args) -> int:
    """The main job on embedded defaults (local Ray, MLflow on ./mlflow.db): train GRU-TD3 (centralized)
    on the default scenario, then evaluate it beside the static and follow baselines and the CRB."""
    # lazy: the env stack, matplotlib and tracking: only `depoint demo` pays them
    from .config_cli import load_checked_scenario, setting_label
    from .experiments.evaluate import evaluate_policy
    from .experiments.train import train_run
    from .resources import default_policy, default_scenario
    from .tracking import check_tracking_uri

    policy = default_policy()
    args.env = args.env or default_scenario()
    cfg = load_checked_scenario(args.env, args.setting)
    out = Path(args.out)
    check_tracking_uri(args.tracking_uri)
    with output_dir(out, "demo", overwrite=args.overwrite) as tmp:
        print(f"demo: GRU-TD3 (centralized) on {cfg.name}, setting {setting_label(args.setting)}, {args.steps} "
              f"env steps, then {args.episodes} test episodes", flush=True)
        with ray_runtime.ray_session():
            train_run(args.env, policy, tmp / "run", args.steps, args.seed, progress=not args.no_progress,
                      tracking_uri=args.tracking_uri, setting=args.setting)
        evaluate_policy(tmp / "run", episodes=args.episodes, out=tmp / "run" / "eval")
    print(f"wrote {out}/run/ (metrics.csv, learning_curve.png, checkpoints/, eval/summary.md, eval/report.md)")
    return 0


def cmd_train(args) -> int:
    # lazy: the env stack (experiments.train); RLlib and torch wait until a valid train starts Ray
    from .experiments.train import train_run

    # validate every input before Ray starts or any folder is created
    if not args.resume:
        # lazy: the env stack, kept off `import rllib_depoint.cli`; a command pays it when it runs
        from .config_cli import load_checked_scenario, setting_label
        from .policies import load_policy_config

        if args.env is None or args.policy is None:
            raise UserInputError("train needs --env and --policy (or --resume --out <run>)")
        scen = load_checked_scenario(args.env, args.setting, args.n_uavs, dict(args.env_set))
        pol = load_policy_config(args.policy, **dict(args.set))
    out = Path(args.out or f"runs/{Path(args.env or 'run').stem}_{Path(args.policy or 'policy').stem}_s{args.seed}")
    if args.resume:
        # lazy: run_folder + checkpoints (~60 ms), kept off `import rllib_depoint.cli`
        from .experiments.run_folder import read_run_config

        recorded = read_run_config(out / "config.json").get("setting", "unrecorded") \
            if (out / "config.json").is_file() else "?"
        print(f"train: resuming {out}/, setting {recorded} (from its config.json)", flush=True)
    else:
        print(f"train: {pol.name} ({pol.structure}) on {scen.name}, setting {setting_label(args.setting)}, "
              f"{args.steps or 'default'} env steps -> {out}/", flush=True)
    if not args.resume:
        fresh_run_folder(out)
    elif out.is_dir():  # a resumed run writes its checkpoints there: a full disk is found now, not then
        check_writable(out)
    # lazy: tracking (mlflow_tracking, ~13 ms) kept off `import rllib_depoint.cli` (~70 ms without it)
    from .tracking import check_tracking_uri

    check_tracking_uri("none" if args.no_track else args.tracking_uri)
    # a CPU for each remote EnvRunner and each Learner actor
    with ray_runtime.ray_session(num_cpus=max(2, (args.num_env_runners or 0) + (args.num_learners or 0))):
        ckpt = train_run(args.env, args.policy, out, args.steps, args.seed, n_uavs=args.n_uavs,
                         num_env_runners=args.num_env_runners, num_learners=args.num_learners,
                         resume=args.resume, checkpoint_every_s=args.checkpoint_every_s,
                         trust_pickle=args.trust_pickle,
                         progress=not args.no_progress, policy_overrides=dict(args.set),
                         env_overrides=dict(args.env_set), setting=args.setting,
                         tracking_uri="none" if args.no_track else args.tracking_uri)
    print(f"run folder {out}/ (checkpoint {ckpt})")
    return 0


def cmd_evaluate(args) -> int:
    # lazy: the env stack and matplotlib (experiments.evaluate): only `depoint evaluate` pays them
    from .experiments.evaluate import evaluate_policy
    from .experiments.run_folder import resolve_run
    from .tracking.cli_commands import cmd_evaluate_model, is_model_uri

    if is_model_uri(args.source):  # models:/<name>@<alias>: a registered policy
        if args.learned_filter is not None or args.tune_episodes is not None:
            raise UserInputError("--learned-filter and --tune-episodes take a run folder or an exported policy "
                                 "as the source, not a models:/ URI (evaluate the run folder it was registered from)")
        return cmd_evaluate_model(args)
    # lazy: torch (policies.export), run_folder (~60 ms): only an evaluate of a run folder pays them
    from .experiments.run_folder import read_run_config
    from .policies.export import is_policy_folder, read_policy_meta

    if is_policy_folder(args.source):  # an exported policy (policy.json + .safetensors): evaluate_policy reads it
        run, saved = Path(args.source), {"scenario": read_policy_meta(args.source).get("scenario") or {}}
    else:
        _, run = resolve_run(args.source)
        saved = read_run_config(run / "config.json") if (run / "config.json").is_file() else {}
    print(f"evaluate: {run}/ ({saved.get('scenario', {}).get('name', '?')}, setting "
          f"{saved.get('setting', 'unrecorded')}), {args.episodes} {args.split} episodes", flush=True)
    out = Path(args.out) if args.out else run / "eval"
    check_output_target(out, overwrite=args.overwrite)
    with output_dir(out, "evaluate", overwrite=args.overwrite) as tmp:
        evaluate_policy(args.source, episodes=args.episodes, out=tmp, baselines=tuple(args.baselines),
                        split=args.split, start=args.start, learned_filter=args.learned_filter,
                        **({} if args.tune_episodes is None else {"tune_episodes": args.tune_episodes}))
    print(f"wrote {out}/")
    return 0


def cmd_reproduce(args) -> int:
    # lazy: the env stack and the reproduce rows: only `depoint reproduce` pays them
    from .experiments.reproduce import reproduce

    seeds = args.seeds or (1 if args.quick else 3)
    reproduce(args.rows, seeds, args.quick, Path(args.runs), Path(args.results), args.parallel,
              args.episodes or (50 if args.quick else 500), args.resume, steps=args.steps,
              report_only=args.report_only, address=args.address, tracking_uri=args.tracking_uri,
              setting=args.setting, table=args.table, reevaluate=args.reevaluate,
              overwrite_results=args.overwrite_results, policy_overrides=dict(args.set))
    return 0


def _override(text: str) -> tuple[str, object]:
    import json

    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. td3.warmup_steps=500), got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def _existing_file(text: str) -> str:
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"file {text!r} does not exist")
    return text


def build_parser() -> argparse.ArgumentParser:
    # lazy: the env stack (config_cli, ~2 s): paid by build_parser, not by `import rllib_depoint.cli`
    from .config_cli import add_config_parser, add_setting_option
    from .resources import arg_type

    scenario_file, policy_file = arg_type("scenario"), arg_type("policy")  # a path or a shipped name
    p = argparse.ArgumentParser(prog="depoint", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    b = sub.add_parser("baseline", help="evaluate classical controllers (static, follow, kalman, "
                                        "kalman_scheduled, random) on a scenario")
    b.add_argument("--env", type=scenario_file, required=True, help="scenario YAML (env/*.yaml) or shipped name")
    add_setting_option(b)
    b.add_argument("--controller", nargs="+", choices=["static", "follow", "kalman", "kalman_scheduled", "random"],
                   default=["static"])
    b.add_argument("--episodes", type=positive_int, default=500, help="test episodes (default 500)")
    b.add_argument("--n-uavs", type=positive_int, default=None, help="override geometry.n_uavs")
    b.add_argument("--split", choices=["test", "validation"], default="test",
                   help="episode seed range (evaluation/seeds.py): test (default; for reported tables) or "
                        "validation (for anything tuned or selected)")
    b.add_argument("--out", default=None, help="folder for CSV, markdown and plots (new or empty)")
    b.add_argument("--overwrite", action="store_true", help="replace an earlier baseline output in --out")
    b.set_defaults(func=cmd_baseline)

    t = sub.add_parser("train", help="train GRU-TD3 with RLlib on a local Ray, or on the cluster $RAY_ADDRESS names (a Ray job)")
    t.add_argument("--env", type=scenario_file, help="scenario YAML (env/*.yaml) or shipped name (parabolic_1d)")
    t.add_argument("--policy", type=policy_file, help="policy-structure YAML (policies/*.yaml) or shipped name")
    t.add_argument("--steps", type=positive_int, default=None,
                   help="env steps to train (default 200000; with --resume: the run's own target)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--n-uavs", type=positive_int, default=None, help="override geometry.n_uavs")
    t.add_argument("--out", default=None, help="run folder (default runs/<env>_<policy>_s<seed>)")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    t.add_argument("--checkpoint-every-s", type=non_negative_finite_float, default=60.0,
                   help="seconds between checkpoints (a finite number >= 0; 0: after every iteration)")
    t.add_argument("--trust-pickle", action="store_true",
                   help="with --resume: restore a checkpoint whose manifest is not signed with your key "
                        "(another machine's or user's run, or one from before signatures); restoring unpickles it")
    t.add_argument("--num-env-runners", type=non_negative_int, default=None,
                   help="remote EnvRunners sampling beside the local one (default 0; with --resume: the run's "
                        "own); one that dies is restarted and training goes on")
    t.add_argument("--num-learners", type=non_negative_int, default=None,
                   help="Learner actors (default 0: the Learner runs in the driver; with --resume: the run's "
                        "own); 2 or more train data-parallel, each on --set td3.batch_size rows of every "
                        "minibatch, gradients averaged")
    t.add_argument("--no-progress", action="store_true", help="no progress bar (logs, CI)")
    t.add_argument("--tracking-uri", default=None,
                   help="MLflow tracking URI (default $MLFLOW_TRACKING_URI or sqlite:///mlflow.db)")
    t.add_argument("--no-track", action="store_true", help="no MLflow tracking")
    t.add_argument("--set", type=_override, action="append", default=[], metavar="KEY=VALUE",
                   help="override a policy YAML field, dotted (e.g. --set td3.warmup_steps=500)")
    t.add_argument("--env-set", type=_override, action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario YAML field, dotted (e.g. --env-set action.mode=offset)")
    add_setting_option(t)
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("evaluate", help="evaluate a trained run or checkpoint on test episodes (Table I format)")
    e.add_argument("source", help="run folder (runs/<name>), a checkpoint inside one, an exported policy folder "
                                  "(policy.json + policy.safetensors) or models:/<name>@<alias>")
    e.add_argument("--episodes", type=positive_int, default=500, help="test episodes (default 500)")
    e.add_argument("--split", choices=["test", "validation"], default="test",
                   help="episode seed range (evaluation/seeds.py): test (default; for reported tables) or "
                        "validation (for anything tuned or selected)")
    e.add_argument("--out", default=None, help="output folder (default <run>/eval)")
    e.add_argument("--overwrite", action="store_true", help="replace an earlier evaluation in --out")
    # one list of names and its help, from the registries
    # lazy: the env stack (evaluation registries), kept off `import rllib_depoint.cli`
    from .evaluation.conditions import EVALUATE_BASELINES, EVALUATE_BASELINES_HELP
    from .evaluation.tracker_baselines import TUNE_EPISODES

    e.add_argument("--baselines", nargs="*", choices=list(EVALUATE_BASELINES), default=["static", "follow", "kalman"],
                   help=EVALUATE_BASELINES_HELP)
    e.add_argument("--tune-episodes", type=positive_int, default=None,
                   help=f"validation episodes per candidate where a tracker baseline is tuned (default "
                        f"{TUNE_EPISODES}; kept in <run>/tracker_params.json, read there afterwards)")
    e.add_argument("--learned-filter", default=None, metavar="DIR",
                   help="a depoint filter train --out folder scored as a column on the same episodes, flown in "
                        "its base's formation; its learned output used only if its validation episodes say it "
                        "beats its base by more than the paired SE, with and without its most favourable "
                        "episode (else the base is reported; <DIR>/gate_validation.json)")
    e.add_argument("--start", choices=["random", "formation"], default="random",
                   help="where the policy's UAVs start: random (the paper's, default) or formation (in the "
                        "classical controllers' CRB formation on the nominal direction, where they start); "
                        "a run's actor gate is chosen for each")
    e.set_defaults(func=cmd_evaluate)
    # lazy: tracking (mlflow_tracking, ~13 ms) kept off `import rllib_depoint.cli` (~70 ms without it)
    from .tracking import cli_commands  # register, export, evaluate models:/...

    cli_commands.add_evaluate_options(e)
    cli_commands.add_parsers(sub)
    # lazy: numpy, pydantic, yaml (measure), kept off `import rllib_depoint.cli`
    from .measure import cli_commands as measure_commands  # simulate, measure, serve (recorded sessions)

    measure_commands.add_parsers(sub, scenario_file)
    # lazy: the filter commands and argtypes (~5 ms), kept off `import rllib_depoint.cli`
    from .learned_filter import cli_commands as filter_commands  # filter train, filter evaluate

    filter_commands.add_parsers(sub, scenario_file)

    r = sub.add_parser("reproduce", help="train and evaluate every Table I row; write docs/results/table1.*")
    r.add_argument("--table", choices=("table1", "beyond"), default="table1",
                   help="table1: the paper's Table I (docs/results/table1.md); beyond: the scenarios beyond the "
                        "paper (docs/results/beyond_paper.md; use its own --runs, e.g. runs/beyond)")
    r.add_argument("--rows", nargs="+", default=None, help="row keys (default: all; see docs/results)")
    r.add_argument("--seeds", type=positive_int, default=None, help="training seeds per row (default 3; quick 1)")
    r.add_argument("--quick", action="store_true", help="reduced budget (about 10 minutes on 2 cores)")
    r.add_argument("--parallel", type=positive_int, default=2, help="trainings at a time (default 2)")
    r.add_argument("--episodes", type=positive_int, default=None, help="test episodes (default 500, quick 50)")
    r.add_argument("--steps", type=positive_int, default=None, help="env steps per training (overrides the rows')")
    r.add_argument("--runs", default="runs/table1", help="folder for the training runs")
    r.add_argument("--results", default="docs/results", help="folder for table1.md/.csv")
    r.add_argument("--resume", action="store_true", help="continue a partial reproduction")
    r.add_argument("--address", default=None,
                   help="Ray cluster to run the trainings on (default $RAY_ADDRESS, else a local Ray)")
    r.add_argument("--tracking-uri", default=None,
                   help="MLflow tracking URI (default $MLFLOW_TRACKING_URI or sqlite:///mlflow.db)")
    r.add_argument("--reevaluate", action="store_true",
                   help="train nothing: evaluate every finished training of --runs again (its actor gate "
                        "chosen again where it predates the per-start gates), then rewrite the table")
    r.add_argument("--report-only", action="store_true",
                   help="only rewrite table1.md/.csv and the plots from the runs that exist")
    r.add_argument("--overwrite-results", action="store_true",
                   help="replace a results table even with one that has fewer filled rows (otherwise refused: "
                        "e.g. a mistyped --runs)")
    r.add_argument("--set", type=_override, action="append", default=[], metavar="KEY=VALUE",
                   help="override a policy YAML field of every policy row, dotted, over the row's own "
                        "(e.g. --set td3.updates_per_env_step=0.25)")
    add_setting_option(r, "each Table I row (the Fig. 4 rows keep the paper's)")
    r.set_defaults(func=cmd_reproduce)

    d = sub.add_parser("demo", help="the main job on embedded defaults")
    d.add_argument("--env", type=scenario_file, default=None, help="scenario YAML or shipped name (default "
                                                                   "parabolic_1d)")
    d.add_argument("--episodes", type=positive_int, default=100)
    # 4 iterations of the shipped 4 envs x 1000-step episodes
    d.add_argument("--steps", type=positive_int, default=16_000, help="env steps to train (default 16000)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="demo_out")
    d.add_argument("--overwrite", action="store_true", help="replace an earlier demo output in --out")
    d.add_argument("--tracking-uri", default=None, help="MLflow URI (default sqlite:///mlflow.db)")
    d.add_argument("--no-progress", action="store_true")
    add_setting_option(d)
    d.set_defaults(func=cmd_demo)
    add_config_parser(sub, _override, positive_int)  # depoint config show|validate (config_cli.py)

    # lazy: pydantic and yaml (tune.config), kept off `import rllib_depoint.cli`
    from .tune.cli_commands import add_sweep_parser  # depoint sweep: Ray Tune + Optuna (tune/*.yaml)

    add_sweep_parser(sub)

    # depoint select: a scenario setting chosen on validation episodes
    # lazy: the env stack (experiments), kept off `import rllib_depoint.cli`
    from .experiments.residual_gate import add_gate_parser
    from .experiments.select import add_select_parser

    add_select_parser(sub)
    add_gate_parser(sub)  # depoint gate: the actor's residual scale chosen on validation episodes
    # lazy: run_folder + checkpoints (~60 ms), kept off `import rllib_depoint.cli`
    from .experiments.trusted_export import add_export_policy_parser

    add_export_policy_parser(sub)  # depoint export-policy --trust-pickle: the one flagged unpickle of a policy

    runs = sub.add_parser("runs", help="housekeeping of tracked runs")
    runs_sub = runs.add_subparsers(dest="runs_command", required=True, metavar="ACTION")
    tidy = runs_sub.add_parser("tidy", help="mark KILLED the RUNNING MLflow runs whose driver is gone")
    tidy.add_argument("--tracking-uri", default=None, help="MLflow URI (default $MLFLOW_TRACKING_URI or sqlite:///mlflow.db)")
    tidy.set_defaults(func=cmd_runs_tidy)
    return p


def cmd_runs_tidy(args) -> int:
    # lazy: tracking (mlflow_tracking, ~13 ms) kept off `import rllib_depoint.cli` (~70 ms without it)
    from .tracking import tidy_runs

    done = tidy_runs(args.tracking_uri)
    for run_id, reason in done:
        print(f"marked KILLED: {run_id} ({reason})")
    print(f"{len(done)} run(s) marked KILLED" if done else "no RUNNING run with a dead driver on this host")
    return 0


def main(argv: list[str] | None = None) -> int:
    # lazy: the env stack (experiments.train), kept off `import rllib_depoint.cli`
    from .experiments.train import TrainingStopped

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserInputError as exc:
        print(f"depoint: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except TrainingStopped as exc:
        print(f"depoint: training {exc}; final checkpoint written, continue with --resume", file=sys.stderr)
        return 128 + exc.signum


if __name__ == "__main__":
    sys.exit(main())
