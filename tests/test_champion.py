"""The registry's champion rule (tracking/champion.py), a pure function of per-episode scores: the alias
moves only when the paired difference candidate - champion is below zero by more than its standard error."""

from __future__ import annotations

import numpy as np
import pytest

from rllib_depoint.tracking.champion import ChampionDecision, decide, format_scores, parse_scores


def test_without_a_champion_the_candidate_becomes_it():
    d = decide([0.03, 0.05])
    assert d == ChampionDecision(True, "no champion yet: version becomes champion", pytest.approx(0.04))


def test_the_same_scores_are_a_tie_and_the_champion_stays():
    s = [0.02, 0.03, 0.05, 0.04]
    d = decide(s, s, champion_version="1")
    assert not d.moves and d.mean_difference_deg == 0.0 and d.standard_error_deg == 0.0
    assert "is not better than champion v1's" in d.reason and "kept without the champion alias" in d.reason


def test_a_consistent_improvement_moves_the_alias():
    champ = np.array([0.05, 0.04, 0.06, 0.05, 0.07])
    d = decide(champ - 0.01, champ, champion_version="3")
    assert d.moves and d.mean_difference_deg == pytest.approx(-0.01) and d.standard_error_deg == pytest.approx(0, abs=1e-12)
    assert "champion moves" in d.reason and "champion v3" in d.reason


def test_a_lower_mean_within_its_standard_error_does_not_move_it():
    # mean difference -0.002, but the per-episode differences scatter by +-0.02: SE ~0.009 > 0.002
    champ = np.full(6, 0.05)
    diff = np.array([0.02, -0.02, 0.018, -0.022, 0.02, -0.028])
    assert diff.mean() == pytest.approx(-0.002)
    d = decide(champ + diff, champ, champion_version="2")
    se = diff.std(ddof=1) / np.sqrt(diff.size)
    assert d.standard_error_deg == pytest.approx(se) and d.mean_difference_deg + se > 0
    assert not d.moves


def test_the_rule_is_mean_plus_se_below_zero_exactly():
    champ = np.zeros(4)
    diff = np.array([-1.0, -3.0, -1.0, -3.0])  # mean -2, std (ddof 1) 1.1547, SE 0.5774: moves
    assert decide(champ + diff, champ).moves
    diff = np.array([1.0, -5.0, 1.0, -5.0])  # mean -2, SE 1.732: moves (mean + SE < 0)
    assert decide(champ + diff, champ).moves
    diff = np.array([3.0, -7.0, 3.0, -7.0])  # mean -2, SE 2.887: stays
    assert not decide(champ + diff, champ).moves
    # the worse candidate never moves it, however consistent
    assert not decide(champ + 0.1, champ).moves


@pytest.mark.parametrize("cand,champ,match", [
    ([0.1, 0.2], [0.1], "same episodes"),
    ([0.1], [0.1], "at least 2 episodes"),
    ([], None, "non-empty"),
    ([0.1, float("nan")], [0.1, 0.1], "finite"),
    ([0.1, 0.1], [0.1, float("inf")], "finite"),
])
def test_unpaired_or_bad_scores_are_refused(cand, champ, match):
    with pytest.raises(ValueError, match=match):
        decide(cand, champ)


def test_scores_round_trip_through_a_tag():
    s = [0.0226123456, 0.0366, 1e-5]
    back = parse_scores(format_scores(s))
    assert back == pytest.approx(s, rel=1e-5)
    assert len(format_scores(np.full(100, 0.0123456))) < 5000  # fits an MLflow tag value
    assert parse_scores(None) is None and parse_scores("") is None and parse_scores("a,b") is None
    assert parse_scores("0.1,nan") is None
