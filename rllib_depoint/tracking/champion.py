"""The registry's champion rule as a pure function: per-episode scores in, the decision and its reason out.

A candidate version and the champion are scored on the same standard episodes (tracking/registry.py: the
RMSE of the measurement the policy delivers, per episode, degrees).  The alias moves to the candidate only
when the paired difference ``candidate - champion`` has a mean below zero by more than its standard error
(``mean + SE < 0``, ``SE = std(d, ddof=1) / sqrt(n)``): a candidate that is better on average by less
than the episode-to-episode noise of the difference does not displace the champion.  Without a champion
the candidate becomes it.  Nothing here talks to MLflow.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

CHAMPION = "champion"


@dataclass(frozen=True)
class ChampionDecision:
    moves: bool  #: whether the alias moves to the candidate
    reason: str  #: one line saying why, with the figures (degrees)
    candidate_rmse_deg: float  #: the candidate's mean per-episode score
    champion_rmse_deg: float | None = None  #: the champion's, on the same episodes (None: no champion)
    mean_difference_deg: float | None = None  #: mean of candidate - champion per episode
    standard_error_deg: float | None = None  #: its standard error


def _scores(name: str, values: Sequence[float]) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name}: expected a non-empty 1D sequence of per-episode scores, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: per-episode scores must be finite (got {int(np.sum(~np.isfinite(arr)))} "
                         f"non-finite of {arr.size})")
    return arr


def decide(candidate_deg: Sequence[float], champion_deg: Sequence[float] | None = None,
           champion_version: str | None = None, note: str = "") -> ChampionDecision:
    """The decision for a candidate with per-episode scores ``candidate_deg`` against the champion's on the
    same episodes, in the same order (``champion_deg``; None: there is no champion).  ``note`` is appended
    to the reason (e.g. that the champion was re-evaluated).  ``ValueError`` for empty, non-finite or
    unpaired scores, or fewer than 2 episodes to pair (no standard error)."""
    cand = _scores("candidate", candidate_deg)
    mean_c = float(cand.mean())
    if champion_deg is None:
        return ChampionDecision(True, f"no {CHAMPION} yet: version becomes {CHAMPION}", mean_c)
    champ = _scores(CHAMPION, champion_deg)
    if champ.shape != cand.shape:
        raise ValueError(f"candidate and {CHAMPION} must be scored on the same episodes: {cand.size} vs "
                         f"{champ.size} per-episode scores")
    if cand.size < 2:
        raise ValueError("the paired rule needs at least 2 episodes (a standard error)")
    diff = cand - champ
    mean_d = float(diff.mean())
    se = float(diff.std(ddof=1) / math.sqrt(diff.size))
    moves = mean_d + se < 0.0
    who = f"{CHAMPION} v{champion_version}" if champion_version is not None else CHAMPION
    figures = (f"RMSE {mean_c:.5f} deg vs {who}'s {float(champ.mean()):.5f} deg on the same {diff.size} "
               f"episodes, paired difference {mean_d:+.5f} +- {se:.5f} deg (SE)")
    if moves:
        reason = f"{figures}: below zero by more than its SE{note}: {CHAMPION} moves"
    else:
        reason = (f"{figures}: is not better than {who}'s (needs difference + SE < 0){note}: kept without the "
                  f"{CHAMPION} alias")
    return ChampionDecision(moves, reason, mean_c, float(champ.mean()), mean_d, se)


def format_scores(scores: Sequence[float]) -> str:
    """Per-episode scores as a tag value (comma-separated, 6 significant digits: ~8 characters each)."""
    return ",".join(f"{float(s):.6g}" for s in scores)


def parse_scores(text: str | None) -> list[float] | None:
    """The scores of ``format_scores``; None for a missing or unreadable tag (then score again)."""
    if not text:
        return None
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        return None
    return values if values and all(math.isfinite(v) for v in values) else None
