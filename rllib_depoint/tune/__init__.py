"""Ray Tune + Optuna sweeps of the project's RLlib TD3 algorithm (``depoint sweep``, sweep YAML in tune/).

``config`` (the sweep YAML schema, ``load_sweep``), ``space`` (Optuna define-by-run space), ``evaluation``
(the validation metric as RLlib's custom evaluation), ``tracking`` (MLflow parent/trial runs), ``sweep``
(the Tuner, run and resume), ``results`` (trial rows, the best trial, ``--export``), ``report`` (plots and
parameter importances).
"""

from .config import SweepConfig, load_sweep

__all__ = ["SweepConfig", "load_sweep"]
