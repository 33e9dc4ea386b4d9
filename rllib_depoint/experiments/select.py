"""``depoint select``: choose a scenario setting on validation episodes, never on test episodes.

Everything the project tunes by hand (the search window's clip, a formation range, ...) is chosen here:
each candidate value of one dotted scenario field is run on the same validation episodes with the
residual policy's starting point (``ZeroResidualController``: the formation of the setting around its
measurement, from random starts, as a policy starts) or a classical controller, and scored by the per-step
match and by the Kalman filter on it.  The lowest Kalman-filtered RMSE wins (the measurement the project
setting's GRU refines).  The test episodes of the reported tables are not touched.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..env import BatchedDepointEnv, load_scenario
from ..env.config import with_step_actions
from ..env.settings import DEFAULT_SETTING, merged_overrides, scenario_layers
from ..errors import UserInputError
from ..evaluation import seeds
from ..evaluation.compare import Condition, compare
from ..evaluation.conditions import CLASSICAL
from ..evaluation.controllers import ZeroResidualController


def select_value(scenario, field: str, values: list, episodes: int = 200, controller: str = "formation",
                 n_uavs: int | None = None, overrides: dict | None = None) -> list[dict]:
    """Rows {value, match_rmse_deg, kalman_rmse_deg, best} of each candidate value on validation episodes."""
    if not values:
        raise UserInputError("select: give at least one --values entry")
    first = int(seeds.VALIDATION.seeds(episodes)[0])
    out = []
    for value in values:
        cfg = load_scenario(scenario, n_uavs=n_uavs, **{**(overrides or {}), field: value})
        if controller == "formation":
            if cfg.action.mode != "offset":
                raise UserInputError("select --controller formation needs offset actions (e.g. --setting project)")
            env = BatchedDepointEnv(cfg, num_envs=min(100, episodes))
            ctl = ZeroResidualController()
        elif controller in CLASSICAL:
            env = BatchedDepointEnv(with_step_actions(cfg), num_envs=min(100, episodes))
            ctl = CLASSICAL[controller](env)
        else:
            raise UserInputError(f"select --controller {controller!r}; allowed: formation, {', '.join(CLASSICAL)}")
        rows, per_episode, _ = compare([Condition(controller, str(value), ctl, env)], episodes, first)
        by = {r["controller"]: r for r in rows}
        kal = by.get(f"{controller}_kalman") or by.get(f"{controller}_filtered")
        out.append({"value": value, "match_rmse_deg": by[controller]["mean_rmse_deg"],
                    "kalman_rmse_deg": kal["mean_rmse_deg"],
                    "episodes_over_0p2deg": int(np.sum(per_episode[kal["controller"]] > 0.2))})
    best = min(range(len(out)), key=lambda i: out[i]["kalman_rmse_deg"])
    for i, row in enumerate(out):
        row["best"] = i == best
    return out


def cmd_select(args) -> int:
    overrides = merged_overrides(scenario_layers(args.setting))
    rows = select_value(args.env, args.field, [_value(v) for v in args.values], args.episodes, args.controller,
                        args.n_uavs, overrides)
    print(f"{args.field} on {args.episodes} validation episodes ({args.controller}, setting {args.setting}):")
    print(f"{'value':>10} {'match RMSE':>11} {'Kalman RMSE':>12} {'episodes > 0.2 deg':>19}")
    for r in rows:
        print(f"{str(r['value']):>10} {r['match_rmse_deg']:>11.4f} {r['kalman_rmse_deg']:>12.4f} "
              f"{r['episodes_over_0p2deg']:>19d}{'   <- best' if r['best'] else ''}")
    if args.out:
        Path(args.out).write_text(json.dumps({"field": args.field, "split": "validation", "episodes": args.episodes,
                                              "controller": args.controller, "setting": args.setting,
                                              "rows": rows}, indent=2))
    return 0


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def add_select_parser(sub) -> None:
    s = sub.add_parser("select", help="choose one scenario field's value on validation episodes")
    s.add_argument("--env", required=True, help="scenario YAML")
    s.add_argument("--field", required=True, help="dotted scenario field, e.g. estimator.prior_limit_deg")
    s.add_argument("--values", nargs="+", required=True, help="candidate values (JSON: 1.5, null, true, ...)")
    s.add_argument("--episodes", type=int, default=200, help="validation episodes per value (default 200)")
    s.add_argument("--controller", default="formation",
                   help="formation (the residual policy's start; default), static, follow or kalman")
    s.add_argument("--n-uavs", type=int, default=None)
    s.add_argument("--setting", choices=["project", "paper"], default=DEFAULT_SETTING)
    s.add_argument("--out", default=None, help="write the rows as JSON to this file")
    s.set_defaults(func=cmd_select)
