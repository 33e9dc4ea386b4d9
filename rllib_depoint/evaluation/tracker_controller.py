"""The controller of the tracker baselines (``evaluation.tracker_baselines``): the Kalman controller's formation
on another tracker's prediction.  Its own module so that the scanning formation (``evaluation.bayes_scan``),
which builds on it, and the baselines' tuning, which flies both, import it without a circle."""

from __future__ import annotations

from ..env.batched import BatchedDepointEnv
from ..physics.trackers.registry import READS_POWERS, build_tracker, check_name
from .controllers import KalmanController


class TrackerController(KalmanController):
    """The Kalman controller's formation (the CRB formation on the tracker's prediction) with another
    tracker (``registry.build_tracker``) as its estimator; its own measurement is that tracker's estimate.
    ``bayes_powers`` reads each step's powers, every other tracker the match with its CRB variance."""

    def __init__(self, env: BatchedDepointEnv, tracker: str, params: dict | None = None, seed: int = 0):
        sc = env.scenario
        self.name = check_name(tracker)
        self.params = dict(params or {})
        built = build_tracker(tracker, sc.motion, env.num_envs, self.params, sc.noise, sc.matcher.known_offset,
                              seed)
        super().__init__(env, tracker=built)
        self.own_measurement = ("filtered", f"{tracker} tracker (its own)")
        self._reads_powers = tracker in READS_POWERS

    def _take(self, info: dict, env: BatchedDepointEnv) -> None:
        if self._reads_powers:
            self.filter.take_powers(info["powers_db"], info["positions_deg"], env.pattern)
        else:
            super()._take(info, env)
