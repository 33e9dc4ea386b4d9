"""The actor's gate: a learned residual formation acts only as far as it measures better.

The project setting's actor outputs a residual on a classical base formation (``action.base: crb``: the
CRB-optimal formation around the Kalman tracker's prediction).  With a zero residual the policy flies the
Kalman controller's formation, the strongest classical measurement; a residual that TD3 learned from the
reward can still make the measurement worse than that (Table I round 4: 1.02-1.16x the Kalman controller on
8 of 9 rows).  The GRU already has a gate (it replaces the acting estimator only where it measures held-out
episodes better); this is the same rule for the formation: after training, the residual is scaled by each
candidate of ``residual_gate.scales`` on the same **validation** episodes, each flight is scored with two
measurements (the GRU's, and the Kalman tracker's estimate it refines), and the one-standard-error rule
picks among these candidates: the simplest one whose mean RMSE is within one paired standard error of the
best candidate's, so that the Kalman controller (scale 0, the tracker's estimate) is kept unless the
learned formation or measurement is better by more than the validation episodes can tell (50 episodes and
"the lowest mean" picked 0.5 on 4 of 18 seeds that then lost 1-4 % on test, round 5; the rules compared
on a second validation block: ``benchmarks/gate_rule_holdout.py``).  It is chosen for both start protocols
(``STARTS``: the paper's random starts, and in formation).

The choice is written to ``<run>/residual_gate.json`` with the checkpoint it was made for, and applied by
every loader of a run's policy (``run_folder.load_run_policy``: evaluate, export, register; export and register carry
the random-start gate, the protocol the policy trained in).  Test episodes are never
touched.  A run trained on for longer has another checkpoint, so its gate is chosen again.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..argtypes import finite_float, positive_int
from ..config_utils import validate
from ..env import BatchedDepointEnv, load_scenario
from ..errors import UserInputError
from ..evaluation import seeds
from ..evaluation.conditions import PolicyController
from ..evaluation.limits import centred_formation_deg
from ..evaluation.rollout import run_episodes
from .run_folder import (
    GATE_FILE,
    check_not_folder,
    gate_chosen_for,
    load_checkpoint_policy,
    read_run_config,
    resolve_run,
)


def applies(scenario) -> bool:
    """Whether a scenario's actions are a residual on a base formation (the only case with a gate)."""
    return scenario.is_residual()


#: where the UAVs start in the gated episodes: the paper's random starts (the Table I protocol, how the
#: policy trained) or in the CRB formation on the nominal direction (where the classical controllers start;
#: ``depoint evaluate --start formation``).  Each protocol has its own gate: a residual that helps the
#: acquisition from a random start can cost a formation that is already in place.
STARTS = ("random", "formation")
#: how the winner is picked from the paired validation scores: ``one_se`` the simplest candidate whose mean
#: is within one paired standard error of the best (the one-standard-error rule: the classical formation and
#: measurement unless the learned one is better by more than validation can tell); ``best`` the lowest mean
#: (ties: the more learned candidate)
RULES = ("one_se", "best")
EPISODES_FILE = "residual_gate_episodes.csv"
#: mean RMSEs closer than this (deg) are a tie: a GRU that learned nothing reports its anchor, the tracker's
#: estimate, to float32 rounding, and the two must not be told apart by rounding noise
TIE_DEG = 1e-6


def choose_by_rule(candidates, scores, rule: str = "one_se") -> int:
    """Index of the chosen candidate; ``candidates`` in order of simplicity (the classical one first),
    ``scores`` (n_candidates, n_episodes) the per-episode RMSEs of the same (paired) episodes."""
    scores = np.asarray(scores, float)
    means = scores.mean(axis=1)
    # the lowest mean; among ties (TIE_DEG) the later candidate (the actor as trained)
    low = means.min()
    best = max(i for i in range(len(candidates)) if means[i] - low <= TIE_DEG)
    if rule == "best":
        return best
    if rule != "one_se":
        raise UserInputError(f"residual_gate.rule {rule!r}: allowed {', '.join(RULES)}")
    n = scores.shape[1]
    for i in range(len(candidates)):  # the simplest (closest to the classical controller) first
        diff = scores[i] - scores[best]
        se = float(diff.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0
        if means[i] - means[best] <= se + TIE_DEG:
            return i
    return best


def score_scales(policy, scenario, scales, episodes: int, num_envs: int = 100, start: str = "random",
                 offset: int = 0) -> tuple[list[tuple[float, str]], np.ndarray, np.ndarray, int]:
    """Fly every candidate scale on the same validation episodes (``offset`` into the validation range) and
    score both measurements of each (``MEASUREMENTS``; the no-GRU ablation has only the tracker's).
    Returns (candidates (scale, measurement) in order of simplicity, their per-episode RMSE (n, episodes),
    the per-episode RMSE of each candidate's match, the first episode seed)."""
    if start not in STARTS:
        raise UserInputError(f"start {start!r}: allowed {', '.join(STARTS)}")
    first = int(seeds.VALIDATION.seeds(episodes, offset)[0])
    candidates, own, match = [], [], []
    trained = policy.residual_scale, policy.estimate_scale
    try:
        policy.estimate_scale = 1.0
        for s in sorted({float(x) for x in scales}):
            policy.residual_scale = s
            # a fresh env per candidate: a tracker with random streams of its own (the particle filter's,
            # drawn per reset) then draws the same ones for every candidate, which stay paired in them too
            env = BatchedDepointEnv(scenario, num_envs=min(num_envs, episodes), seed=first)
            starts = centred_formation_deg(env) if start == "formation" else None  # None: random, as trained
            stats = run_episodes(env, PolicyController(policy, starts), episodes, seed=first, with_crb=False,
                                 with_kalman=True)
            for m, score in (("kalman", stats.kalman_rmse_deg), ("gru", stats.own_rmse_deg)):
                if score is not None:
                    candidates.append((s, m))
                    own.append(score)
                    match.append(stats.rmse_deg)
    finally:
        policy.residual_scale, policy.estimate_scale = trained
    return candidates, np.asarray(own), np.asarray(match), first


def select_scale(policy, scenario, scales, episodes: int, num_envs: int = 100, start: str = "random",
                 rule: str = "one_se", offset: int = 0, scores=None) -> dict:
    """Score every candidate (scale, measurement) on validation episodes; returns the gate record (``scale``
    and ``measurement`` the winner's).  ``scores``: the output of ``score_scales`` where it ran already."""
    candidates, own, match, first = scores or score_scales(policy, scenario, scales, episodes, num_envs, start,
                                                           offset)
    pick = choose_by_rule(candidates, own, rule)
    n = own.shape[1]
    rows = []
    for i, (s, m) in enumerate(candidates):
        diff = own[i] - own[pick]
        rows.append({"scale": s, "measurement": m, "rmse_deg": float(own[i].mean()),
                     "match_rmse_deg": float(np.mean(match[i])),
                     # the paired standard error of this candidate's difference from the chosen one
                     "paired_se_deg": float(diff.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0})
    return {"scale": candidates[pick][0], "measurement": candidates[pick][1], "start": start, "rule": rule,
            "split": "validation", "first_episode_seed": first, "episodes": episodes, "candidates": rows}


def _write_gate(run: Path, record: dict, lines: list[str] | None, quiet: bool) -> None:
    files = [(run / GATE_FILE, json.dumps(record, indent=2))]
    for path in (run / GATE_FILE, run / EPISODES_FILE):
        check_not_folder(path)
    if lines is not None:
        files.insert(0, (run / EPISODES_FILE, "\n".join(lines) + "\n"))
    for path, text in files:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # never a half-written gate
    if not quiet:
        for start, rec in record["by_start"].items():
            cands = ", ".join(f"{r['scale']:g} {r['measurement']}: {r['rmse_deg']:.4f}" for r in rec["candidates"])
            print(f"residual gate ({start} starts): scale {rec['scale']:g}, {rec['measurement']} measurement on "
                  f"{rec['episodes']} validation episodes, rule {rec['rule']} (RMSE deg: {cands})", flush=True)


def rechoose_from_scores(run: Path, checkpoint: Path, rule: str, quiet: bool = False) -> dict:
    """Apply ``rule`` again to the per-episode validation scores the run's gate was chosen from
    (``residual_gate_episodes.csv``, RMSEs to 1e-7 deg), without flying anything; rewrites the gate."""
    import csv

    run = Path(run)
    try:
        record = json.loads((run / GATE_FILE).read_text())
        if record.get("checkpoint") != Path(checkpoint).name or "by_start" not in record:
            raise ValueError("chosen for another checkpoint, or before the per-start gates")
        by: dict[str, dict[tuple[float, str], list[tuple[int, float]]]] = {}
        with (run / EPISODES_FILE).open() as fh:
            for r in csv.DictReader(fh):  # the file's order: the candidates' order of simplicity
                by.setdefault(r["start"], {}).setdefault((float(r["scale"]), r["measurement"]), []).append(
                    (int(r["episode_seed"]), float(r["rmse_deg"])))
        for start, old in record["by_start"].items():
            cands = list(by[start])
            own = np.array([[v for _, v in by[start][c]] for c in cands])
            match = {(c["scale"], c["measurement"]): c["match_rmse_deg"] for c in old["candidates"]}
            first = min(seed for seed, _ in by[start][cands[0]])
            record["by_start"][start] = select_scale(None, None, [], own.shape[1], start=start, rule=rule,
                                                     scores=(cands, own, np.array([match[c] for c in cands]), first))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UserInputError(f"{run}: no stored gate scores to choose from ({exc}); choose the gate by flying the "
                             f"candidates: depoint gate {run}") from None
    record.update(scale=record["by_start"]["random"]["scale"], measurement=record["by_start"]["random"]["measurement"],
                  rule=rule)
    _write_gate(run, record, None, quiet)
    return record


def choose_gate(run: Path, checkpoint: Path, settings=None, quiet: bool = False) -> dict | None:
    """Choose and write ``<run>/residual_gate.json`` for ``checkpoint``, one gate per start protocol
    (``STARTS``); None where no gate applies.  The per-episode scores go to ``residual_gate_episodes.csv``."""
    # lazy: policies.config (pydantic models, ~15 ms): the CLI's parser imports this module
    from ..policies import load_policy_config

    run, checkpoint = Path(run), Path(checkpoint)
    check_not_folder(run / GATE_FILE)  # before any episode is flown
    saved = read_run_config(run / "config.json")
    scenario = load_scenario(saved["scenario"])
    settings = settings or load_policy_config(saved["policy"]).residual_gate
    if not settings.enabled or not applies(scenario):
        return None
    policy = load_checkpoint_policy(checkpoint)
    by_start, lines = {}, [EPISODES_HEADER]
    for start in STARTS:
        scores = score_scales(policy, scenario, settings.scales, settings.episodes, start=start)
        by_start[start] = select_scale(policy, scenario, settings.scales, settings.episodes, start=start,
                                       rule=settings.rule, scores=scores)
        lines += episode_lines(start, scores)
    # the top-level scale is the random-start one (the Table I protocol; files from before by_start hold only it)
    record = {"scale": by_start["random"]["scale"], "measurement": by_start["random"]["measurement"],
              "checkpoint": checkpoint.name, "rule": settings.rule, "episodes": settings.episodes,
              "split": "validation", "by_start": by_start}
    _write_gate(run, record, lines, quiet)
    return record


EPISODES_HEADER = "start,scale,measurement,episode_seed,rmse_deg"


def episode_lines(start: str, scores) -> list[str]:
    """``residual_gate_episodes.csv`` rows of one start protocol's ``score_scales`` output."""
    candidates, own, _, first = scores
    return [f"{start},{s:g},{m},{first + j},{own[i, j]:.7f}" for i, (s, m) in enumerate(candidates)
            for j in range(own.shape[1])]


def ensure_gate(run: Path, checkpoint: Path) -> dict | None:
    """The run's gate for ``checkpoint``, chosen (again) where none was, or where its file predates the
    per-start measurement gates; None where no gate applies."""
    check_not_folder(Path(run) / GATE_FILE)
    if gate_chosen_for(run, checkpoint):
        record = json.loads((Path(run) / GATE_FILE).read_text())
        if all("measurement" in r for r in record.get("by_start", {"random": {}}).values()):
            return record
    return choose_gate(run, checkpoint)


def cmd_gate(args) -> int:
    """``depoint gate RUN``: choose (again) the residual scale of a trained run on validation episodes."""
    # lazy: policies.config (pydantic models, ~15 ms): the CLI's parser imports this module
    from ..policies import load_policy_config
    from ..policies.config import ResidualGateSettings

    ckpt, run = resolve_run(args.run)
    if args.from_scores:
        rechoose_from_scores(run, ckpt, args.rule or "one_se")
        return 0
    settings = load_policy_config(read_run_config(run / "config.json")["policy"]).residual_gate
    changes = {k: v for k, v in (("episodes", args.episodes), ("scales", args.scales), ("rule", args.rule))
               if v is not None}
    settings = validate(ResidualGateSettings, {**settings.model_dump(), **changes, "enabled": True},
                        "depoint gate")
    if choose_gate(run, ckpt, settings) is None:
        raise UserInputError(f"{args.run}: its scenario has no residual formation to gate (needs action.mode "
                             f"offset with a base formation, e.g. --setting project)")
    return 0


def add_gate_parser(sub) -> None:
    g = sub.add_parser("gate", help="choose a trained run's residual-formation scale on validation episodes "
                                    "(train does it at the end; this redoes it, e.g. with other candidates)")
    g.add_argument("run", help="run folder (runs/<name>) or a checkpoint inside one")
    g.add_argument("--episodes", type=positive_int, default=None,
                   help="validation episodes per candidate (default: the policy's residual_gate.episodes)")
    g.add_argument("--scales", type=finite_float(0.0, 1.0), nargs="+", default=None,
                   help="candidate scales in [0, 1] (default: the policy's residual_gate.scales)")
    g.add_argument("--rule", choices=RULES, default=None,
                   help="how the (scale, measurement) candidate is picked (default: the policy's "
                        "residual_gate.rule): one_se the simplest within one paired standard error of the best, "
                        "best the lowest mean")
    g.add_argument("--from-scores", action="store_true",
                   help="fly nothing: apply --rule again to the validation scores the run's gate was chosen from "
                        "(residual_gate_episodes.csv)")
    g.set_defaults(func=cmd_gate)
