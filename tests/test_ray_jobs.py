"""A real Ray head on 127.0.0.1, started by this test, runs a short ``depoint train`` submitted through the
Ray Jobs API with ``--working-dir`` as in README's "Running on a Ray cluster"; the job succeeds and writes
its run folder and its MLflow run.

The head has its own ports, its own ``--temp-dir`` (a short folder in /tmp: Ray's socket paths must stay
under 107 bytes) and its own auth token file under ``tmp_path``; it is
stopped through its own process group (SIGTERM, then SIGKILL), never with ``ray stop``, which would kill
every Ray process on the machine. This process never calls ``ray.init``: it only talks to the Jobs API,
so it does not meet the session's ``ray_session`` fixture.
"""

from __future__ import annotations

import csv
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest
from mlflow_store import sqlite_store
from tiny import TINY, short_env

pytestmark = pytest.mark.system  # a Ray head of its own and a submitted job

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent  # the venv's bin: ray, depoint, python
ENV = ROOT / "env" / "parabolic_1d.yaml"
def _free_ports(n: int) -> list[int]:
    """n distinct free ports (all held open until each is known, so none is handed out twice)."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _group_processes(pgid: int) -> list[psutil.Process]:
    out = []
    for proc in psutil.process_iter():
        try:
            if os.getpgid(proc.pid) == pgid and proc.status() != psutil.STATUS_ZOMBIE:
                out.append(proc)
        except (ProcessLookupError, psutil.Error):
            pass
    return out


def _stop_group(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """SIGTERM the head's process group, SIGKILL what is left, and wait until none of it runs."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    if proc.poll() is None:
        proc.wait(10)
    deadline = time.monotonic() + 15
    while _group_processes(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)


@pytest.fixture
def ray_head(tmp_path):
    """A Ray head with the Jobs API on 127.0.0.1 and token authentication, yielding (Jobs API client,
    dashboard port, head process, the environment a client process needs: the token's file)."""
    from ray.job_submission import JobStatus, JobSubmissionClient

    token = secrets.token_hex(32)
    token_file = tmp_path / "ray_auth_token"
    token_file.write_text(token)
    token_file.chmod(0o600)
    # the node's own ports too: Ray's defaults (the dashboard agent's HTTP port 52365, which serves job
    # submissions, the metrics port, ...) are taken by any other local Ray, such as this test session's own
    # (the agent then runs without its HTTP service and the head never takes a job)
    port, dashboard_port, agent_http, agent_grpc, runtime_env, metrics, client_port = _free_ports(7)
    env = {
        **os.environ,
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN_PATH": str(token_file),  # not ~/.ray/auth_token, which other Ray instances use
        "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",  # job entrypoints resolve `depoint` here
        "RAY_USAGE_STATS_ENABLED": "0",
    }
    env.pop("RAY_ADDRESS", None)
    # Ray's AF_UNIX socket paths must stay under 107 bytes: pytest's tmp_path is too deep for the session
    # folder, so the head's temp dir is a short one of its own, removed afterwards
    temp_dir = Path(tempfile.mkdtemp(prefix="rayjob-", dir="/tmp" if os.path.isdir("/tmp") else None))
    log = (tmp_path / "ray_head.log").open("w")
    head = subprocess.Popen(
        [str(BIN / "ray"), "start", "--head", "--block", "--node-ip-address=127.0.0.1",
         "--dashboard-host=127.0.0.1", f"--port={port}", f"--dashboard-port={dashboard_port}",
         f"--dashboard-agent-listen-port={agent_http}", f"--dashboard-agent-grpc-port={agent_grpc}",
         f"--runtime-env-agent-port={runtime_env}", f"--metrics-export-port={metrics}",
         f"--ray-client-server-port={client_port}",
         "--num-cpus=2", "--num-gpus=0", f"--temp-dir={temp_dir}", "--disable-usage-stats"],
        cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline, client, error = time.monotonic() + 90, None, None
        while time.monotonic() < deadline:
            assert head.poll() is None, f"ray start exited {head.returncode}: {(tmp_path / 'ray_head.log').read_text()}"
            try:
                client = JobSubmissionClient(f"http://127.0.0.1:{dashboard_port}",
                                             headers={"Authorization": f"Bearer {token}"})
                client.list_jobs()
                break
            except Exception as exc:  # not up yet: connection refused, 503 while the job agent starts
                client, error = None, exc
                time.sleep(0.5)
        assert client is not None, f"Jobs API did not answer in 90 s: {error!r}"
        # the head's Jobs API answers before the node's job agent takes submissions ("No available agent
        # to submit job"): wait until a trivial job runs
        probe = None
        while probe is None and time.monotonic() < deadline:
            try:
                probe = client.submit_job(entrypoint="true")
            except RuntimeError as exc:
                assert "No available agent" in str(exc), exc
                time.sleep(0.5)
        assert probe is not None, "the job agent took no submission in 90 s"
        while client.get_job_status(probe) not in (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.STOPPED):
            assert time.monotonic() < deadline, "the probe job did not finish in 90 s"
            time.sleep(0.2)
        assert client.get_job_status(probe) == JobStatus.SUCCEEDED, client.get_job_logs(probe)
        client_env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token_file)}
        client_env.pop("RAY_ADDRESS", None)
        yield client, dashboard_port, head, client_env
    finally:
        _stop_group(head)
        log.close()
        shutil.rmtree(temp_dir, ignore_errors=True)


def _listening(proc: psutil.Process) -> list:
    """The inet sockets ``proc`` listens on; none for a process that has exited since it was listed (the head's
    short-lived helpers come and go)."""
    try:
        return [c for c in proc.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
    except psutil.NoSuchProcess:
        return []


def test_train_submitted_as_a_ray_job(tmp_path, ray_head):
    from mlflow.tracking import MlflowClient
    from ray.job_submission import JobStatus, JobSubmissionClient

    client, dashboard_port, head, client_env = ray_head

    # the Jobs API listens on loopback only, and refuses a request without the token
    listening = {c.laddr for p in [psutil.Process(head.pid), *psutil.Process(head.pid).children(recursive=True)]
                 for c in _listening(p)}
    assert {a.ip for a in listening if a.port == dashboard_port} == {"127.0.0.1"}
    with pytest.raises(Exception, match="(?i)auth|token|401|403"):
        JobSubmissionClient(f"http://127.0.0.1:{dashboard_port}", headers={"Authorization": "Bearer wrong"}).list_jobs()

    env = short_env(tmp_path)
    run = tmp_path / "run"
    uri = sqlite_store(tmp_path / "mlflow.db")
    # README's command: `ray job submit --address ... --working-dir . -- depoint train ...`, from the
    # repository root; the relative --policy resolves in the uploaded copy of it (the job's working dir)
    job_id = f"depoint-train-{secrets.token_hex(4)}"
    submit = subprocess.run(
        [str(BIN / "ray"), "job", "submit", "--address", f"http://127.0.0.1:{dashboard_port}",
         "--working-dir", ".", "--submission-id", job_id,
         "--runtime-env-json", json.dumps({"excludes": ["docs", "runs", "demo_out", "k8s"]}), "--",
         "depoint", "train", "--env", str(env), "--policy", "policies/centralized.yaml", "--steps", "400",
         "--no-progress", *TINY, "--tracking-uri", uri, "--out", str(run)],
        cwd=ROOT, env=client_env, capture_output=True, text=True, timeout=300)
    assert job_id in {j.submission_id for j in client.list_jobs()}, (
        f"ray job submit exit {submit.returncode}:\n{submit.stdout[-3000:]}\n{submit.stderr[-3000:]}")
    status, logs = client.get_job_status(job_id), client.get_job_logs(job_id)
    assert submit.returncode == 0 and status == JobStatus.SUCCEEDED, (
        f"job {job_id} ended {status} (ray job submit exit {submit.returncode}):\n{submit.stderr[-2000:]}\n"
        f"{logs[-4000:]}")
    assert f"run folder {run}/" in logs
    info = client.get_job_info(job_id)
    assert info.runtime_env["working_dir"].startswith("gcs://")  # the repository was uploaded with the job

    # the run folder
    config = json.loads((run / "config.json").read_text())
    assert config["seed"] == 0
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert rows and int(rows[-1]["env_steps"]) >= 400
    assert (run / "checkpoints" / "latest").is_dir() and any((run / "checkpoints" / "latest").iterdir())

    # its MLflow run, in the sqlite store the job was pointed at
    run_id = (run / "mlflow_run_id").read_text().strip()
    mlflow_run = MlflowClient(uri).get_run(run_id)
    assert mlflow_run.info.status == "FINISHED"
    assert mlflow_run.data.params["seed"] == "0"
    history = MlflowClient(uri).get_metric_history(run_id, "env_steps")
    assert history and int(history[-1].value) >= 400
