"""Evaluate the classical controllers (static CRB-optimal formation, random motion) on a scenario."""

from __future__ import annotations

import json
from pathlib import Path

from ..env import BatchedDepointEnv, ScenarioConfig
from ..env.config import with_step_actions
from ..evaluation import seeds
from ..evaluation.controllers import FollowController, RandomController, StaticController
from ..evaluation.rollout import run_episodes
from .plots import plot_error_cdf, plot_trace
from .report import write_report
from .tables import format_rows, markdown_table, write_csv

CONTROLLERS = {"static": StaticController, "follow": FollowController, "random": RandomController}


def evaluate_controllers(cfg: ScenarioConfig, controllers: list[str], episodes: int, out: Path | None,
                         num_envs: int = 100, split: str = "test") -> list[dict]:
    """Run each controller on the same episodes of ``split``; print the Table I rows; write files into
    ``out``."""
    seed = int(seeds.split(split).seeds(episodes)[0])
    # the classical controllers command displacements: the paper's step actions, whatever the YAML says
    cfg = with_step_actions(cfg)
    env = BatchedDepointEnv(cfg, num_envs=min(num_envs, episodes), seed=seed)
    rows, errors = [], {}
    for name in controllers:
        ctl = CONTROLLERS[name](env)
        stats, trace = run_episodes(env, ctl, episodes, seed=seed, record=True)
        row = {"condition": f"{cfg.name} {name} ({cfg.geometry.n_uavs} sensors)", **stats.row()}
        rows.append(row)
        errors[name] = trace["estimate_deg"] - trace["true_deg"]
        if out is not None:
            plot_trace(trace, out / f"trace_{name}.png", title=f"{cfg.name}: {name}, test episode 0")
            (out / name).mkdir()
            write_report(trace, cfg.reward.start_step, out / name, f"{cfg.name} {name}")
    print(format_rows(rows))
    if out is not None:
        write_csv(rows, out / "baseline.csv")
        (out / "baseline.md").write_text(markdown_table(rows) + "\n")
        (out / "scenario.json").write_text(json.dumps(cfg.model_dump(), indent=2))
        plot_error_cdf({k: v[..., 0] for k, v in errors.items()}, out / "error_cdf.png", title=cfg.name)
    return rows
