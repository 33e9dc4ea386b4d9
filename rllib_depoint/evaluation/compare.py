"""Every controller and measurement of a scenario on the same episodes, as Table I rows.

A *condition* is a controller on an env (the policy on its own action space, the classical controllers
on the paper's step actions).  All conditions run the same episode seeds, so they meet the same
de-pointing trajectories and noise draws (``BatchedDepointEnv``), and each is scored three ways where
it applies:

* ``<key>``: the per-step pattern match with the controller's formation (paper IV-A, the reward's |Δθ|);
* ``<key>_<own>``: the controller's own measurement (the policy's GRU, the Kalman controller's filter);
* ``<key>_kalman``: a Kalman filter run on the controller's matches (``physics.kalman``), the classical
  optimum for this motion model, which a learned measurement has to beat.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..env.batched import BatchedDepointEnv
from .limits import kalman_floor_deg, one_step_crb_axis_var_deg2
from .rollout import run_episodes


@dataclass
class Condition:
    key: str
    label: str
    controller: Any
    env: BatchedDepointEnv
    #: score a Kalman filter on this controller's matches (off where its own measurement is that filter)
    kalman: bool = True


def _scored(row: dict, prefix: str, key: str, label: str) -> dict:
    return {**row, "condition": label, "controller": key, "mean_rmse_deg": row[f"{prefix}_mean_rmse_deg"],
            "min_rmse_deg": row[f"{prefix}_min_rmse_deg"], "max_rmse_deg": row[f"{prefix}_max_rmse_deg"]}


def compare(conditions: list[Condition], episodes: int, seed: int, record: tuple[str, ...] = ()):
    """Run every condition on episodes ``seed .. seed + episodes - 1``.

    Returns (rows, per-episode RMSE by row key, traces of the conditions named in ``record``).
    """
    rows, per_episode, traces = [], {}, {}
    for c in conditions:
        result = run_episodes(c.env, c.controller, episodes, seed=seed, record=c.key in record,
                              with_kalman=c.kalman)
        stats, trace = result if c.key in record else (result, None)
        row = {"condition": c.label, "controller": c.key, **stats.row()}
        rows.append(row)
        per_episode[c.key] = stats.rmse_deg
        if stats.own_rmse_deg is not None:
            own = getattr(c.controller, "own_measurement", ("own", "own measurement"))
            key = f"{c.key}_{own[0]}"
            rows.append(_scored(row, "own", key, f"{c.label}, {own[1]}"))
            per_episode[key] = stats.own_rmse_deg
        if stats.kalman_rmse_deg is not None:
            key = f"{c.key}_kalman"
            # (run_episodes' tracker column: the env's own tracker where it is not the Kalman filter)
            tracker = ("Bayes filter on its powers" if c.env.tracker_kind == "bayes_powers"
                       else "Kalman filter on its match")
            rows.append(_scored(row, "kalman", key, f"{c.label}, {tracker}"))
            per_episode[key] = stats.kalman_rmse_deg
        if trace is not None:
            traces[c.key] = trace
    return rows, per_episode, traces


def limits(env: BatchedDepointEnv) -> dict[str, float]:
    """The scenario's analytic limits (degrees): one step's CRB with the formation on the beam, and the
    Riccati floor of a Kalman tracker fed such steps."""
    return {"one_step_crb_deg": float(np.sqrt(one_step_crb_axis_var_deg2(env).sum())),
            "kalman_floor_deg": kalman_floor_deg(env)}
