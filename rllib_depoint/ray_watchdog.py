"""Watchdog of a local Ray: when the driver that started it dies, however it dies, its Ray goes too.

Run by ``ray_runtime.ray_session`` as ``python ray_watchdog.py <driver pid> <driver start time> <mark>``
in a session of its own (a signal to the driver's process group does not reach it), with its stdin the
read end of a pipe whose only write end the driver holds.  While the driver lives it records, about once
a second, the processes of this Ray among the driver's descendants: those whose environment carries
``DEPOINT_RAY_SESSION=<mark>`` (the GCS, the raylet and the workers inherit it; the driver sets it for the
``ray.init`` call only) and their descendants (the raylet starts its agents with an environment of its
own), and nothing else the driver may have started.  When the pipe reaches end-of-file (the driver exited or was killed, even by SIGKILL: the
kernel closes its descriptors) or the driver's PID is gone, it kills every recorded process that is still
the same process (PID and start time) and any child those have started since, then exits.

Why Ray needs it (measured with Ray 2.61 on Linux, docs/reliability.md): the processes ``ray.init``
starts itself (GCS, raylet, log monitor, dashboard) share the driver's fate through
``PR_SET_PDEATHSIG``, and the workers exit a second or two after their raylet, but the raylet's two
agents (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``) notice that the raylet is gone and then block
for 60-90 s publishing that to the GCS, which is dead too: orphans of a SIGKILLed driver for a minute
and a half, with their listening ports open.

Standalone on purpose: it imports only the standard library and psutil (a Ray dependency), and is run
as a file, not through the package, so it starts in a fraction of a second.
"""

from __future__ import annotations

import os
import select
import signal
import sys


def _same(proc, started: float) -> bool:
    import psutil

    try:
        return abs(proc.create_time() - started) < 1e-3 and proc.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


MARK_ENV = "DEPOINT_RAY_SESSION"


def _marked(proc, mark: str) -> bool:
    import psutil

    try:
        return proc.environ().get(MARK_ENV) == mark
    except psutil.Error:
        return False


def _record(procs, known: dict, seen: set, mark: str, me: int, parents: set | None = None) -> None:
    """Add to ``known`` the processes of this Ray among ``procs``: those carrying the mark, and every
    descendant of one (the raylet starts its agents with an environment of its own, without the mark)."""
    import psutil

    ray_pids = set(known) | set(parents or ())
    pending = []
    for proc in procs:
        if proc.pid == me or proc.pid in seen:
            continue
        seen.add(proc.pid)
        if _marked(proc, mark):
            known[proc.pid] = proc
            ray_pids.add(proc.pid)
        else:
            pending.append(proc)
    grew = True
    while grew and pending:
        grew = False
        for proc in list(pending):
            try:
                parent = proc.ppid()
            except psutil.Error:
                pending.remove(proc)
                continue
            if parent in ray_pids:
                known[proc.pid] = proc
                ray_pids.add(proc.pid)
                pending.remove(proc)
                grew = True
    for proc in pending:  # not (yet) known as Ray's: look again next time
        seen.discard(proc.pid)


def watch(driver_pid: int, driver_started: float, mark: str, interval_s: float = 1.0) -> int:
    import psutil

    for sig in (signal.SIGINT, signal.SIGHUP):  # Ctrl-C in the driver's terminal is the driver's business
        signal.signal(sig, signal.SIG_IGN)
    try:
        driver = psutil.Process(driver_pid)
    except psutil.Error:
        return 0
    me = os.getpid()
    known: dict[int, psutil.Process] = {}  # pid -> Process (psutil remembers its start time)
    seen: set[int] = set()
    stdin = sys.stdin.fileno()
    while True:
        ready, _, _ = select.select([stdin], [], [], interval_s)
        if ready and not os.read(stdin, 4096):
            break  # end of file: the driver's write end is closed (it exited, or was killed)
        if not _same(driver, driver_started):
            break
        try:
            _record(driver.children(recursive=True), known, seen, mark, me)
        except psutil.Error:
            break
    victims = [p for p in known.values() if p.is_running()]
    late = []
    for proc in victims:  # started since the last look (their raylet is recorded)
        try:
            late += proc.children(recursive=True)
        except psutil.Error:
            pass
    fresh: dict = {}
    _record(late, fresh, set(), mark, me, parents=set(known))
    victims += [p for pid, p in fresh.items() if pid not in known]
    for proc in victims:
        try:
            proc.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(victims, timeout=5)
    return 0


if __name__ == "__main__":
    sys.exit(watch(int(sys.argv[1]), float(sys.argv[2]), sys.argv[3], float(sys.argv[4]) if len(sys.argv) > 4 else 1.0))
