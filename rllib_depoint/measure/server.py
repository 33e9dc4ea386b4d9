"""``depoint serve``: the measurement chain over HTTP (FastAPI + uvicorn, both part of MLflow's stack).

A flight computer opens a session, then posts one step at a time and gets the de-pointing estimate and
the next positions back (``session.MeasurementSession``; JSON, degrees and dB)::

    POST   /sessions                    -> 201 {"session_id": "..."}        (503 when max_sessions are open)
    POST   /sessions/{id}/step          {"positions_deg": [[...], ...], "powers_db": [...]}
                                        -> {"estimate_deg": [...], "next_positions_deg": [[...]], "step": k}
                                           (422 naming the problem for bad input, 404 for an unknown id)
    DELETE /sessions/{id}               -> 204
    GET    /health                      -> the policy's AUT, UAVs, dims, label and the open sessions

With ``learned`` (``depoint serve --learned-filter DIR``) every session measures with that learned filter
(``learned.LearnedFilterChain``): the filter's gated estimate, the Kalman controller's formation as the
next positions, and a step off that formation answered 422 naming the row and column.

Binds 127.0.0.1 by default.  Beyond loopback a token is required (the server refuses to start without
one): clients send ``Authorization: Bearer <token>``; with a token every route but ``/health`` checks it.
At most ``max_sessions`` are open; a session idle for ``idle_timeout_s`` may be closed to admit a new one.
One step at a time (a lock): the chain is single-threaded torch at batch 1.
"""

# no ``from __future__ import annotations``: FastAPI reads the routes' annotations (Request, StepIn) as objects
import hmac
import ipaddress
import os
import secrets
import threading
import time
from pathlib import Path

from ..errors import UserInputError
from .onnx_policy import OnnxPolicy
from .session import MeasurementSession

TOKEN_ENV = "DEPOINT_SERVE_TOKEN"
MIN_TOKEN_CHARS = 16
MAX_BODY_BYTES = 64 * 1024


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it may resolve to anything
        return False


def read_token(path: str | None) -> str | None:
    """The token from ``path`` (its first line) or ``$DEPOINT_SERVE_TOKEN``; None where neither is given.
    (Not a command-line value: other users of the machine see command lines.)"""
    if path is not None:
        try:
            token = Path(path).read_text().strip()
        except OSError as exc:
            raise UserInputError(f"--token-file {path!r}: unreadable ({exc.strerror})") from None
        where = f"--token-file {path!r}"
    else:
        token, where = os.environ.get(TOKEN_ENV, "").strip(), f"${TOKEN_ENV}"
        if not token:
            return None
    if len(token) < MIN_TOKEN_CHARS or any(c.isspace() for c in token):
        raise UserInputError(f"{where}: the token must be at least {MIN_TOKEN_CHARS} characters without spaces "
                             f"(e.g. python -c 'import secrets; print(secrets.token_urlsafe(32))')")
    return token


class SessionStore:
    """Open sessions by id, at most ``max_sessions``, the idle ones closed first when full."""

    def __init__(self, mp, max_sessions: int, idle_timeout_s: float, backend: str = "torch", learned=None):
        self.mp, self.max, self.idle_s, self.backend = mp, int(max_sessions), float(idle_timeout_s), backend
        self.acting = None  # one acting policy for every session (stateless; steps are serialised)
        self.learned = learned  # a learned.MeasuringFilter every session measures with (its model is stateless)
        if learned is None and backend == "onnx":
            self.acting = OnnxPolicy(mp.policy)
        self._sessions: dict[str, tuple[MeasurementSession, float]] = {}
        self.lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._sessions)

    def open(self) -> str | None:
        with self.lock:
            if len(self._sessions) >= self.max:
                now = time.monotonic()
                idle = sorted((used, sid) for sid, (_, used) in self._sessions.items() if now - used >= self.idle_s)
                if not idle:
                    return None
                del self._sessions[idle[0][1]]
            sid = secrets.token_hex(16)
            self._sessions[sid] = (MeasurementSession(self.mp, self.backend, self.acting, self.learned), time.monotonic())
            return sid

    def step(self, sid: str, positions, powers):
        with self.lock:
            if sid not in self._sessions:
                raise KeyError(sid)
            s, _ = self._sessions[sid]
            out = s.step(positions, powers)
            self._sessions[sid] = (s, time.monotonic())
            return out, s.steps

    def close(self, sid: str) -> bool:
        with self.lock:
            return self._sessions.pop(sid, None) is not None


def build_app(mp, token: str | None = None, max_sessions: int = 16, idle_timeout_s: float = 600.0,
              backend: str = "torch", learned=None):
    from fastapi import Depends, FastAPI, HTTPException, Request
    from fastapi.responses import JSONResponse, Response
    from pydantic import BaseModel

    store = SessionStore(mp, max_sessions, idle_timeout_s, backend, learned)
    app = FastAPI(title="depoint measurement service", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.store = store

    class StepIn(BaseModel):
        positions_deg: list
        powers_db: list

    @app.middleware("http")
    async def _limit_body(request: Request, call_next):
        size = request.headers.get("content-length")
        if size is not None and (not size.isdigit() or int(size) > MAX_BODY_BYTES):
            return JSONResponse({"detail": f"request body over {MAX_BODY_BYTES} bytes"}, status_code=413)
        return await call_next(request)

    def _auth(request: Request) -> None:
        if token is None:
            return
        sent = request.headers.get("authorization", "")
        if not hmac.compare_digest(sent.encode(), f"Bearer {token}".encode()):
            raise HTTPException(401, "missing or wrong token (Authorization: Bearer <token>)")

    g = mp.cfg.geometry

    @app.get("/health")
    def health():
        return {"status": "ok", "aut": mp.cfg.name, "n_uavs": g.n_uavs, "dims": g.dims, "label": mp.label,
                "sessions": len(store), "max_sessions": store.max, "backend": store.backend,
                "estimator": None if learned is None else learned.estimator()["why"]}

    @app.post("/sessions", status_code=201, dependencies=[Depends(_auth)])
    def open_session():
        sid = store.open()
        if sid is None:
            raise HTTPException(503, f"{store.max} sessions open (max_sessions): close one (DELETE /sessions/<id>)")
        return {"session_id": sid}

    @app.post("/sessions/{sid}/step", dependencies=[Depends(_auth)])
    def step(sid: str, body: StepIn):
        try:
            (est, nxt), k = store.step(sid, body.positions_deg, body.powers_db)
        except KeyError:
            raise HTTPException(404, "no such session (closed, or never opened)") from None
        except UserInputError as exc:
            raise HTTPException(422, str(exc)) from None
        return {"estimate_deg": est.tolist(), "next_positions_deg": nxt.tolist(), "step": k}

    @app.delete("/sessions/{sid}", status_code=204, dependencies=[Depends(_auth)])
    def close(sid: str):
        if not store.close(sid):
            raise HTTPException(404, "no such session")
        return Response(status_code=204)

    return app


def check_bind(host: str, token: str | None) -> None:
    if token is None and not is_loopback(host):
        raise UserInputError(f"--host {host!r} is beyond loopback: a token is required (--token-file FILE or "
                             f"${TOKEN_ENV}); refusing to start without one")


def serve(mp, host: str = "127.0.0.1", port: int = 8765, token: str | None = None, max_sessions: int = 16,
          idle_timeout_s: float = 600.0, backend: str = "torch", learned=None) -> None:
    import uvicorn

    check_bind(host, token)
    app = build_app(mp, token, max_sessions, idle_timeout_s, backend, learned)
    print(f"depoint serve: {mp.label} ({backend}) on http://{host}:{port} (max {max_sessions} sessions"
          f"{', token required' if token else ''})", flush=True)
    uvicorn.run(app, host=host, port=port, log_level="warning")
