"""The controllers a comparison flies: the classical ones by name, and a trained policy as a controller.

``depoint evaluate``, the residual gate, the references of a learning curve, the registry and the recorded
flights all fly these same controllers on the same episodes (``evaluation.compare``).
"""

from __future__ import annotations

from ..env.batched import BatchedDepointEnv
from ..errors import UserInputError
from .bayes_scan import scan_controller, scan_label, scan_mismatch
from .compare import Condition
from .controllers import (
    FollowController,
    KalmanController,
    RandomController,
    ScheduledKalmanController,
    StaticController,
)
from .tracker_baselines import (
    FORMATION_BASELINES,
    MODEL_LIMITS,
    TRACKER_BASELINES,
    TrackerController,
    limit_mismatch,
    limit_params,
)

#: the classical controllers, by the name the CLI and the tables use
CLASSICAL = {"static": StaticController, "follow": FollowController, "kalman": KalmanController,
             "random": RandomController,
             # issue 10: the Kalman controller with its formation scheduled on an ESA's steering
             "kalman_scheduled": ScheduledKalmanController}
#: the classical controllers ``depoint evaluate --baselines`` offers (random, kalman_scheduled: ``depoint baseline``)
EVALUATE_CLASSICAL = ("static", "follow", "kalman")
#: every name ``depoint evaluate --baselines`` accepts, from the registries (one list: the CLI's choices)
EVALUATE_BASELINES = (*EVALUATE_CLASSICAL, *TRACKER_BASELINES, *FORMATION_BASELINES, *MODEL_LIMITS)
#: the help of ``depoint evaluate --baselines``, built from the same registries
EVALUATE_BASELINES_HELP = (
    f"classical baselines evaluated on the same episodes (default: static follow kalman); "
    f"{', '.join(TRACKER_BASELINES)}: trackers flown in the Kalman controller's formation, tuned on validation "
    f"episodes once (<run>/tracker_params.json); {', '.join(FORMATION_BASELINES)}: the bayes_powers filter with "
    f"the CRB pair rotating about its prediction (a conical scan; 2D scenarios), its rotation tuned likewise; "
    f"{', '.join(MODEL_LIMITS)}: model-based limits (land vehicle, ship), the scenario's true dynamics, not tuned")


def baseline_mismatch(name: str, cfg) -> str | None:
    """Why baseline ``name`` cannot fly scenario ``cfg`` (None: it can), checked before anything is tuned or
    written, so that a wrong pairing is a message naming the allowed scenarios, not an internal error."""
    if name in MODEL_LIMITS:
        return limit_mismatch(name, cfg)
    if name in FORMATION_BASELINES:
        return scan_mismatch(cfg)
    return None


def check_baselines(cfg, names) -> None:
    """UserInputError for the first of ``names`` that is unknown or cannot fly ``cfg``."""
    for b in names:
        if b not in EVALUATE_BASELINES and b not in CLASSICAL:
            raise UserInputError(f"--baselines {b!r}: unknown; allowed: {', '.join(EVALUATE_BASELINES)}")
        why_not = baseline_mismatch(b, cfg)
        if why_not is not None:
            raise UserInputError(f"--baselines {b}: {why_not}")


class PolicyController:
    """Adapter: a trained ``InferencePolicy`` as an evaluation controller (UAVs start at random)."""

    name = "policy"
    own_measurement = ("gru", "GRU measurement")

    def __init__(self, policy, initial_positions_deg=None):
        self.policy = policy
        self._starts = initial_positions_deg  # None: random starts, as in the paper
        if not policy.has_estimator:
            self.estimate_deg = None  # the no-GRU ablation makes no measurement of its own

    def estimate_deg(self, obs):
        """The policy's GRU measurement of the current de-pointing (E, d), degrees."""
        return self.policy.estimate_deg(obs)

    def initial_positions_deg(self, env):
        return self._starts

    def reset(self, env):
        self.policy.reset(env.num_envs)

    def act(self, obs, env):
        return self.policy.act(obs)


def classical_conditions(env: BatchedDepointEnv, names=("static", "follow", "kalman"),
                         tracker_params: dict[str, dict] | None = None) -> list[Condition]:
    """The classical controllers on an env with step actions, labelled for the tables; a tracker baseline
    (``TRACKER_BASELINES``: the Kalman controller's formation on another tracker) flies with its entry of
    ``tracker_params`` (``evaluation.tracker_baselines.tracker_parameters``: tuned on validation episodes)."""
    n, name = env.cfg.geometry.n_uavs, env.cfg.name
    out = []
    for b in names:
        if b in TRACKER_BASELINES:
            if tracker_params is None or b not in tracker_params:
                raise UserInputError(f"tracker baseline {b!r} has no tuned parameters (tracker_parameters)")
            label = f"{name} {b} tracker in the Kalman formation ({n} sensors)"
            out.append(Condition(b, label, TrackerController(env, b, tracker_params[b]), env, kalman=False))
            continue
        if b in FORMATION_BASELINES:  # the Bayes filter in its scanning formation (evaluation.bayes_scan)
            check_baselines(env.cfg, (b,))
            if tracker_params is None or b not in tracker_params:
                raise UserInputError(f"baseline {b!r} has no tuned parameters (tracker_parameters)")
            label = f"{name} {b}: bayes_powers tracker, formation {scan_label(tracker_params[b])} ({n} sensors)"
            out.append(Condition(b, label, scan_controller(env, tracker_params[b]), env, kalman=False))
            continue
        if b in MODEL_LIMITS:  # the scenario's true dynamics: parameters from the scenario, not tuned
            why_not = limit_mismatch(b, env.cfg)
            if why_not is not None:
                raise UserInputError(f"--baselines {b}: {why_not}")
            label = f"{name} {b} model-based limit in the Kalman formation ({n} sensors)"
            controller = TrackerController(env, b, limit_params(env.cfg))
            out.append(Condition(b, label, controller, env, kalman=False))
            continue
        if b not in CLASSICAL:
            raise UserInputError(f"unknown controller {b!r}; allowed: "
                                 f"{', '.join((*CLASSICAL, *TRACKER_BASELINES, *FORMATION_BASELINES, *MODEL_LIMITS))}")
        # the Kalman controller's own measurement is the filter on its match: no second filter
        out.append(Condition(b, f"{name} {b} ({n} sensors)", CLASSICAL[b](env), env,
                             kalman=b not in ("kalman", "kalman_scheduled")))
    return out
