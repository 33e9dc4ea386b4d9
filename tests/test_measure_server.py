"""``depoint serve`` (issue 21) on loopback only, with a bounded number of requests: sessions keyed by id
answer the estimate and next positions of ``MeasurementSession``, a token is checked where set and required
beyond loopback, the number of sessions is bounded, bad input answers 422 naming the problem.
The session's tiny training (tiny_run)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.cli import main
from rllib_depoint.measure.chain import check_session, load_measuring_policy, measure_session
from rllib_depoint.measure.format import read_session
from rllib_depoint.measure.server import build_app
from rllib_depoint.measure.session import MeasurementSession
from rllib_depoint.measure.simulate import simulate_sessions

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")
TOKEN = "t0ken-for-the-loopback-test-0123456789"


@pytest.fixture(scope="module")
def run(tiny_run):
    """The session's tiny training (conftest.tiny_run): read only."""
    return tiny_run


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(run):
    """The app on 127.0.0.1 in a thread (uvicorn), with a token and at most 2 sessions."""
    import uvicorn

    mp = load_measuring_policy(str(run))
    port = _free_port()
    srv = uvicorn.Server(uvicorn.Config(build_app(mp, TOKEN, max_sessions=2, idle_timeout_s=3600), host="127.0.0.1",
                                        port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    for _ in range(200):
        if srv.started:
            break
        time.sleep(0.05)
    assert srv.started
    yield f"http://127.0.0.1:{port}", mp
    srv.should_exit = True
    thread.join(timeout=10)


def _call(url: str, method: str = "GET", body=None, token: str | None = TOKEN):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json"})
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=30) as resp:
            text = resp.read()
            return resp.status, json.loads(text) if text else None
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read() or b"null")


def test_a_served_session_answers_what_measure_computes(server, tmp_path):
    base, mp = server
    session = check_session(read_session(simulate_sessions(tmp_path, 1, policy=mp)[0]), mp)
    offline = measure_session(session, mp)
    code, health = _call(f"{base}/health", token=None)
    assert code == 200 and health["aut"] == "parabolic_1d" and health["n_uavs"] == 2
    code, opened = _call(f"{base}/sessions", "POST", {})
    assert code == 201
    sid = opened["session_id"]
    for k in range(session.time_s.size):  # one request per row (201)
        code, out = _call(f"{base}/sessions/{sid}/step", "POST", {"positions_deg": session.positions[k].tolist(),
                                                                  "powers_db": session.powers[k].tolist()})
        assert code == 200 and out["step"] == k + 1
        assert np.array_equal(out["estimate_deg"], offline["estimate_deg"][k])
        assert np.array_equal(out["next_positions_deg"], offline["next_positions_deg"][k])
    code, out = _call(f"{base}/sessions/{sid}/step", "POST", {"positions_deg": [[0.1]], "powers_db": [-3.0, -4.0]})
    assert code == 422 and "positions_deg has shape" in out["detail"]
    assert _call(f"{base}/sessions/{sid}", "DELETE")[0] == 204
    assert _call(f"{base}/sessions/{sid}/step", "POST", {"positions_deg": [0, 0], "powers_db": [0, 0]})[0] == 404


def test_the_onnx_backend_answers_the_torch_chain_to_float32_rounding(run, tmp_path):
    mp = load_measuring_policy(str(run))
    mp.policy.residual_scale, mp.policy.estimate_scale = 1.0, 1.0  # the GRU and the actor's residual act
    session = check_session(read_session(simulate_sessions(tmp_path, 1, policy=mp)[0]), mp)
    offline = measure_session(session, mp)
    onnx = MeasurementSession(mp, backend="onnx")
    for k in range(session.time_s.size):
        est, nxt = onnx.step(session.positions[k], session.powers[k])
        assert np.abs(est - offline["estimate_deg"][k]).max() <= 1e-5
        assert np.abs(nxt - offline["next_positions_deg"][k]).max() <= 1e-5
    assert np.abs(offline["estimate_deg"] - offline["match_deg"]).max() > 1e-4  # the GRU's, not the match


def test_the_token_is_checked_and_sessions_are_bounded(server):
    base, _ = server
    assert _call(f"{base}/sessions", "POST", {}, token=None)[0] == 401
    assert _call(f"{base}/sessions", "POST", {}, token="wrong-token-wrong-token")[0] == 401
    ids = [_call(f"{base}/sessions", "POST", {})[1]["session_id"] for _ in range(2)]
    code, out = _call(f"{base}/sessions", "POST", {})
    assert code == 503 and "max_sessions" in out["detail"]
    for sid in ids:
        assert _call(f"{base}/sessions/{sid}", "DELETE")[0] == 204
    assert _call(f"{base}/sessions", "POST", {})[0] == 201


def test_serve_refuses_to_bind_beyond_loopback_without_a_token(run, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DEPOINT_SERVE_TOKEN", raising=False)
    assert main(["serve", str(run), "--host", "0.0.0.0"]) == 2
    assert "a token is required" in capsys.readouterr().err
    short = tmp_path / "short_token"
    short.write_text("abc\n")
    assert main(["serve", str(run), "--host", "0.0.0.0", "--token-file", str(short)]) == 2
    assert "at least 16 characters" in capsys.readouterr().err


def test_depoint_serve_starts_on_loopback_and_answers(run, tmp_path):
    port = _free_port()
    token = tmp_path / "token"
    token.write_text(TOKEN + "\n")
    proc = subprocess.Popen([sys.executable, "-m", "rllib_depoint.cli", "serve", str(run), "--port", str(port),
                             "--token-file", str(token), "--max-sessions", "1"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        for _ in range(600):  # imports torch: up to a minute on a loaded box
            try:
                code, health = _call(f"http://127.0.0.1:{port}/health", token=None)
                break
            except (urllib.error.URLError, ConnectionError):
                assert proc.poll() is None, proc.stdout.read().decode()
                time.sleep(0.1)
        assert code == 200 and health["max_sessions"] == 1
        code, opened = _call(f"http://127.0.0.1:{port}/sessions", "POST", {})
        assert code == 201
        code, out = _call(f"http://127.0.0.1:{port}/sessions/{opened['session_id']}/step", "POST",
                          {"positions_deg": [-1.7, 1.7], "powers_db": [-4.0, -5.0]})
        assert code == 200 and len(out["estimate_deg"]) == 1 and np.shape(out["next_positions_deg"]) == (2, 1)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
