"""MLflow tracking of training runs: parameters, per-iteration metrics and the run folder's artifacts.

Embedded default: a local sqlite file (``sqlite:///mlflow.db`` in the working directory), so nothing needs
a server; ``MLFLOW_TRACKING_URI`` (or ``--tracking-uri``) points it anywhere else.  ``--no-track`` or
``uri="none"`` switches tracking off.  One MLflow experiment per scenario, one MLflow run per training
run; a resumed training continues its MLflow run (its id is kept in the run folder) and does not log
again the iterations it replays after the checkpoint it resumed from.

A run records the driver's host, PID and process start time as tags, so ``depoint runs tidy`` can tell a
RUNNING run whose driver was killed (SIGKILL, the OOM killer) from one that is still training, and mark
it KILLED.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from .errors import UserInputError

DEFAULT_TRACKING_URI = "sqlite:///mlflow.db"
_RUN_ID_FILE = "mlflow_run_id"
_SCHEMES = ("sqlite", "http", "https", "file", "databricks", "postgresql", "mysql", "mssql")
TAG_HOST, TAG_PID, TAG_PID_START = "depoint.host", "depoint.pid", "depoint.pid_start"


def _flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v if isinstance(v, (int, float, str, bool)) or v is None else json.dumps(v)
    return out


def resolve_tracking_uri(uri: str | None) -> str:
    """``--tracking-uri``, else ``$MLFLOW_TRACKING_URI``, else the local sqlite file; "none" means off."""
    return uri or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI


def absolute_uri(uri: str) -> str:
    """A sqlite URI with its path made absolute (processes in other folders, e.g. Ray workers, then find
    the same file); other URIs unchanged."""
    if uri.lower().startswith("sqlite:///"):
        path = uri[len("sqlite:///"):]
        if not path.startswith("/"):
            return "sqlite:///" + str(Path(path).expanduser().resolve())
    return uri


def check_tracking_uri(uri: str | None, timeout_s: float = 5.0) -> str:
    """The resolved URI if MLflow can use it; ``UserInputError`` naming it otherwise (called before a run
    writes anything, so a typo or a server that is down costs nothing)."""
    uri = resolve_tracking_uri(uri)
    if uri.lower() == "none":
        return uri
    scheme = uri.split(":", 1)[0].split("+", 1)[0].lower() if ":" in uri else ""
    if scheme not in _SCHEMES:
        raise UserInputError(f"--tracking-uri / MLFLOW_TRACKING_URI {uri!r}: unsupported scheme {scheme!r}; "
                             f"allowed: sqlite:///<file>, http(s)://<server>, file:///<folder>, none")
    if scheme == "sqlite":
        path = uri.split(":///", 1)[1] if ":///" in uri else ""
        if not path:
            raise UserInputError(f"--tracking-uri {uri!r}: expected sqlite:///<path to a .db file>")
        folder = Path(path).expanduser().resolve().parent
        if not folder.is_dir():
            raise UserInputError(f"--tracking-uri {uri!r}: folder {str(folder)!r} does not exist")
        if not os.access(folder, os.W_OK):
            raise UserInputError(f"--tracking-uri {uri!r}: folder {str(folder)!r} is not writable")
        return uri
    if scheme in ("http", "https"):
        import urllib.error
        import urllib.request

        try:
            with urllib.request.urlopen(uri.rstrip("/") + "/health", timeout=timeout_s) as resp:
                if resp.status != 200:
                    raise OSError(f"HTTP {resp.status}")
        except (OSError, urllib.error.URLError, ValueError) as exc:
            raise UserInputError(f"--tracking-uri {uri!r}: no MLflow server answers there ({exc}); start it "
                                 f"(docs/tracking.md) or use --no-track") from None
    return uri


def _process_start(pid: int) -> float | None:
    try:
        import psutil

        return psutil.Process(pid).create_time()
    except Exception:  # no such process, or no psutil
        return None


def _set_experiment(mlflow, name: str, tries: int = 5) -> None:
    """``mlflow.set_experiment`` that survives a concurrent first use: trainings started together (Ray
    tasks, sweep trials) race to create a new sqlite store's tables or the same experiment."""
    for attempt in range(tries):
        try:
            mlflow.set_experiment(name)
            return
        except Exception:  # sqlalchemy IntegrityError/OperationalError, MlflowException: someone else won
            if attempt == tries - 1:
                raise
            time.sleep(0.5 * (attempt + 1))


def prepare_store(uri: str, experiments: list[str]) -> None:
    """Create the store's tables and the named experiments once, before concurrent runs start."""
    if uri.lower() == "none":
        return
    import mlflow

    mlflow.set_tracking_uri(uri)
    for name in experiments:
        _set_experiment(mlflow, name)


class RunTracker:
    """Thin MLflow wrapper used by ``depoint train``; every call is a no-op when tracking is off."""

    def __init__(self, uri: str | None, run_dir: Path, experiment: str, params: dict[str, Any]):
        uri = resolve_tracking_uri(uri)
        self.enabled = uri.lower() != "none"
        self.run_dir = Path(run_dir)
        self._logged_up_to = -1
        if not self.enabled:
            return
        import mlflow

        # quiet the per-run emoji/URL banner and the sqlite migration chatter
        os.environ.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")
        self._mlflow = mlflow
        mlflow.set_tracking_uri(uri)
        _set_experiment(mlflow, experiment)
        id_file = self.run_dir / _RUN_ID_FILE
        run_id = id_file.read_text().strip() if id_file.is_file() else None
        self._run = mlflow.start_run(run_id=run_id, run_name=self.run_dir.name)
        id_file.write_text(self._run.info.run_id)
        pid = os.getpid()
        mlflow.set_tags({TAG_HOST: socket.gethostname(), TAG_PID: str(pid),
                         TAG_PID_START: str(_process_start(pid) or time.time())})
        if run_id is None:
            flat = _flatten(params)
            mlflow.log_params({k: str(v)[:500] for k, v in flat.items()})
        else:
            # a resumed run replays the iterations after its checkpoint: they were logged already
            history = mlflow.tracking.MlflowClient().get_metric_history(run_id, "env_steps")
            self._logged_up_to = max((int(m.step) for m in history), default=-1)

    @property
    def run_id(self) -> str | None:
        return self._run.info.run_id if self.enabled else None

    def log_metrics(self, row: dict[str, float], step: int) -> None:
        if self.enabled and step > self._logged_up_to:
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


def tidy_runs(uri: str | None) -> list[tuple[str, str]]:
    """Mark KILLED every RUNNING run whose driver (recorded host, PID and start time) is gone from this
    host; returns [(run_id, reason)].  Runs of other hosts are left alone: their drivers cannot be seen."""
    import mlflow
    from mlflow.tracking import MlflowClient

    uri = check_tracking_uri(uri)
    if uri.lower() == "none":
        return []
    mlflow.set_tracking_uri(uri)
    client = MlflowClient(uri)
    host = socket.gethostname()
    done = []
    for exp in client.search_experiments():
        for run in client.search_runs([exp.experiment_id], "attributes.status = 'RUNNING'", max_results=10_000):
            tags = run.data.tags
            if tags.get(TAG_HOST) != host or TAG_PID not in tags:
                continue
            pid = int(tags[TAG_PID])
            started = _process_start(pid)
            recorded = float(tags.get(TAG_PID_START, "nan"))
            if started is not None and abs(started - recorded) < 1.0:
                continue  # its driver is still running
            client.set_terminated(run.info.run_id, status="KILLED")
            client.set_tag(run.info.run_id, "depoint.tidied", f"driver PID {pid} on {host} is gone")
            done.append((run.info.run_id, f"{run.info.run_name}: driver PID {pid} is gone"))
    return done
