"""The MLflow run tracker's former home: it lives in ``rllib_depoint/mlflow_tracking.py`` now, below
``experiments/`` (which trains the runs it tracks; issue 23).  These names stay importable from here for
the modules (tune/) and the code that still use this path."""

from ..mlflow_tracking import (  # noqa: F401
    DEFAULT_TRACKING_URI,
    TAG_HOST,
    TAG_PID,
    TAG_PID_START,
    RunTracker,
    _process_start,
    absolute_uri,
    check_tracking_uri,
    prepare_store,
    resolve_tracking_uri,
    tidy_runs,
)
