"""A registered policy, ``models:/<name>@<alias>`` or ``models:/<name>/<version>``, fetched from the MLflow
model registry as the safe policy export it holds (``policy.json`` + ``policy.safetensors``, nothing of it
run).  The registry (``tracking/registry.py``) registers and reads through it; ``measure/`` loads a
registered policy with it, below tracking/ (issue 23).  mlflow is imported where it is used: it is heavy and
only these calls need it."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

from ..errors import UserInputError
from ..mlflow_tracking import check_tracking_uri
from ..policies.export import is_policy_folder

_URI = re.compile(r"^models:/(?P<name>[^/@]+)(?:@(?P<alias>[^/@]+)|/(?P<version>[0-9]+))$")


def parse_model_uri(uri: str) -> tuple[str, str | None, str | None]:
    """(name, alias, version) of ``models:/<name>@<alias>`` or ``models:/<name>/<version>``."""
    m = _URI.match(uri or "")
    if not m:
        raise UserInputError(f"model URI {uri!r} is malformed: expected models:/<name>@<alias> (e.g. "
                             f"models:/depoint-parabolic-1d-2uav@champion) or models:/<name>/<version>")
    return m["name"], m["alias"], m["version"]


def registry_client(tracking_uri: str | None):
    import mlflow
    from mlflow.tracking import MlflowClient

    uri = check_tracking_uri(tracking_uri)
    if uri.lower() == "none":
        raise UserInputError("the model registry needs a tracking URI (--tracking-uri or MLFLOW_TRACKING_URI), "
                             "not 'none'")
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")
    mlflow.set_tracking_uri(uri)
    mlflow.set_registry_uri(uri)
    return MlflowClient(tracking_uri=uri, registry_uri=uri), uri


def is_missing(exc) -> bool:
    return getattr(exc, "error_code", "") in ("RESOURCE_DOES_NOT_EXIST", "NOT_FOUND", "INVALID_PARAMETER_VALUE")


def resolve_model_version(uri: str, tracking_uri: str | None = None):
    """The ``ModelVersion`` a model URI names; ``UserInputError`` for an unknown name, alias or version."""
    from mlflow.exceptions import MlflowException

    name, alias, version = parse_model_uri(uri)
    client, store = registry_client(tracking_uri)
    try:
        model = client.get_registered_model(name)
    except MlflowException as exc:
        if not is_missing(exc):
            raise
        known = sorted(m.name for m in client.search_registered_models(max_results=200))
        raise UserInputError(f"model URI {uri!r}: no registered model {name!r} in {store} (registered: "
                             f"{', '.join(known) or 'none'})") from None
    try:
        if alias is not None:
            return client.get_model_version_by_alias(name, alias)
        return client.get_model_version(name, version)
    except MlflowException as exc:
        if not is_missing(exc):
            raise
        what = f"alias {alias!r}" if alias is not None else f"version {version}"
        aliases = sorted(getattr(model, "aliases", {}) or {})
        raise UserInputError(f"model URI {uri!r}: registered model {name!r} has no {what} (aliases: "
                             f"{', '.join(aliases) or 'none'})") from None


def download_policy(uri: str, dst: Path, tracking_uri: str | None = None) -> tuple[Path, Any]:
    """Download a registered version's artifacts into ``dst``; returns (safe policy folder, ModelVersion).
    Nothing of the download is executed: only ``policy.json`` / ``policy.safetensors`` are read later."""
    import mlflow
    from mlflow.exceptions import MlflowException


    mv = resolve_model_version(uri, tracking_uri)
    _, store = registry_client(tracking_uri)
    dst.mkdir(parents=True, exist_ok=True)
    try:  # only the policy export: the model's code is not needed (and not run) to evaluate or export it
        folder = Path(mlflow.artifacts.download_artifacts(
            artifact_uri=f"models:/{mv.name}/{mv.version}/artifacts/policy", dst_path=str(dst), tracking_uri=store))
    except MlflowException as exc:
        raise UserInputError(f"{uri!r} (version {mv.version}) holds no depoint policy export ({exc.message})") from None
    if not is_policy_folder(folder):
        raise UserInputError(f"{uri!r} (version {mv.version}) holds no depoint policy export")
    return folder, mv


@contextlib.contextmanager
def downloaded_policy(uri: str, tracking_uri: str | None = None):
    """``with downloaded_policy("models:/<name>@champion") as (folder, mv):`` -- a temp copy, removed after."""
    tmp = Path(tempfile.mkdtemp(prefix="depoint-model-"))
    try:
        yield download_policy(uri, tmp, tracking_uri)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
