"""``depoint simulate``, ``depoint measure`` and ``depoint serve`` (``add_parsers`` is called by cli.py)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..argtypes import finite_float, non_negative_int, positive_int
from ..errors import UserInputError
from ..outputs import check_output_target, output_dir
from .format import POSITION_UNITS, POWER_UNITS, read_session

_URI_HELP = "MLflow tracking/registry URI for a models:/ policy (default $MLFLOW_TRACKING_URI or sqlite:///mlflow.db)"
_POLICY_HELP = "run folder, checkpoint, exported policy folder or models:/<name>@<alias>"
_START_HELP = ("which of a run's gates to use: random (the paper's start protocol, default) or formation "
               "(a formation already in place)")


def cmd_simulate(args) -> int:
    # lazy: the env stack and torch: the CLI's parser imports this module and must build fast
    from ..config_cli import load_checked_scenario
    from .chain import load_measuring_policy
    from .simulate import simulate_sessions

    if args.policy is None and args.env is None:
        raise UserInputError("simulate needs --env (the Kalman controller's formation flies it) or --policy")
    mp = cfg = None
    if args.policy is not None:
        mp = load_measuring_policy(args.policy, args.start, args.tracking_uri)
        if args.env is not None:
            cfg = load_checked_scenario(args.env, args.setting)
            if cfg.name != mp.cfg.name:
                raise UserInputError(f"--env {args.env!r} is scenario {cfg.name!r}; the policy flies {mp.cfg.name!r} "
                                     f"(leave --env out to use the policy's)")
    else:
        cfg = load_checked_scenario(args.env, args.setting)
    with output_dir(Path(args.out), "simulate", overwrite=args.overwrite) as tmp:
        files = simulate_sessions(tmp, args.episodes, cfg=cfg, policy=mp, split=args.split, start=args.start,
                                  suffix="." + args.format, offset=args.offset)
    print(f"wrote {len(files)} session(s) ({args.split} episodes, {mp.label if mp else 'Kalman controller'}) to "
          f"{args.out}/: {', '.join(f.name for f in files[:3])}{' ...' if len(files) > 3 else ''}")
    return 0


def cmd_measure(args) -> int:
    # lazy: torch (chain) and matplotlib (report): only `depoint measure` pays them
    from .chain import check_session, load_measuring_policy, measure_session
    from .report import write_report

    out = Path(args.out) if args.out else Path(f"measure_{Path(args.session).stem}")
    check_output_target(out, overwrite=args.overwrite)
    raw = read_session(args.session)
    start = args.start or raw.meta.get("start") or "random"
    if args.policy is None and args.learned_filter is None:
        raise UserInputError("measure needs --policy (run folder, checkpoint, export or models:/) or "
                             "--learned-filter DIR (the filter's scenario and formation)")
    chain = None
    if args.learned_filter is not None:
        # lazy: the env stack and torch (learned filter), only with --learned-filter
        from .learned import LearnedFilterChain, MeasuringFilter, filter_measuring_policy, scenario_of_filter

        cfg = (load_measuring_policy(args.policy, start, args.tracking_uri).cfg if args.policy is not None
               else scenario_of_filter(args.learned_filter))
        mf = MeasuringFilter(args.learned_filter, cfg)
        mp, chain = filter_measuring_policy(mf), LearnedFilterChain(mf)
        print(f"depoint measure: {mf.estimator()['why']}", file=sys.stderr)
    else:
        mp = load_measuring_policy(args.policy, start, args.tracking_uri)
    session = check_session(raw, mp, args.position_unit, args.power_unit)
    for note in session.notes:
        print(f"depoint measure: {note}", file=sys.stderr)
    try:
        result = measure_session(session, mp, chain)
    except UserInputError as exc:
        raise UserInputError(f"{session.path or 'session'}: {exc}") from None
    settle = mp.cfg.reward.start_step + 1 if args.settle_rows is None else args.settle_rows
    with output_dir(out, "measure", overwrite=args.overwrite) as tmp:
        figs = write_report(tmp, session, result, mp, settle, parquet=args.format == "parquet")
    line = (f"measured {session.name} ({session.time_s.size} rows) with {mp.label}: de-pointing RMS "
            f"{figs['rms_deg']:.4f} deg, peak {figs['peak_deg']:.4f} deg")
    if "truth" in figs:
        line += f"; error against the truth RMS {figs['truth']['rms_error_deg']:.5f} deg"
    print(line)
    print(f"wrote {out}/ (depointing.csv, report.md, depointing.png)")
    return 0


def cmd_serve(args) -> int:
    # lazy: the env stack and torch: only `depoint serve` pays them
    from .chain import load_measuring_policy
    from .server import check_bind, read_token, serve

    token = read_token(args.token_file)
    check_bind(args.host, token)  # before the policy loads: refused at once
    if args.policy is None and args.learned_filter is None:
        raise UserInputError("serve needs a policy or --learned-filter DIR")
    mp = None if args.policy is None else load_measuring_policy(args.policy, args.start, args.tracking_uri)
    learned = None
    if args.learned_filter is not None:
        # lazy: the env stack and torch (learned filter), only with --learned-filter
        from .learned import MeasuringFilter, filter_measuring_policy, scenario_of_filter

        cfg = mp.cfg if mp is not None else scenario_of_filter(args.learned_filter)
        learned = MeasuringFilter(args.learned_filter, cfg, args.backend)
        mp = filter_measuring_policy(learned)
        print(f"depoint serve: {learned.estimator()['why']}", flush=True)
    serve(mp, host=args.host, port=args.port, token=token, max_sessions=args.max_sessions,
          idle_timeout_s=args.idle_timeout_s, backend=args.backend, learned=learned)
    return 0


def add_parsers(sub, scenario_file) -> None:
    # lazy: the env stack (scipy, gymnasium, pettingzoo); the CLI's parser imports this module
    from ..config_cli import add_setting_option

    s = sub.add_parser("simulate", help="write recorded-session files from the simulator, with the true "
                                        "de-pointing (docs/measurement.md)")
    s.add_argument("--env", type=scenario_file, default=None,
                   help="scenario YAML or shipped name (flown by the Kalman controller's formation; with --policy: "
                        "must be the policy's, default)")
    add_setting_option(s)
    s.add_argument("--policy", default=None, help=_POLICY_HELP + " to fly the sessions (default: the Kalman "
                                                                 "controller)")
    s.add_argument("--episodes", type=positive_int, default=1, help="sessions to write (default 1)")
    s.add_argument("--split", choices=["test", "validation"], default="test",
                   help="episode seed range (evaluation/seeds.py; default test: evaluate's episodes)")
    s.add_argument("--offset", type=non_negative_int, default=0, help="first episode within the range (default 0)")
    s.add_argument("--start", choices=["random", "formation"], default="random",
                   help="where a policy's UAVs start (as depoint evaluate --start)")
    s.add_argument("--format", choices=["csv", "parquet"], default="csv")
    s.add_argument("--out", required=True, help="folder for the sessions (new or empty)")
    s.add_argument("--overwrite", action="store_true", help="replace sessions depoint simulate wrote there")
    s.add_argument("--tracking-uri", default=None, help=_URI_HELP)
    s.set_defaults(func=cmd_simulate)

    m = sub.add_parser("measure", help="measure a recorded session offline: de-pointing series and COTM report")
    m.add_argument("session", help="session file (.csv or .parquet, sidecar .json beside it)")
    m.add_argument("--policy", default=None, help=_POLICY_HELP + " (required without --learned-filter)")
    m.add_argument("--learned-filter", default=None, metavar="DIR",
                   help="a trained learned filter (depoint filter train --out; gate chosen by depoint filter export "
                        "DIR): the delivered de-pointing is its estimate where its validation gate chose it, else "
                        "the Kalman tracker's; the session must be flown in the Kalman controller's formation "
                        "(the suggestions); with --policy the policy's scenario must be the filter's")
    m.add_argument("--out", default=None, help="folder for the series and report (default measure_<session>)")
    m.add_argument("--overwrite", action="store_true", help="replace an earlier measure output in --out")
    m.add_argument("--format", choices=["csv", "parquet"], default="csv",
                   help="series format: csv (default) or parquet (written beside the CSV)")
    m.add_argument("--start", choices=["random", "formation"], default=None,
                   help=_START_HELP + "; default: the session's sidecar 'start', else random")
    m.add_argument("--position-unit", choices=POSITION_UNITS, default="auto",
                   help="auto (the sidecar's units; refuses positions that look like radians), deg, rad (converted)")
    m.add_argument("--power-unit", choices=POWER_UNITS, default="auto",
                   help="auto (the sidecar's units; refuses powers that look linear), db, w (linear watts, converted)")
    m.add_argument("--settle-rows", type=non_negative_int, default=None,
                   help="rows left out of the report's figures (default: reward.start_step + 1, what evaluate scores)")
    m.add_argument("--tracking-uri", default=None, help=_URI_HELP)
    m.set_defaults(func=cmd_measure)

    v = sub.add_parser("serve", help="serve the measurement chain over HTTP: sessions keyed by id, one call per step")
    v.add_argument("policy", nargs="?", default=None, help=_POLICY_HELP + " (optional with --learned-filter)")
    v.add_argument("--learned-filter", default=None, metavar="DIR",
                   help="measure with this trained learned filter (as depoint measure --learned-filter): its gated "
                        "estimate, the Kalman controller's formation as next positions")
    v.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; any other needs "
                                                       "--token-file)")
    v.add_argument("--port", type=positive_int, default=8765)
    v.add_argument("--token-file", default=None,
                   help="file holding the bearer token clients send (Authorization: Bearer <token>); required "
                        "beyond loopback (or $DEPOINT_SERVE_TOKEN)")
    v.add_argument("--max-sessions", type=positive_int, default=16, help="sessions open at a time (default 16)")
    v.add_argument("--idle-timeout-s", type=finite_float(0.0, open_min=True), default=600.0,
                   help="a session idle this long may be closed to admit a new one (default 600)")
    v.add_argument("--start", choices=["random", "formation"], default="random", help=_START_HELP)
    v.add_argument("--backend", choices=["torch", "onnx"], default="torch",
                   help="torch (evaluate's numbers bit for bit, default) or onnx (the exported graph in onnxruntime: "
                        "faster per step, float32-close)")
    v.add_argument("--tracking-uri", default=None, help=_URI_HELP)
    v.set_defaults(func=cmd_serve)
