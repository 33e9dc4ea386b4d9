"""Shared fixtures.  ``ray_session``: one local Ray instance for the whole test session (2 CPUs, no
dashboard), shut down at the end; request it only in tests that build RLlib algorithms."""

import pytest


@pytest.fixture(scope="session")
def ray_session():
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()
