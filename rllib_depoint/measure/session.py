"""``MeasurementSession``: the measurement chain for flight software, one call per step.

    mp = load_measuring_policy("runs/parabolic_1d_centralized_s0")    # or models:/<name>@champion
    session = MeasurementSession(mp)
    estimate_deg, next_positions_deg = session.step(positions_deg, powers_db)

Each call takes where the UAVs were when they measured (N, d) degrees off the commanded direction (a 1D
formation may be given as (N,)) and the probes' powers (N,) dB; it answers the de-pointing the policy
delivers (d,) degrees (its GRU's, or the tracker's estimate where its gate chose that) and where the policy
sends the UAVs next (N, d) degrees.  ``backend="onnx"`` runs the policy through its ONNX graph.  The chain is ``chain.MeasurementChain``, the one ``depoint measure``
and ``depoint evaluate`` run, with its state (the tracker, the observation history) kept between calls.

``learned_filter=DIR`` (a trained filter whose gate ``depoint filter export DIR`` chose) measures with the
filter instead (``learned.LearnedFilterChain``, ``depoint measure --learned-filter``'s): the estimate is the
filter's where its gate chose it, else the Kalman tracker's (``session.estimator`` says which and why), the
next positions the Kalman controller's formation, and a step whose positions are not the previous
suggestion (within ``learned.FORMATION_TOL_DEG``) is refused.  ``policy`` may then be None (the filter's
scenario); a policy given only names the scenario, which must be the filter's.
"""

from __future__ import annotations

import numpy as np

from ..errors import UserInputError
from .chain import MeasurementChain, MeasuringPolicy
from .learned import LearnedFilterChain, MeasuringFilter, filter_measuring_policy, scenario_of_filter
from .onnx_policy import OnnxPolicy

BACKENDS = ("torch", "onnx")


class MeasurementSession:
    """``backend``: ``torch`` (the ``InferencePolicy``: evaluate's numbers bit for bit) or ``onnx`` (the
    exported graph in onnxruntime: ``onnx_policy.OnnxPolicy``, float32-close); ``acting``: an already built
    acting policy to share between sessions (the server's)."""

    def __init__(self, policy: MeasuringPolicy | None, backend: str = "torch", acting=None, learned_filter=None):
        if backend not in BACKENDS:
            raise UserInputError(f"backend {backend!r}: allowed {', '.join(BACKENDS)}")
        self.estimator = None
        if learned_filter is not None:
            mf = learned_filter
            if not isinstance(mf, MeasuringFilter):
                cfg = policy.cfg if policy is not None else scenario_of_filter(learned_filter)
                mf = MeasuringFilter(learned_filter, cfg, backend)
            policy = filter_measuring_policy(mf)
            self.chain, self.estimator = LearnedFilterChain(mf), mf.estimator()
        elif policy is None:
            raise UserInputError("MeasurementSession needs a policy or a learned_filter")
        self.mp = policy
        g = policy.cfg.geometry
        self.n_uavs, self.dims, self.area_deg = g.n_uavs, g.dims, g.area_halfwidth_deg
        self.steps = 0
        if learned_filter is not None:
            return
        if acting is None:
            if backend == "onnx":
                acting = OnnxPolicy(policy.policy)
            else:
                acting = policy.policy
        self.chain = MeasurementChain(acting, policy.cfg, num_envs=1)

    def _checked(self, positions_deg, powers_db) -> tuple[np.ndarray, np.ndarray]:
        n, d = self.n_uavs, self.dims
        try:
            pos = np.asarray(positions_deg, float)
            pw = np.asarray(powers_db, float)
        except (TypeError, ValueError):
            raise UserInputError("positions_deg and powers_db must be numbers") from None
        if d == 1 and pos.shape == (n,):
            pos = pos[:, None]
        if pos.shape != (n, d):
            raise UserInputError(f"positions_deg has shape {list(pos.shape)}: the policy flies {n} UAVs in {d}D, "
                                 f"expected [{n}, {d}]" + (f" or [{n}]" if d == 1 else ""))
        if pw.shape != (n,):
            raise UserInputError(f"powers_db has shape {list(pw.shape)}: expected [{n}] (one per probe)")
        if not (np.isfinite(pos).all() and np.isfinite(pw).all()):
            raise UserInputError("positions_deg and powers_db must be finite (no NaN: skip a step instead)")
        if (np.abs(pos) > self.area_deg + 1e-9).any():
            raise UserInputError(f"positions_deg {pos.ravel().tolist()}: outside the policy's test area "
                                 f"+-{self.area_deg:g} deg (degrees, not radians)")
        return pos, pw

    def step(self, positions_deg, powers_db) -> tuple[np.ndarray, np.ndarray]:
        """One measurement step: (estimate_deg (d,), next_positions_deg (N, d)); ``UserInputError`` for
        input of the wrong shape, non-finite values or positions outside the test area."""
        pos, pw = self._checked(positions_deg, powers_db)
        r = self.chain.step(pos[None], pw[None])
        self.steps += 1
        return r.estimate_deg[0], r.next_positions_deg[0]
