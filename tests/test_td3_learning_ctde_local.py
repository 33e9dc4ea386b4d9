"""Tiny-budget learning test of the ctde_local structure (per-UAV actors, one shared team critic).
One structure per file keeps each file's runtime under a minute on the 2-core machine."""

from test_td3_learning import train_and_compare


def test_ctde_local_beats_random_motion(ray_session):
    train_and_compare("ctde_local")
