"""Trackers of the de-pointing, one batched interface (numpy, vectorised over E episodes and d axes).

Every tracker has ``reset(num_envs)``, ``correct(match_deg, var_deg2)`` (take a step's measurement of the
angle, degrees, with its variance, deg^2), ``predict()`` (the next step's prior), ``update`` (= ``step``:
both), and the estimates ``angle_deg`` / ``angle_var_deg2`` (posterior) and ``prior_angle_deg`` /
``prior_angle_var_deg2`` (prediction), each (E, d).  ``MatchTracker`` feeds one each step's pattern match
with its CRB variance; ``particle.PowerParticleTracker`` reads the raw probe powers instead (``PowersTracker``:
the same interface as ``MatchTracker``, for the env).

Files: ``models`` (linear motion models), ``kalman`` (the Kalman filter of one model), ``imm`` (the IMM
over several), ``match`` (the match feed), ``particle`` (the Bayes filter on the powers), ``registry``
(trackers by name with their tunable parameters).
"""

from .imm import IMMTracker, switching_matrix
from .kalman import GATE_PROBABILITY, LinearKalmanTracker
from .match import MatchTracker, PowersTracker, match_variance_deg2
from .models import LinearModel, constant_velocity, random_acceleration, singer

__all__ = ["GATE_PROBABILITY", "IMMTracker", "LinearKalmanTracker", "LinearModel", "MatchTracker", "PowersTracker",
           "constant_velocity", "match_variance_deg2", "random_acceleration", "singer", "switching_matrix"]
