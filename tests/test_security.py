"""What a training exposes (issue 13, security): the local Ray that `depoint train` starts listens on the
loopback interface only and its GCS and raylet refuse requests without the token.  The training runs as a
subprocess with two remote EnvRunners (so Ray's worker processes are there too), its own Ray temp folder
and its own token file (tests/ray_procs.py); only its own processes are looked at.  The same training
then meets a fault of issue 13's list: SIGTERM to its whole process group.  docs/reliability.md has the
socket lists before and after."""

from __future__ import annotations

import csv
import signal

import grpc
from mlflow_store import sqlite_store
from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc, node_manager_pb2, node_manager_pb2_grpc
from ray_procs import Training, is_loopback, metrics_rows
from tiny import POLICY, TINY, short_env

from rllib_depoint.experiments import checkpoints


def _call(fn, request, token: str | None):
    metadata = [("authorization", f"Bearer {token}")] if token is not None else []
    try:
        return fn(request, metadata=metadata, timeout=20), None
    except grpc.RpcError as exc:
        return None, exc.code()


def test_a_training_listens_on_loopback_only_with_token_auth_and_stops_cleanly_on_sigterm_to_its_group(tmp_path):
    run, uri = tmp_path / "run", sqlite_store(tmp_path / "mlflow.db")
    train = Training(tmp_path, ["--env", short_env(tmp_path), "--policy", POLICY, "--steps", "20000",
                                "--num-env-runners", "2", "--out", str(run), "--no-progress",
                                "--checkpoint-every-s", "1000", "--tracking-uri", uri, *TINY])
    try:
        # with a 1000 s interval the only checkpoint will be the final one: wait for two iterations
        train.wait_for(lambda: metrics_rows(run) >= 2, 300, "two iterations")
        sockets = train.listening()
        print("listening:", *(f"{s['role']} pid {s['pid']} {s['ip']}:{s['port']}" for s in sockets), sep="\n  ")
        roles = {s["role"] for s in sockets}
        assert {"gcs_server", "raylet", "ray::DashboardAgent", "ray::RuntimeEnvAgent",
                "ray::TD3SingleAgentEnvRunner"} <= roles, roles
        exposed = [s for s in sockets if not is_loopback(s["ip"])]
        assert exposed == [], f"listening beyond loopback: {exposed}"

        # token authentication: the GCS and the raylet answer only with the training's token
        gcs = next(s for s in sockets if s["role"] == "gcs_server")
        nodes = gcs_service_pb2_grpc.NodeInfoGcsServiceStub(grpc.insecure_channel(f"127.0.0.1:{gcs['port']}"))
        request = gcs_service_pb2.GetAllNodeInfoRequest()
        assert _call(nodes.GetAllNodeInfo, request, None)[1] == grpc.StatusCode.UNAUTHENTICATED
        assert _call(nodes.GetAllNodeInfo, request, "0" * 64)[1] == grpc.StatusCode.UNAUTHENTICATED
        reply, err = _call(nodes.GetAllNodeInfo, request, train.token)
        assert err is None and len(reply.node_info_list) == 1
        node = reply.node_info_list[0]
        assert node.node_manager_address == "127.0.0.1"
        raylet = node_manager_pb2_grpc.NodeManagerServiceStub(
            grpc.insecure_channel(f"127.0.0.1:{node.node_manager_port}"))
        stats = node_manager_pb2.GetNodeStatsRequest()
        assert _call(raylet.GetNodeStats, stats, None)[1] == grpc.StatusCode.UNAUTHENTICATED
        assert _call(raylet.GetNodeStats, stats, train.token)[1] is None

        # SIGTERM to the whole process group (Slurm, systemd, kill -TERM -<pgid>; Kubernetes sends it to the
        # driver alone, the easier case): the training's own handler runs, not Ray's (exit 1) nor an abort
        # (134); Ray's processes are not in that group, so they keep serving while the current iteration
        # ends and the final checkpoint is written; then Ray stops and the training exits 143
        train.kill(signal.SIGTERM, group=True)
        assert train.proc.wait(180) == 143, train.log()[-3000:]
        assert train.survivors(5.0) == []
    finally:
        train.close()
    log = train.log()
    assert "SIGTERM received" in log and "continue with --resume" in log
    last = int(list(csv.DictReader((run / "metrics.csv").open()))[-1]["iteration"])
    assert checkpoints.find_checkpoint(run / "checkpoints").iteration == last
    import mlflow

    status = mlflow.tracking.MlflowClient(uri).get_run((run / "mlflow_run_id").read_text()).info.status
    assert status == "KILLED"
