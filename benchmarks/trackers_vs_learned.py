"""The trackers a tracking engineer builds (physics/trackers) against the learned measurement (issue 19).

For each row, every tracker flies the Kalman controller's formation (the CRB formation on its own
prediction), so that only the estimator differs; its parameters are tuned on validation episodes
(``tune_tracker``, kept in ``<out>/tracker_params_<row>.json``) and it is scored on the standard test
episodes (seeds 10,000,000 on, the ones Table I and the beyond table use; steps >= 50), every tracker on
the same episodes.  The learned figures are the docs' (docs/results/beyond_paper.md, table1.md).

Stages, so that each run stays short on a shared box: ``--stage tune`` tunes the trackers that have no
stored parameters yet, ``--stage test`` scores them (per-episode RMSEs into ``<out>/scores_<row>.json``),
``--stage report`` prints the table of everything scored so far.

    python benchmarks/trackers_vs_learned.py --rows land_1d --stage tune --tune-episodes 50
    python benchmarks/trackers_vs_learned.py --rows land_1d --stage test --test-episodes 200
    python benchmarks/trackers_vs_learned.py --stage report
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rllib_depoint.env import load_scenario
from rllib_depoint.env.config import with_step_actions
from rllib_depoint.evaluation.tracker_baselines import limit_params, score_tracker, tracker_parameters
from rllib_depoint.physics.trackers.registry import LIMITS, NAMES

CONFIGS = Path(__file__).resolve().parents[1] / "rllib_depoint" / "configs" / "env"


@dataclass(frozen=True)
class Row:
    label: str
    env: str
    n_uavs: int
    #: the learned measurement (GRU) and the Kalman controller as the docs report them
    learned_deg: float
    learned_source: str
    docs_kalman_deg: float
    overrides: dict = field(default_factory=dict)
    #: the Bayes filter's particles at test where its default (1000) is too few for the row's state (2D)
    bayes_particles: int | None = None


ROWS = {
    "land_1d": Row("Land vehicle (turns, bumps), 1D dish, 2 UAVs", "land_1d", 2, 0.0236,
                   "beyond_paper.md, GRU, 3 seeds x 50 test episodes", 0.0369),
    # the fast matcher returns the grid search's point (checked: the Kalman controller's per-episode RMSEs
    # are identical on 50 test episodes x 300 steps), 3.3x faster than the ship YAML's grid matcher
    "ship_2d": Row("Ship, sea state 5, 2D dish, 3 UAVs", "ship_2d", 3, 0.0847,
                   "beyond_paper.md, GRU, 3 seeds x 50 test episodes", 0.1010, {"estimator.matcher": "fast"}),
    "2d_2uav": Row("2D dish, 2 UAVs, unknown level (Table I 2D 2UAVs)", "parabolic_2d", 2, 0.4924,
                   "table1.md, GRU, formation starts, 3 seeds x 200 test episodes", 0.7454),
    "leo_2d": Row("LEO 550 km zenith pass, 2D dish, 3 UAVs at 200 m", "leo_550_dish", 3, 0.1004,
                  "beyond_paper.md, GRU, 3 seeds x 50 test episodes", 0.0659),
    "real_uav_1d": Row("Real UAVs (limits, RTK, gusts, 1 m), 1D dish, 2 UAVs", "real_uav_1d", 2, 0.0258,
                       "beyond_paper.md, GRU (retrained), 3 seeds x 50 test episodes", 0.0256),
    "esa_2d": Row("ESA 24x24 scanned -50..+50 deg, 3 UAVs at 50 m", "esa_scan_2d", 3, 0.0610,
                  "beyond_paper.md, GRU, 3 seeds x 50 test episodes", 0.0607),
    "2d_2uav_cal": Row("2D dish, 2 UAVs, calibrated level (Table I 2D 2UAVs, calibrated)", "parabolic_2d", 2,
                       0.0555, "table1.md, GRU, formation starts, 3 seeds x 200 test episodes", 0.0555,
                       {"estimator.gain_offset": "calibrated"}),
    # the Table I rows whose one-step match is already well determined (2 probes in 1D, 3-4 in 2D): the
    # learned figures are table1.md's formation starts, where every seed's gate kept the Kalman controller
    "1d_parabolic": Row("1D dish, 2 UAVs (Table I 1D UAVs, Parabolic)", "parabolic_1d", 2, 0.0226,
                        "table1.md, gated policy, formation starts, 3 seeds x 200 test episodes", 0.0226),
    "1d_ula": Row("1D ULA, 2 UAVs (Table I 1D UAVs ULA)", "ula_1d", 2, 0.0388,
                  "table1.md, gated policy, formation starts, 3 seeds x 200 test episodes", 0.0388),
    "2d_3uav": Row("2D dish, 3 UAVs (Table I 2D 3UAVs, also its no-Δθ and Dec* rows)", "parabolic_2d", 3, 0.0359,
                   "table1.md, gated policy, formation starts, 3 seeds x 200 test episodes", 0.0359,
                   bayes_particles=4000),
    "2d_4uav": Row("2D dish, 4 UAVs (Table I 2D 4UAVs, also its Dec* rows)", "parabolic_2d", 4, 0.0322,
                   "table1.md, gated policy, formation starts, 3 seeds x 200 test episodes", 0.0322,
                   bayes_particles=4000),
}


#: each row's model-based limit (a column, not a competitor): a Bayes filter given the scenario's true
#: dynamics; for the ambiguous 2D row the particle filter on the raw powers already there
#: (2d_2uav: the Bayes filter in the scanning formation, benchmarks/bayes_powers_2d.py, a specialist row)
LIMIT_OF = {"land_1d": "vehicle_imm", "ship_2d": "ship_oscillators", "2d_2uav": "bayes_scan",
            "2d_2uav_cal": "bayes_powers", "1d_parabolic": "bayes_powers", "1d_ula": "bayes_powers",
            "2d_3uav": "bayes_powers", "2d_4uav": "bayes_powers"}


#: rows flown in another formation than the Kalman controller's (scored by benchmarks/bayes_powers_2d.py)
SPECIALISTS = ("bayes_scan",)


def config(row: Row):
    """The row's scenario in the project setting with step actions (what ``depoint evaluate`` flies the
    classical controllers on)."""
    return with_step_actions(load_scenario(CONFIGS / f"{row.env}.yaml", setting="project", n_uavs=row.n_uavs,
                                           **row.overrides))


def tune(key: str, trackers, episodes: int, out: Path) -> None:
    t = time.time()
    params = tracker_parameters(config(ROWS[key]), trackers, out / f"tracker_params_{key}.json", episodes)
    print(f"{key}: tuned on {episodes} validation episodes in {time.time() - t:.0f} s: {params}", flush=True)


def test(key: str, trackers, episodes: int, out: Path) -> None:
    cfg = config(ROWS[key])
    stored = out / f"tracker_params_{key}.json"
    params = tracker_parameters(cfg, trackers, stored) if stored.is_file() else {}
    scores_file = out / f"scores_{key}.json"
    scores = json.loads(scores_file.read_text()) if scores_file.is_file() else {}
    for name in trackers:
        if name in LIMITS:  # given the scenario's own dynamics, nothing tuned
            params[name] = limit_params(cfg)
        elif name != "kalman" and name not in params:
            print(f"{key}: {name} has no tuned parameters (run --stage tune first)")
            continue
        if name == "bayes_powers" and ROWS[key].bayes_particles:  # tuned at 1000, scored at the row's count
            params[name] = {**params[name], "n_particles": ROWS[key].bayes_particles}
        t = time.time()
        rmse = score_tracker(cfg, name, params.get(name), episodes, split="test")
        wall = time.time() - t
        scores[name] = {"params": {} if name in LIMITS else params.get(name, {}), "episodes": episodes, "wall_s": round(wall, 1),
                        "per_episode_rmse_deg": [round(float(x), 6) for x in rmse]}
        print(f"{key}: {name:13s} {rmse.mean():.4f} deg over {episodes} test episodes ({wall:.0f} s)", flush=True)
        scores_file.write_text(json.dumps(scores, indent=1))


def _ratio(value: float, limit: float | None) -> str:
    """``value`` over the row's model-based limit (how close a measurement comes to it; – if not run)."""
    return f"{value / limit:.2f}" if limit else "–"


def _common_means(x: np.ndarray, lim: np.ndarray | None) -> tuple[float, float | None]:
    """The means of ``x`` and of the limit ``lim`` over the episodes both were scored on (the first ones: both
    count from the test split's start), so that a limit scored on fewer episodes is compared on the same draws."""
    if lim is None:
        return float(x.mean()), None
    n = min(x.size, lim.size)
    return float(x[:n].mean()), float(lim[:n].mean())


def report(out: Path) -> str:
    lines = ["| row | tracker | tuned parameters | test episodes | mean RMSE (deg) | ± s.e. | vs Kalman (paired) | "
             "vs learned | vs model-based limit |", "|---|---|---|---|---|---|---|---|---|"]
    for key, row in ROWS.items():
        f = out / f"scores_{key}.json"
        if not f.is_file():
            continue
        scores = json.loads(f.read_text())
        base = np.array(scores["kalman"]["per_episode_rmse_deg"]) if "kalman" in scores else None
        lim_name = LIMIT_OF.get(key)
        lim = np.array(scores[lim_name]["per_episode_rmse_deg"]) if lim_name in scores else None
        limit = lim.mean() if lim is not None else None
        for name in [n for n in NAMES + LIMITS + SPECIALISTS if n in scores]:
            s = scores[name]
            x = np.array(s["per_episode_rmse_deg"])
            paired = "–"
            if base is not None and base.size >= x.size and name != "kalman":
                # per-episode differences on the same draws (paired); a tracker scored on fewer test episodes is
                # compared on the Kalman controller's first as many (the same seeds: both count from the split's start)
                b = base[:x.size]
                d = (x - b) / b.mean()
                paired = f"{100 * d.mean():+.1f} % ± {100 * d.std(ddof=1) / np.sqrt(d.size):.1f}"
            p = ", ".join(f"{k} {v}" for k, v in s["params"].items()) or "–"
            if name in LIMITS:
                p = "the scenario's own dynamics (model-based limit)"
            if name in SPECIALISTS:
                p += " (scanning formation: the pair rotating about the prediction)"
            lines.append(f"| {row.label} | {name} | {p} | {x.size} | {x.mean():.4f} | "
                         f"{x.std(ddof=1) / np.sqrt(x.size):.4f} | {paired} | {x.mean() / row.learned_deg:.2f} | "
                         f"{_ratio(*_common_means(x, lim))} |")
        lines.append(f"| {row.label} | learned (GRU), {row.learned_source} | – | – | {row.learned_deg:.4f} | – | – | "
                     f"1.00 | {_ratio(row.learned_deg, limit)} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", nargs="*", choices=list(ROWS), default=list(ROWS))
    ap.add_argument("--trackers", nargs="*", choices=list(NAMES + LIMITS), default=list(NAMES),
                    help="the model-based limits (LIMITS, e.g. vehicle_imm) by name: not run by default")
    ap.add_argument("--stage", choices=["tune", "test", "report"], default="report")
    ap.add_argument("--tune-episodes", type=int, default=50)
    ap.add_argument("--test-episodes", type=int, default=200)
    ap.add_argument("--out", type=Path, default=Path("docs/results/trackers"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    t = time.time()
    for key in args.rows if args.stage != "report" else []:
        (tune if args.stage == "tune" else test)(key, args.trackers, getattr(args, f"{args.stage}_episodes"),
                                                 args.out)
    if args.stage == "report":
        print(report(args.out))
    print(f"wall time {time.time() - t:.0f} s")


if __name__ == "__main__":
    main()
