"""Evaluate the classical controllers (static CRB-optimal formation, follow, Kalman, random motion) on a
scenario, each also scored by a Kalman filter on its matches, beside the scenario's analytic limits."""

from __future__ import annotations

import json
from pathlib import Path

from ..env import BatchedDepointEnv, ScenarioConfig
from ..env.config import with_step_actions
from ..evaluation import seeds
from ..evaluation.compare import compare, limits
from ..evaluation.conditions import classical_conditions
from .plots import plot_error_cdf, plot_trace
from .report import write_report
from .tables import format_rows, markdown_table, write_csv


def evaluate_controllers(cfg: ScenarioConfig, controllers: list[str], episodes: int, out: Path | None,
                         num_envs: int = 100, split: str = "test") -> list[dict]:
    """Run each controller on the same episodes of ``split``; print the Table I rows; write files into
    ``out``."""
    seed = int(seeds.split(split).seeds(episodes)[0])
    # the classical controllers command displacements: the paper's step actions, whatever the YAML says
    cfg = with_step_actions(cfg)
    env = BatchedDepointEnv(cfg, num_envs=min(num_envs, episodes), seed=seed)
    conditions = classical_conditions(env, controllers)
    rows, _, traces = compare(conditions, episodes, seed, record=tuple(controllers))
    bounds = limits(env)
    print(format_rows(rows))
    print(f"limits: one-step CRB {bounds['one_step_crb_deg']:.4f} deg, Kalman (Riccati) floor "
          f"{bounds['kalman_floor_deg']:.4f} deg")
    if out is not None:
        for name, trace in traces.items():
            plot_trace(trace, out / f"trace_{name}.png", title=f"{cfg.name}: {name}, {split} episode 0")
            (out / name).mkdir()
            write_report(trace, cfg.reward.start_step, out / name, f"{cfg.name} {name}", split)
        write_csv(rows, out / "baseline.csv")
        (out / "baseline.md").write_text(markdown_table(rows) + "\n")
        (out / "scenario.json").write_text(json.dumps(cfg.model_dump(), indent=2))
        (out / "limits.json").write_text(json.dumps({**bounds, "split": split, "first_episode_seed": seed,
                                                     "episodes": episodes}, indent=2))
        plot_error_cdf({k: (t["estimate_deg"] - t["true_deg"])[..., 0] for k, t in traces.items()},
                       out / "error_cdf.png", title=cfg.name)
    return rows
