"""Experiment tracking (MLflow)."""

from .mlflow_tracking import DEFAULT_TRACKING_URI, RunTracker

__all__ = ["DEFAULT_TRACKING_URI", "RunTracker"]
