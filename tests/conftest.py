"""Shared fixtures and the suite's two tiers (CONTRIBUTING.md: "Tests").

Tiers: ``make test-fast`` runs ``-m "not system"``; ``make test`` runs that, then ``-m system``. A test is
``system`` when it is marked so (``@pytest.mark.system``, or ``pytestmark`` in its module) or, whoever
wrote it, automatically when it

* requests a fixture in SYSTEM_FIXTURES, directly or through another fixture (a Ray session, a shared
  training); or
* lives in a module that uses ``tests/ray_procs.py`` (a ``depoint train`` in a subprocess of its own).

A fast-tier test that took longer than FAST_LIMIT_S is named at the end of the run: mark it ``system``
or make it faster.

Fixtures:

* ``ray_session``: one local Ray instance for the whole test session (2 CPUs, no dashboard), shut down at
  the end; request it only in tests that build RLlib algorithms.
* ``tiny_run``: ONE tiny training for the whole session (``depoint train`` on a 200-step-episode 1D
  scenario, centralized policy, project setting, 400 env steps, no tracking): a finished run folder for
  the tests that need *a* trained run. Read it only; a test that writes into a run (``depoint evaluate``,
  a resume) copies it first: ``shutil.copytree(tiny_run, tmp_path / "run")``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from tiny import short_env

# the checkpoint-signing key (experiments/manifest_checks.py: $XDG_CONFIG_HOME/rllib-depoint/) of the
# suite's trainings lives in a folder of the session's own, not in the user's ~/.config; set before any
# Ray or subprocess starts, so that every `depoint` the tests run signs and checks with the same key
os.environ["XDG_CONFIG_HOME"] = tempfile.mkdtemp(prefix="depoint-test-config-")

ROOT = Path(__file__).resolve().parent.parent

SYSTEM_FIXTURES = {"ray_session", "tiny_run"}
FAST_LIMIT_S = 10.0

# what tiny_run trains: small nets, short warm-up, a 4-episode residual gate (the gate has its own tests), one env
# per runner (an iteration is one episode); the GRU's 20 epochs and the YAML's update ratio as shipped
TINY_TRAIN = ["--set", "td3.warmup_steps=200", "--set", "td3.hidden=[32, 32]", "--set", "estimator.hidden=16",
              "--set", "residual_gate.episodes=4", "--set", "env_runners.num_envs_per_env_runner=1"]
TINY_RUN_STEPS = 400


def _uses_subprocess_trainings(module) -> bool:
    return any(getattr(value, "__module__", None) == "ray_procs" or getattr(value, "__name__", None) == "ray_procs"
               for value in vars(module).values())


@pytest.hookimpl(tryfirst=True)  # before pytest's own -m selection reads the marks
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("system") is not None:
            continue
        module = getattr(item, "module", None)
        if SYSTEM_FIXTURES & set(getattr(item, "fixturenames", ())) or (
                module is not None and _uses_subprocess_trainings(module)):
            item.add_marker(pytest.mark.system)
    # the system tests first (a stable sort): `make test` runs both tiers on the same workers, and the long system
    # tests started first leave the short unit tests to fill the gaps at the end (xdist's worksteal scheduling)
    items.sort(key=lambda item: item.get_closest_marker("system") is None)


_slow_fast_tests: list[tuple[str, float]] = []


def pytest_runtest_logreport(report):
    if report.when == "call" and report.duration > FAST_LIMIT_S and "system" not in report.keywords:
        _slow_fast_tests.append((report.nodeid, report.duration))


def pytest_terminal_summary(terminalreporter):
    if _slow_fast_tests:
        terminalreporter.section(f"fast-tier tests over {FAST_LIMIT_S:.0f} s (mark them system or speed them up)")
        for nodeid, duration in sorted(_slow_fast_tests, key=lambda t: -t[1]):
            terminalreporter.write_line(f"{duration:7.1f} s  {nodeid}")


@pytest.fixture(scope="session")
def ray_session():
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def short_scenario(folder: Path, length: int = 200) -> Path:
    """env/parabolic_1d.yaml with ``length``-step episodes (the tiny trainings' scenario)."""
    return Path(short_env(folder, length))


def _tree(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory, ray_session) -> Path:
    """A finished run folder of one tiny training, shared by the session: read only (copy it to write).
    Beside it, ``train_stdout.txt`` holds what the training printed. At the end of the session the folder
    must be as trained (a test that wrote into it fails the session's teardown)."""
    import contextlib
    import io

    from rllib_depoint.cli import main

    base = tmp_path_factory.mktemp("tiny_run")
    out = base / "run"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(["train", "--env", str(short_scenario(base)), "--policy", str(ROOT / "policies" / "centralized.yaml"),
                     "--steps", str(TINY_RUN_STEPS), "--seed", "0", "--no-progress", "--no-track", *TINY_TRAIN,
                     "--out", str(out)])
    (base / "train_stdout.txt").write_text(printed.getvalue())
    assert code == 0, printed.getvalue()[-3000:]
    as_trained = _tree(out)
    yield out
    assert _tree(out) == as_trained, "a test wrote into tiny_run: copy it first (CONTRIBUTING.md)"


#: the land-vehicle scenario of the learned-filter fixture: 300-step episodes, steps >= 50 scored
LAND_FILTER_LENGTH, LAND_FILTER_START = 300, 50


def land_filter_scenario():
    """env/land_1d.yaml in the project setting with the fixture's episode length and start step."""
    from rllib_depoint.env import load_scenario

    return load_scenario(ROOT / "rllib_depoint" / "configs" / "env" / "land_1d.yaml", setting="project",
                         **{"episode.length": LAND_FILTER_LENGTH, "reward.start_step": LAND_FILTER_START})


@pytest.fixture(scope="session")
def land_filter(tmp_path_factory) -> Path:
    """ONE tiny learned filter for the session (depoint filter train's train_filter on the land vehicle,
    whose motion the Kalman tracker's model does not describe, so a little training beats it on validation):
    shared by tests/test_evaluate_learned_filter.py and tests/test_measure_learned_filter.py.  The folder
    may gain its gate_validation.json (and filter.onnx); nothing else may write into it."""
    import torch

    from rllib_depoint.learned_filter.train import TrainSettings, train_filter

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("filter") / "land_s0"
    s = TrainSettings(train_episodes=96, val_episodes=16, hidden=32, batch_episodes=16, max_epochs=6, patience=6,
                      max_minutes=0.6, num_envs=96, seed=0)
    record = train_filter(land_filter_scenario(), out, s, out.parent / "cache", log=lambda *_: None)
    assert record["training"]["val_rmse_deg"] < record["training"]["val_tracker_rmse_deg"]
    return out
