"""Reference levels for learning curves: what the classical controllers measure on the same scenario.

A learning curve that stays flat says little by itself; drawn against the static sensors, the follow
controller and the Kalman tracker on the same physics, it says whether the training has anything left to
gain.  Scored on validation episodes (never the test episodes of the reported tables).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..env import BatchedDepointEnv, ScenarioConfig
from ..env.config import with_step_actions
from ..evaluation import seeds
from ..evaluation.compare import compare, limits
from ..evaluation.conditions import classical_conditions

REFERENCES_FILE = "references.json"
#: reference level -> (row key of evaluation.compare, label)
LEVELS = {"static": ("static", "static sensors"), "follow": ("follow", "follow (match)"),
          "kalman": ("kalman_filtered", "Kalman tracker")}


def reference_levels(cfg: ScenarioConfig, episodes: int = 20) -> dict[str, float]:
    """Validation RMSE (degrees) of the classical controllers on ``cfg``'s physics, and the Kalman floor."""
    env = BatchedDepointEnv(with_step_actions(cfg), num_envs=episodes)
    rows, _, _ = compare(classical_conditions(env, ("static", "follow", "kalman")), episodes,
                         int(seeds.VALIDATION.start))
    by = {r["controller"]: r["mean_rmse_deg"] for r in rows}
    out = {name: float(by[key]) for name, (key, _) in LEVELS.items() if key in by}
    out["floor"] = limits(env)["kalman_floor_deg"]
    out["episodes"] = episodes
    return out


def run_references(run: Path, cfg: ScenarioConfig) -> dict[str, float]:
    """The run folder's reference levels, computed once and kept in ``references.json``."""
    path = Path(run) / REFERENCES_FILE
    if path.is_file():
        try:
            return json.loads(path.read_text())
        except ValueError:
            pass  # a damaged file: compute again
    refs = reference_levels(cfg)
    path.write_text(json.dumps(refs, indent=2))
    return refs
