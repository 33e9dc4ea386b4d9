"""The Ray a command runs on: a cluster the user names, or a local one on embedded defaults."""

from __future__ import annotations

import contextlib
import os
from typing import Iterator


@contextlib.contextmanager
def ray_session(num_cpus: int = 2, address: str | None = None) -> Iterator:
    """Join the cluster at ``address`` (or ``$RAY_ADDRESS``, which a Ray job's driver has), else start a
    local Ray with ``num_cpus`` CPUs and no dashboard; an instance that is already running (a test
    session, a cluster job) is used as it is and left running."""
    import ray

    started = not ray.is_initialized()
    target = address or os.environ.get("RAY_ADDRESS")
    if started and target:
        # ray.init refuses num_cpus and the like when it connects to an existing cluster
        ray.init(address=target, log_to_driver=False, logging_level="ERROR")
    elif started:
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()
