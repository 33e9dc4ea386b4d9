"""Experiment tracking (MLflow)."""

from .mlflow_tracking import DEFAULT_TRACKING_URI, RunTracker, check_tracking_uri, tidy_runs

__all__ = ["DEFAULT_TRACKING_URI", "RunTracker", "check_tracking_uri", "tidy_runs"]
