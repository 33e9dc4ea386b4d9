"""Which actor-gate rule to use, decided on validation episodes alone (issue 11).

For each trained run: the gate is chosen on validation block A (the first ``--episodes`` validation
episodes, ``depoint gate``'s episodes) with the run's policy settings, and every candidate scale is scored
again on block B (the next ``--episodes``, disjoint from A and from every test episode), for both start
protocols.  ``--report`` then applies each rule (the one-standard-error rule on A, the lowest mean on A, and
rounds 5-6's gate: the GRU always, the scale with the lowest mean on A's first 50 episodes) and reports what the chosen candidates (scale, measurement) measure on B against the Kalman controller's own
(scale 0, the tracker's estimate): the rule whose choices measure B better is the one to keep.
Test episodes are not touched.

    python benchmarks/gate_rule_holdout.py RUN [RUN ...]            # block A gate + block B scores
    python benchmarks/gate_rule_holdout.py --report RUN [RUN ...]   # the comparison (reads the csv files)
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

HOLDOUT_FILE = "residual_gate_holdout.csv"


def score_run(run: Path, episodes: int) -> None:
    import torch

    from rllib_depoint.env import load_scenario
    from rllib_depoint.experiments.residual_gate import (
        EPISODES_HEADER,
        STARTS,
        choose_gate,
        episode_lines,
        score_scales,
    )
    from rllib_depoint.experiments.run_folder import load_checkpoint_policy, read_run_config, resolve_run
    from rllib_depoint.policies import load_policy_config

    torch.set_num_threads(1)
    ckpt, run = resolve_run(run)
    saved = read_run_config(run / "config.json")
    settings = load_policy_config(saved["policy"]).residual_gate.model_copy(update={"episodes": episodes})
    if choose_gate(run, ckpt, settings) is None:
        print(f"{run.name}: no residual to gate")
        return
    policy, scenario = load_checkpoint_policy(ckpt), load_scenario(saved["scenario"])
    lines = [EPISODES_HEADER]
    for start in STARTS:
        lines += episode_lines(start, score_scales(policy, scenario, settings.scales, episodes, start=start,
                                                   offset=episodes))
    (run / HOLDOUT_FILE).write_text("\n".join(lines) + "\n")
    print(f"{run.name}: done", flush=True)


def _read(path: Path) -> dict[str, tuple[list[tuple[float, str]], np.ndarray]]:
    by: dict[str, dict[tuple[float, str], list[float]]] = {}
    with path.open() as fh:
        for r in csv.DictReader(fh):  # candidates in the file's order: the gate's order of simplicity
            by.setdefault(r["start"], {}).setdefault((float(r["scale"]), r["measurement"]), []).append(
                float(r["rmse_deg"]))
    return {st: (list(d), np.array(list(d.values()))) for st, d in by.items()}


def _pick(rule: str, cands: list[tuple[float, str]], scores: np.ndarray) -> int:
    from rllib_depoint.experiments.residual_gate import choose_by_rule

    if rule == "kalman_controller":  # no residual, the tracker's estimate: the Kalman controller exactly
        return cands.index((0.0, "kalman"))
    if rule == "rounds_5_6":  # the GRU always, its scale by the lowest mean of 50 episodes
        gru = [i for i, c in enumerate(cands) if c[1] == "gru"] or list(range(len(cands)))
        return gru[choose_by_rule([cands[i] for i in gru], scores[gru, :50], "best")]
    return choose_by_rule(cands, scores, rule)


def report(runs: list[Path]) -> None:
    from rllib_depoint.experiments.residual_gate import EPISODES_FILE, RULES

    names = (*RULES, "rounds_5_6", "kalman_controller")
    totals: dict[tuple[str, str], list[float]] = {(st, r): [] for st in ("random", "formation") for r in names}
    print(f"{'run':26s} {'start':9s} " + " ".join(f"{r:>20s}" for r in names))
    for run in runs:
        a_file, b_file = run / EPISODES_FILE, run / HOLDOUT_FILE
        if not (a_file.is_file() and b_file.is_file()):
            continue
        a, b = _read(a_file), _read(b_file)
        for st in a:
            cands, sa = a[st]
            _, sb = b[st]
            ref = sb[cands.index((0.0, "kalman"))].mean()
            cells = []
            for rule in names:
                i = _pick(rule, cands, sa)
                totals[(st, rule)].append(sb[i].mean() / ref)  # on block B, relative to the Kalman controller
                cells.append(f"{cands[i][0]:g} {cands[i][1]}: {sb[i].mean():.5f}")
            print(f"{run.name:26s} {st:9s} " + " ".join(f"{c:>20s}" for c in cells))
    for st in ("random", "formation"):
        row = {r: v for (s, r), v in totals.items() if s == st and v}
        print(f"{st}: block-B RMSE of the rule's choice / the Kalman controller's (mean over runs, worst run): "
              + ", ".join(f"{r} {np.mean(v):.4f} ({np.max(v):.4f})" for r, v in row.items()))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--episodes", type=int, default=200, help="validation episodes per block (default 200)")
    p.add_argument("--report", action="store_true")
    args = p.parse_args(argv)
    if args.report:
        report(args.runs)
        return 0
    for run in args.runs:
        score_run(run, args.episodes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
