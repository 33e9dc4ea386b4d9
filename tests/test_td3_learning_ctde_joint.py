"""Tiny-budget learning test of the ctde_joint structure (per-UAV actors, one shared team critic).
One structure per file keeps each file's runtime under a minute on the 2-core machine."""

from test_td3_learning import train_and_compare


def test_ctde_joint_beats_random_motion(ray_session):
    # ctde_joint learns more slowly and less steadily at this budget than centralized / ctde_local (seeds
    # 0/1/2: 0.30-0.40/0.08/0.11 of random with FAST; with one env at 2 updates per env step, seeds 0/1/2: 0.65/0.85/0.39):
    # a weaker margin here, see docs/algorithm.md.
    train_and_compare("ctde_joint", margin=0.6)
