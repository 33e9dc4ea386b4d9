"""MLflow tracking of training runs: parameters, per-iteration metrics and the run folder's artifacts.

Embedded default: a local sqlite file (``sqlite:///mlflow.db`` in the working directory), so nothing needs
a server; ``MLFLOW_TRACKING_URI`` (or ``--tracking-uri``) points it anywhere else.  ``--no-track`` or
``uri="none"`` switches tracking off.  One MLflow experiment per scenario, one MLflow run per training
run; a resumed training continues its MLflow run (its id is kept in the run folder).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

DEFAULT_TRACKING_URI = "sqlite:///mlflow.db"
_RUN_ID_FILE = "mlflow_run_id"


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v if isinstance(v, (int, float, str, bool)) or v is None else json.dumps(v)
    return out


class RunTracker:
    """Thin MLflow wrapper used by ``depoint train``; every call is a no-op when tracking is off."""

    def __init__(self, uri: str | None, run_dir: Path, experiment: str, params: dict[str, Any]):
        uri = uri or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
        self.enabled = uri.lower() != "none"
        self.run_dir = Path(run_dir)
        if not self.enabled:
            return
        import mlflow

        # quiet the per-run emoji/URL banner and the sqlite migration chatter
        os.environ.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")
        self._mlflow = mlflow
        mlflow.set_tracking_uri(uri)
        mlflow.set_experiment(experiment)
        id_file = self.run_dir / _RUN_ID_FILE
        run_id = id_file.read_text().strip() if id_file.is_file() else None
        self._run = mlflow.start_run(run_id=run_id, run_name=self.run_dir.name)
        id_file.write_text(self._run.info.run_id)
        if run_id is None:
            flat = _flatten(params)
            mlflow.log_params({k: str(v)[:500] for k, v in flat.items()})

    def log_metrics(self, row: dict[str, float], step: int) -> None:
        if self.enabled:
            clean = {k: float(v) for k, v in row.items() if k != "iteration" and v == v}  # drop NaN
            self._mlflow.log_metrics(clean, step=step)

    def log_artifacts(self, *paths: Path) -> None:
        if self.enabled:
            for p in paths:
                if p.is_file():
                    self._mlflow.log_artifact(str(p))

    def close(self, status: str = "FINISHED") -> None:
        if self.enabled:
            self._mlflow.end_run(status=status)
            self.enabled = False
