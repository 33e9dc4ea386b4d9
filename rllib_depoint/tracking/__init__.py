"""Experiment tracking (MLflow): the model registry; the run tracker is ``rllib_depoint.mlflow_tracking``
(below experiments/, which uses it), its names importable from here too."""

from ..mlflow_tracking import DEFAULT_TRACKING_URI, RunTracker, check_tracking_uri, tidy_runs

__all__ = ["DEFAULT_TRACKING_URI", "RunTracker", "check_tracking_uri", "tidy_runs"]
