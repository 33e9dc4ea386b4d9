"""A new, empty MLflow sqlite store for a test: a copy of one store created once per test process.

MLflow builds a new sqlite store's tables and runs its schema migrations (alembic) the first time a
client opens it: 3-8 s on the 2-core box, which every test that tracks into a store of its own paid
(measured 8.3 s under load against 0.1 s for opening a copy).  A copy of an empty store is that empty
store: the current schema, no runs, the ``Default`` experiment, whose artifact folder is set beside the
copy (``<folder>/mlruns/0``, where a store created there by a command run in that folder would put it).
"""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
import tempfile
from pathlib import Path

_TEMPLATE: list[Path] = []


def _template() -> Path:
    if not _TEMPLATE:
        folder = Path(tempfile.mkdtemp(prefix="depoint-test-mlflow-"))
        from mlflow.tracking import MlflowClient  # here: a 4 s import that only tracking tests need

        MlflowClient(f"sqlite:///{folder / 'mlflow.db'}").search_experiments()  # creates and migrates it
        _TEMPLATE.append(folder / "mlflow.db")
    return _TEMPLATE[0]


def sqlite_store(path: Path) -> str:
    """``sqlite:///<path>``, with a new empty MLflow store at ``path`` (its folder is created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(_template(), path)
    with contextlib.closing(sqlite3.connect(path)) as db, db:
        db.execute("UPDATE experiments SET artifact_location = ? WHERE experiment_id = 0",
                   (str(path.parent / "mlruns" / "0"),))
    return f"sqlite:///{path}"
