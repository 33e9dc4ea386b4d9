"""A ``depoint train`` in a subprocess of its own, with every process it starts recorded.

Only processes that descend from the subprocess are looked at (and, at the end, killed if a test left
them): other engineers' Ray instances run on the same machine.  The subprocess gets its own Ray temp
folder (a short one in /tmp: Ray's AF_UNIX socket paths must stay under 107 bytes) and, optionally, its
own token file, so it shares nothing with another Ray here.
"""

from __future__ import annotations

import ipaddress
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]


def is_loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip.split("%", 1)[0])
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        addr = addr.ipv4_mapped
    return addr.is_loopback


def role(proc: psutil.Process) -> str:
    """A short name of a Ray process: the executable, the Python script, or the ray:: title."""
    try:
        cmd = proc.cmdline()
    except psutil.Error:
        return "?"
    if not cmd:
        return proc.name()
    first = cmd[0].split("/")[-1]
    if first.startswith("python"):
        script = next((a for a in cmd[1:] if a.endswith(".py")), None)
        if script is not None:
            return script.split("/")[-1]
        if "-m" in cmd:
            return cmd[cmd.index("-m") + 1]
    if cmd[0].startswith("ray::"):  # an actor's title names the method it runs: ray::Class.method
        return cmd[0].split()[0].split(".")[0]
    return first


class Training:
    """``python -m rllib_depoint.cli train ...`` with ``start_new_session=True``; a thread records the
    process tree every 0.2 s while it runs (Ray's agents re-parent when their raylet dies, so they must be
    recorded beforehand)."""

    def __init__(self, tmp_path: Path, args: list[str], token: bool = True, extra_env: dict | None = None):
        self.tmp_path = tmp_path
        self.ray_tmp = tempfile.mkdtemp(prefix="rdp", dir="/tmp")
        env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS",)}
        env.update({"RAY_TMPDIR": self.ray_tmp, "PYTHONUNBUFFERED": "1"})
        if token:
            self.token = secrets.token_hex(32)
            tok = tmp_path / "ray_token"
            tok.write_text(self.token)
            env["RAY_AUTH_TOKEN_PATH"] = str(tok)
            env.pop("RAY_AUTH_TOKEN", None)
        env.update(extra_env or {})
        self.log_path = tmp_path / "train.log"
        self._log = self.log_path.open("w")
        self.proc = subprocess.Popen([sys.executable, "-m", "rllib_depoint.cli", "train", *args], cwd=ROOT, env=env,
                                     stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)
        self.root = psutil.Process(self.proc.pid)
        self.seen: dict[int, psutil.Process] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop.is_set():
            self.record()
            self._stop.wait(0.2)

    def record(self) -> None:
        try:
            for child in self.root.children(recursive=True):
                self.seen.setdefault(child.pid, child)
        except psutil.Error:
            pass

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def wait_for(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            assert self.proc.poll() is None, f"training exited ({self.proc.returncode}) before {what}:\n{self.log()[-4000:]}"
            assert time.monotonic() < deadline, f"no {what} within {timeout_s:.0f} s:\n{self.log()[-4000:]}"
            time.sleep(0.1)

    def alive(self) -> list[psutil.Process]:
        """Recorded processes still running (same PID and start time; zombies do not count)."""
        out = []
        for p in self.seen.values():
            try:
                if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                    out.append(p)
            except psutil.Error:
                pass
        return out

    def listening(self) -> list[dict]:
        """Listening TCP sockets of the training's processes: role, pid, address, port."""
        self.record()
        rows = []
        for p in [self.root, *self.alive()]:
            try:
                conns = p.net_connections(kind="inet")
            except psutil.Error:
                continue
            for c in conns:
                if c.status == psutil.CONN_LISTEN:
                    rows.append({"role": role(p), "pid": p.pid, "ip": c.laddr.ip, "port": c.laddr.port})
        return sorted(rows, key=lambda r: (r["role"], r["ip"], r["port"]))

    def stop_recording(self) -> None:
        self.record()
        self._stop.set()
        self._thread.join()
        self.record()

    def kill(self, sig: int, group: bool = False) -> None:
        self.stop_recording()
        (os.killpg if group else os.kill)(self.proc.pid, sig)

    def survivors(self, grace_s: float) -> list[str]:
        """What of the training is still running ``grace_s`` after it ended."""
        deadline = time.monotonic() + grace_s
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.2)
        return [f"{role(p)} (pid {p.pid})" for p in self.alive()]

    def close(self) -> None:
        """Kill whatever is left of this training (its own processes only) and remove its Ray folder."""
        self._stop.set()
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        for p in self.alive():
            try:
                p.kill()
            except psutil.Error:
                pass
        self._log.close()
        shutil.rmtree(self.ray_tmp, ignore_errors=True)


def checkpoint_iteration(run: Path) -> int | None:
    """The iteration of the run's current checkpoint (its manifest), None before the first one."""
    try:
        return json.loads((run / "checkpoints" / "latest" / "depoint_manifest.json").read_text())["iteration"]
    except (OSError, ValueError, KeyError):
        return None


def metrics_rows(run: Path) -> int:
    try:
        return max(0, len((run / "metrics.csv").read_text().splitlines()) - 1)
    except OSError:
        return 0
