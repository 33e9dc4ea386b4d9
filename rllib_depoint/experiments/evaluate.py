"""``depoint evaluate``: a trained policy on test episodes beside the classical baselines and the CRB.

Episodes come from a named seed range (``evaluation/seeds.py``): ``test`` (default) for the reported tables,
``validation`` for anything that is selected or tuned.  The policy acts without exploration noise.  Every
controller meets the same episodes: the same de-pointing trajectories and noise draws per episode seed.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from ..env import BatchedDepointEnv, load_scenario
from ..env.config import with_step_actions
from ..errors import UserInputError
from ..evaluation import seeds
from ..evaluation.compare import Condition, compare, limits
from ..evaluation.conditions import PolicyController, check_baselines, classical_conditions
from ..evaluation.controllers import ZeroResidualController
from ..evaluation.limits import centred_formation_deg
from ..evaluation.tracker_baselines import TRACKER_PARAMS_FILE, TUNE_EPISODES, tracker_parameters
from .plots import plot_formation, plot_formation_on_track, plot_trace
from .report import write_report
from .run_folder import load_run_policy, read_run_config, resolve_run
from .tables import format_rows, markdown_table, write_csv


def evaluate_policy(source: str | Path, episodes: int = 500, out: Path | None = None, num_envs: int = 100,
                    split: str = "test", baselines=("static", "follow", "kalman"),
                    physics_from: str | Path | None = None, start: str = "random",
                    tune_episodes: int = TUNE_EPISODES, learned_filter: str | Path | None = None) -> list[dict]:
    """``physics_from``: a scenario whose beyond-the-paper physics (its ``uav``, ``track`` and ``motion``
    sections, and its name) replaces the trained one's, the rest of the trained scenario kept: e.g. a
    policy trained with the paper's perfect control, evaluated with real UAVs (issue 10).  ``start``:
    where the policy's (and the zero-residual) UAVs start: ``random`` (the paper's) or ``formation`` (in
    the classical controllers' CRB formation around the commanded direction, where they start: every
    condition then starts alike; a real test forms up before the pass, and with speed-limited UAVs on a
    moving track acquisition from a random start takes much of an episode).  ``tune_episodes``: validation
    episodes per candidate where a tracker baseline is tuned.  ``learned_filter``: a ``depoint filter train``
    folder scored as a column (``learned_filter.baseline``: its base's formation, gated on validation)."""
    if start not in ("random", "formation"):
        raise UserInputError(f"start {start!r}: allowed random, formation")
    # lazy: pulls torch (~3 s); a call refused on its arguments exits before paying it
    from ..policies.export import is_policy_folder, load_policy

    seed = int(seeds.split(split).seeds(episodes)[0])
    if is_policy_folder(source):  # an exported policy (e.g. a registered model's artifacts): no pickle
        policy = load_policy(source)
        saved = {"scenario": policy.meta.get("scenario"), "policy": policy.meta["policy"]}
        if saved["scenario"] is None:
            raise UserInputError(f"{str(source)!r}: the exported policy records no scenario to evaluate it on")
    else:
        ckpt, run = resolve_run(source)
        saved = read_run_config(run / "config.json")
        policy = load_run_policy(ckpt, run, start)  # with the run's actor gate for this start (residual_gate.py)
    cfg = load_scenario(saved["scenario"])
    if physics_from is not None:
        other = load_scenario(physics_from)
        cfg = load_scenario({**cfg.model_dump(mode="json"), "name": other.name,
                             **{k: other.model_dump(mode="json")[k] for k in ("uav", "track", "motion")}})
    env = BatchedDepointEnv(cfg, num_envs=min(num_envs, episodes), seed=seed)
    label = f"{cfg.name} {saved['policy'].get('name', 'policy')} ({cfg.geometry.n_uavs} UAVs)"
    if policy.residual_scale != 1.0:  # the actor gate chose a smaller residual on validation episodes
        label += f", residual x{policy.residual_scale:g}"
    if getattr(policy, "estimate_scale", 1.0) != 1.0 and policy.has_estimator:  # the measurement gate
        label += ", tracker's estimate" if policy.estimate_scale == 0 else f", GRU correction x{policy.estimate_scale:g}"
    starts = None
    if start == "formation":
        starts = centred_formation_deg(env)
    conditions = [Condition("policy", label, PolicyController(policy, starts), env)]
    # The classical controllers command displacements, so they run on the same physics and episodes
    # with the paper's step actions whatever action parametrisation the policy was trained with.
    base_env = env
    if cfg.action.mode != "step":
        base_env = BatchedDepointEnv(with_step_actions(cfg), num_envs=env.num_envs, seed=seed)
    # every name and the filter folder checked before anything is tuned or written
    check_baselines(base_env.cfg, baselines)
    checked_filter = gate = None
    if learned_filter is not None:  # checked and gated (on its validation episodes) before anything is tuned
        # lazy: pulls torch (learned filter); only an evaluate with --learned-filter pays for it
        from ..learned_filter.baseline import (
            gate_summary,
            learned_filter_condition,
            load_checked_filter,
            validation_gate,
        )

        checked_filter = load_checked_filter(learned_filter, base_env.cfg)
        gate = validation_gate(learned_filter, *checked_filter, base_env.cfg)
    # tracker baselines: their parameters tuned on validation episodes once and kept beside the run
    # (TRACKER_PARAMS_FILE), so that every test evaluation flies them unchanged
    if is_policy_folder(source):  # no run folder: kept with the outputs
        stored = None if out is None else out / TRACKER_PARAMS_FILE
    else:
        stored = run / TRACKER_PARAMS_FILE
    params = tracker_parameters(base_env.cfg, baselines, stored, tune_episodes)
    if out is not None and stored is not None and stored.is_file() and stored.parent != out:
        out.mkdir(parents=True, exist_ok=True)
        (out / TRACKER_PARAMS_FILE).write_text(stored.read_text())  # beside the summary it produced
    conditions += classical_conditions(base_env, baselines, params)
    if learned_filter is not None:  # the learned filter beside them, in its base's formation, behind its gate
        condition, gate = learned_filter_condition(base_env, learned_filter, checked_filter, gate)
        conditions.append(condition)
        print(gate_summary(gate))
    if cfg.is_residual():
        # the residual policy's own starting point, in its own action space and from the policy's starts: the
        # Kalman controller's formation flown from them (the paired classical controller of a random start)
        act = cfg.action
        base = f"{act.base} formation" + (f", x{act.base_radius_scale:g} radius" if act.base_radius_scale != 1 else "") \
            + (f", turning {act.base_rotation_deg_per_step:g} deg/step" if act.base_rotation_deg_per_step else "")
        # its own env: an env's tracker with random streams of its own (the particle filter's, drawn per reset)
        # then draws for it what it drew for the policy, which stays paired with it in them too
        conditions.append(Condition("formation", f"{cfg.name} zero residual ({cfg.geometry.n_uavs} UAVs, {base})",
                                    ZeroResidualController(starts),
                                    BatchedDepointEnv(cfg, num_envs=env.num_envs, seed=seed)))
    rows, per_episode, traces = compare(conditions, episodes, seed, record=("policy",))
    bounds = limits(base_env)
    print(format_rows(rows))
    print(f"limits: one-step CRB {bounds['one_step_crb_deg']:.4f} deg, Kalman (Riccati) floor "
          f"{bounds['kalman_floor_deg']:.4f} deg")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_csv(rows, out / "summary.csv")
        (out / "summary.md").write_text(markdown_table(rows) + "\n" + ("" if gate is None else
                                                                        f"\n{gate_summary(gate)}\n"))
        if gate is not None:
            # lazy: pulls torch, as above (only with a learned filter)
            from ..learned_filter.baseline import GATE_FILE

            (out / GATE_FILE).write_text(json.dumps({**gate, "folder": str(learned_filter)}, indent=2))
        with (out / "rmse_per_episode.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["episode", "episode_seed", *per_episode])
            for i in range(episodes):
                w.writerow([i, seed + i, *(f"{per_episode[k][i]:.6f}" for k in per_episode)])
        write_report(traces["policy"], cfg.reward.start_step, out, label, split)
        plot_trace(traces["policy"], out / "trace_policy.png", title=label)
        if cfg.geometry.dims == 2:
            plot_formation(traces["policy"], out / "formation.png", title=label)
        if cfg.track is not None:  # the formation against the moving beam (issue 10)
            plot_formation_on_track(traces["policy"], env.scenario, out / "formation_moving.png", title=label)
        (out / "summary.json").write_text(json.dumps(rows, indent=2, default=float))
        (out / "limits.json").write_text(json.dumps({**bounds, "split": split, "first_episode_seed": seed,
                                                     "episodes": episodes}, indent=2))
    return rows
