"""The learned filter's gate rule (``learned_filter.evaluate.beats``): a mean gain carried by one episode
(the base losing lock once) is not a gain; a gain on most episodes is."""

import numpy as np

from rllib_depoint.learned_filter.evaluate import beats, paired


def test_one_episode_gain_is_refused_although_the_mean_clears_one_se():
    rng = np.random.default_rng(0)
    base = 0.082 + 0.003 * rng.standard_normal(30)
    # on the ordinary episodes no better than the base, within noise (a single outlier of size x among
    # exact ties makes the mean -x/n and its SE x/n: the noise around it decides either way)
    learned = base + 0.003 * rng.standard_normal(30)
    learned -= (learned - base).mean() + 1e-4
    base[7], learned[7] = 7.5, 2.9  # the base lost lock once; the correction softened it
    whole = paired(learned, base)
    assert whole["diff_deg"] < -whole["paired_se_deg"]  # the old rule alone would take the learned filter
    r = beats(learned, base)
    assert not r["beats"]
    assert r["diff_without_best_episode_deg"] > -r["paired_se_without_best_episode_deg"]


def test_a_gain_on_most_episodes_is_taken_with_or_without_an_outlier():
    rng = np.random.default_rng(1)
    base = 0.082 + 0.003 * rng.standard_normal(30)
    learned = base - 0.002 + 0.0005 * rng.standard_normal(30)
    assert beats(learned, base)["beats"]
    base[3] = 7.5  # the same filter, the base also losing lock once: still a gain without that episode
    r = beats(learned, base)
    assert r["beats"] and r["diff_without_best_episode_deg"] < -r["paired_se_without_best_episode_deg"]


def test_no_gain_is_not_taken():
    base = np.linspace(0.08, 0.09, 20)
    assert not beats(base, base)["beats"] and not beats(base + 0.001, base)["beats"]
