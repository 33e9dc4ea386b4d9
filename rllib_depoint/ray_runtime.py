"""The Ray a command runs on: a cluster the user names, or a local one on embedded defaults.

A local Ray (no ``address``, no ``$RAY_ADDRESS``; a cluster is never looked for) is started

* **on the loopback interface only**: its node address is 127.0.0.1, so the GCS, the raylet, the
  agents, the metrics export port and every worker listen on 127.0.0.1 (or ``::ffff:127.0.0.1``) and
  nothing on the machine's own address or on all interfaces (``ray.init`` itself turns 127.0.0.1 into the
  machine's address, on Linux; Ray's own local-only mode, the one it uses on macOS and Windows, keeps
  it: see ``_loopback_only``);
* without the dashboard (the minimal dashboard process Ray still starts opens no port);
* with Ray's token authentication as Ray 2.61 has it by default (``RAY_AUTH_MODE`` unset means token;
  the token is ``$RAY_AUTH_TOKEN``, the file ``$RAY_AUTH_TOKEN_PATH`` or ``~/.ray/auth_token``, created
  there if missing); a warning is printed when the environment switched it off;
* with a watchdog (``ray_watchdog.py``) that kills every process of this Ray when the driver dies,
  however it dies (a SIGKILL, the OOM killer), so a killed training leaves no Ray agent behind;
* with its processes in sessions of their own, so that a signal to the driver's process group (a
  scheduler's SIGTERM, Ctrl-C) reaches the driver only, which stops cleanly and then stops its Ray.

Measurements and the list of listening sockets: docs/reliability.md.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Iterator

from .ray_watchdog import MARK_ENV

LOCAL_NODE_IP = "127.0.0.1"


@contextlib.contextmanager
def _env(name: str, value: str) -> Iterator[None]:
    saved = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = saved


@contextlib.contextmanager
def _loopback_only() -> Iterator[None]:
    """Let ``ray.init`` start its node on 127.0.0.1.

    ``ray.init(_node_ip_address="127.0.0.1")`` does not do it: ``ray.init`` replaces a loopback address by
    the machine's own (``services.resolve_ip_for_localhost``) so that other nodes could join.  Ray's
    local-only mode (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read into
    ``ray_constants.ENABLE_RAY_CLUSTER`` at import) makes ``services.get_node_ip_address`` answer
    127.0.0.1 instead; it is switched on for the ``ray.init`` call only (and for the processes it
    starts), then restored.
    """
    import ray._private.ray_constants as ray_constants

    saved = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        with _env(ray_constants.ENABLE_RAY_CLUSTERS_ENV_VAR, "0"):
            yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved


@contextlib.contextmanager
def _ray_processes_in_their_own_session() -> Iterator[None]:
    """Start the processes ``ray.init`` starts (GCS, raylet and through it the agents, monitors, dashboard)
    in sessions of their own, as Ray does on Windows (a process group of their own there).

    A signal to the driver's process group then reaches the driver only: a scheduler's SIGTERM to the
    whole group (Slurm, systemd, ``kill -TERM -<pgid>``) no longer shuts the raylet and the GCS down under a
    training that is finishing its iteration and writing its final checkpoint (measured: exit 1 and no
    checkpoint with remote EnvRunners).  They still die with the driver: ``PR_SET_PDEATHSIG``, which Ray
    sets when the kernel supports it (otherwise nothing is changed: Ray's reaper then needs them in the
    driver's group), and the watchdog.
    """
    from ray._private import services, utils

    if not utils.detect_fate_sharing_support():
        yield
        return
    base = services.ConsolePopen

    class SessionPopen(base):
        def __init__(self, *args, **kwargs):
            kwargs.setdefault("start_new_session", True)
            super().__init__(*args, **kwargs)

    services.ConsolePopen = SessionPopen
    try:
        yield
    finally:
        services.ConsolePopen = base


def token_auth_enabled() -> bool:
    """Whether Ray's token authentication is on in this process (Ray 2.61: unless RAY_AUTH_MODE=disabled)."""
    try:
        from ray._raylet import AuthenticationMode, get_authentication_mode
    except ImportError:  # a Ray without token authentication
        return False
    return get_authentication_mode() == AuthenticationMode.TOKEN


def start_watchdog(mark: str) -> subprocess.Popen | None:
    """Start ``ray_watchdog.py`` for this process and the Ray processes marked ``mark`` (see its
    docstring); None if it cannot start."""
    try:
        import psutil

        started = psutil.Process(os.getpid()).create_time()
        return subprocess.Popen(
            [sys.executable, "-I", str(Path(__file__).with_name("ray_watchdog.py")), str(os.getpid()), repr(started),
             mark],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )
    except (ImportError, OSError) as exc:
        print(f"depoint: warning: no watchdog for the local Ray ({exc}); if this process is killed, stop the "
              f"Ray processes it leaves by their PIDs", file=sys.stderr)
        return None


def poke_watchdog(proc: subprocess.Popen | None) -> None:
    """Make the watchdog record the Ray's processes now rather than at its next look."""
    if proc is not None:
        with contextlib.suppress(OSError, ValueError):
            proc.stdin.write(b"\n")
            proc.stdin.flush()


def stop_watchdog(proc: subprocess.Popen | None, timeout_s: float = 10.0) -> None:
    """Close the watchdog's pipe (it then kills whatever of the Ray is left and exits) and reap it."""
    if proc is None:
        return
    with contextlib.suppress(OSError):
        proc.stdin.close()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@contextlib.contextmanager
def ray_session(num_cpus: int = 2, address: str | None = None) -> Iterator:
    """Join the cluster at ``address`` (or ``$RAY_ADDRESS``, which a Ray job's driver has), else start a
    local Ray with ``num_cpus`` CPUs (see the module docstring); an instance that is already running (a
    test session, a cluster job) is used as it is and left running."""
    import ray

    started = not ray.is_initialized()
    target = address or os.environ.get("RAY_ADDRESS")
    watchdog = None
    if started and target:
        # ray.init refuses num_cpus and the like when it connects to an existing cluster
        ray.init(address=target, log_to_driver=False, logging_level="ERROR")
    elif started:
        mark = uuid.uuid4().hex
        watchdog = start_watchdog(mark)  # before ray.init: it records the processes ray.init starts
        try:
            # the mark is inherited by what ray.init starts (and by the workers the raylet starts)
            with _env(MARK_ENV, mark), _loopback_only(), _ray_processes_in_their_own_session():
                ray.init(num_cpus=num_cpus, include_dashboard=False, dashboard_host=LOCAL_NODE_IP,
                         log_to_driver=False, logging_level="ERROR")
        except BaseException:
            stop_watchdog(watchdog)
            raise
        poke_watchdog(watchdog)
        if not token_auth_enabled():
            print("depoint: warning: Ray token authentication is off (RAY_AUTH_MODE=disabled): any local user "
                  "can reach this Ray's ports on 127.0.0.1 and run code in it", file=sys.stderr)
    try:
        yield ray
    finally:
        if started:
            try:
                ray.shutdown()
            finally:
                stop_watchdog(watchdog)
