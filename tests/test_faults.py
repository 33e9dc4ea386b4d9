"""Faults injected into real trainings (issue 13), each survived: the driver SIGKILLed alone (resume loses
at most one checkpoint interval, MLflow gets one point per step, the killed run is marked KILLED, no Ray
process of the killed driver is left) and with its process group, SIGTERM to its process group (exit 143,
a final checkpoint, MLflow KILLED: in tests/test_security.py, after the socket checks of the same
training), a remote EnvRunner killed by PID (restarted, training goes on), non-finite
env output (dropped and counted, or a clear error), and an output folder that cannot be written.

The trainings run as subprocesses in sessions of their own (tests/ray_procs.py) with their own Ray temp
folders; only processes they started are looked at or killed."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mlflow_store import sqlite_store
from ray_procs import ROOT, Training, checkpoint_iteration, role
from tiny import POLICY, TINY, short_env

from rllib_depoint.cli import main
from rllib_depoint.experiments import checkpoints

#: seconds a killed training's Ray may take to be gone (measured: < 1 s with the watchdog; before it, the
#: DashboardAgent and RuntimeEnvAgent of a SIGKILLed driver lived 60-90 s)
GRACE_S = 5.0


def _rows(run: Path) -> list[dict]:
    return list(csv.DictReader((run / "metrics.csv").open()))


def _mlflow(uri: str):
    import mlflow

    return mlflow.tracking.MlflowClient(uri)


def test_sigkill_of_the_driver_alone_loses_at_most_one_interval_and_resumes(tmp_path, ray_session):
    """SIGKILL of the driver process only (as the OOM killer does), right after iteration 3's metrics were
    written and logged and before its checkpoint (the hook ``DEPOINT_FAULT_AT=metrics-3``): no process of
    its Ray survives it; `runs tidy` marks its MLflow run KILLED; `--resume` continues from checkpoint 2,
    replays iteration 3 without logging it twice, and ends FINISHED."""
    run, uri = tmp_path / "run", sqlite_store(tmp_path / "mlflow.db")
    train = Training(tmp_path, ["--env", short_env(tmp_path), "--policy", POLICY, "--steps", "20000", "--seed", "5",
                                "--out", str(run), "--no-progress", "--checkpoint-every-s", "0",
                                "--tracking-uri", uri, *TINY], extra_env={checkpoints.FAULT_ENV: "metrics-3"})
    try:
        train.wait_for(lambda: checkpoint_iteration(run) is not None, 240, "first checkpoint")
        assert train.proc.wait(240) == -signal.SIGKILL, train.log()[-3000:]
        train.stop_recording()
        assert train.survivors(GRACE_S) == []  # Ray's agents and workers, the watchdog: all gone
    finally:
        train.close()
    before = _rows(run)
    ckpt = checkpoints.find_checkpoint(run / "checkpoints")
    # one checkpoint interval lost (here: every iteration is checkpointed): the iteration killed before its save
    assert ckpt.iteration == 2 and [int(r["iteration"]) for r in before] == [1, 2, 3]

    client = _mlflow(uri)
    run_id = (run / "mlflow_run_id").read_text()
    assert client.get_run(run_id).info.status == "RUNNING"  # its driver could not say otherwise
    assert main(["runs", "tidy", "--tracking-uri", uri]) == 0
    assert client.get_run(run_id).info.status == "KILLED"

    target = 4 * 200
    assert main(["train", "--resume", "--out", str(run), "--steps", str(target), "--no-progress",
                 "--checkpoint-every-s", "0", "--tracking-uri", uri]) == 0
    after = _rows(run)
    assert [int(r["iteration"]) for r in after] == list(range(1, len(after) + 1))
    assert after[: ckpt.iteration] == before[: ckpt.iteration]  # history up to the checkpoint kept
    assert int(after[-1]["env_steps"]) >= target
    assert float(after[-1]["dropped_nonfinite_rows"]) == 0  # the column is there; this env is finite
    info = client.get_run(run_id).info
    assert info.status == "FINISHED"
    history = client.get_metric_history(run_id, "env_steps")
    steps = [int(m.step) for m in history]
    assert len(steps) == len(set(steps)), "replayed steps logged twice"
    assert sorted(steps) == [int(r["env_steps"]) for r in after]


def test_sigkill_of_the_process_group_leaves_no_ray_process_and_a_valid_checkpoint(tmp_path):
    """SIGKILL of the training's whole process group (a scheduler's kill): nothing of it survives, and the
    checkpoint it left verifies.  (Ray's processes run in sessions of their own, so the group signal
    reaches the driver only; they go with it through PR_SET_PDEATHSIG and the watchdog.)"""
    run = tmp_path / "run"
    train = Training(tmp_path, ["--env", short_env(tmp_path), "--policy", POLICY, "--steps", "20000",
                                "--out", str(run), "--no-progress", "--checkpoint-every-s", "0", "--no-track", *TINY])
    try:
        train.wait_for(lambda: checkpoint_iteration(run) is not None, 300, "first checkpoint")
        raylet = next(p for p in train.alive() if role(p) == "raylet")
        assert os.getsid(raylet.pid) != os.getsid(train.proc.pid)  # the group signal reaches the driver only
        train.kill(signal.SIGKILL, group=True)
        assert train.proc.wait(30) == -signal.SIGKILL
        assert train.survivors(GRACE_S) == []
    finally:
        train.close()
    assert checkpoints.find_checkpoint(run / "checkpoints").iteration >= 1


def test_a_killed_remote_env_runner_is_restarted_and_training_goes_on(ray_session, tmp_path):
    """Two remote EnvRunners; one is killed by PID after the first iteration.  RLlib marks it unhealthy,
    the TD3 step samples from the other meanwhile, Ray restarts the actor, RLlib syncs it, and the run
    reaches its target with the usual results."""
    from rllib_depoint.policies import make_algorithm_config

    # a quarter TD3 update per env step and 2 GRU epochs (TINY's): the fault and the restart are tested, not
    # learning; the loop below ends once the restarted runner is back, after fewer seconds per iteration
    cfg = make_algorithm_config(short_env(tmp_path), POLICY, seed=7, num_env_runners=2,
                                **{"td3.warmup_steps": 200, "td3.hidden": [32, 32], "estimator.hidden": 16,
                                   "td3.updates_per_env_step": 0.25, "estimator.epochs": 2})
    assert cfg.restart_failed_env_runners and cfg.max_num_env_runner_restarts >= 100
    algo = cfg.build_algo()
    try:
        first = algo.train()
        pids = algo.env_runner_group.foreach_env_runner(lambda r: os.getpid(), local_env_runner=False)
        assert len(pids) == 2 and os.getpid() not in pids
        os.kill(pids[0], signal.SIGKILL)
        results = []
        # the restarted runner needs a new worker process (imports, env, module): tens of seconds on a
        # loaded machine; training goes on with the other one meanwhile
        for _ in range(30):
            results.append(algo.train())
            if algo.env_runner_group.num_healthy_remote_env_runners() == 2 and len(results) >= 3:
                break
        assert algo.env_runner_group.num_healthy_remote_env_runners() == 2
        new_pids = algo.env_runner_group.foreach_env_runner(lambda r: os.getpid(), local_env_runner=False)
        assert pids[0] not in new_pids and pids[1] in new_pids
        last = algo.train()  # with both runners again
    finally:
        algo.stop()
    steps = [r["num_env_steps_sampled_lifetime"] for r in (first, *results, last)]
    assert all(b > a for a, b in zip(steps, steps[1:]))  # every iteration sampled, the one with the dead runner too
    for res in (*results, last):
        assert np.isfinite(res["learners"]["default_policy"]["critic_loss"])
    assert np.isfinite(last["env_runners"]["episode_return_mean"])
    assert last["td3/replay_buffer_size"] == last["td3/env_steps_lifetime"]


# --------------------------------------------------------------------------------- non-finite env output
def _nan_powers(monkeypatch, bad_episode):
    """Powers of the episodes ``bad_episode(k)`` (k-th reset of an env) become NaN at every step."""
    from rllib_depoint.env.batched import BatchedDepointEnv

    measure, reset = BatchedDepointEnv._measure, BatchedDepointEnv.reset

    def counting_reset(self, *a, **kw):
        self._test_episode = getattr(self, "_test_episode", -1) + 1
        return reset(self, *a, **kw)

    def measure_with_nan(self, draws):
        powers = measure(self, draws)
        return np.full_like(powers, np.nan) if bad_episode(getattr(self, "_test_episode", 0)) else powers

    monkeypatch.setattr(BatchedDepointEnv, "reset", counting_reset)
    monkeypatch.setattr(BatchedDepointEnv, "_measure", measure_with_nan)


def test_nonfinite_episodes_are_dropped_counted_and_training_goes_on(ray_session, tmp_path, monkeypatch, caplog):
    from rllib_depoint.policies import make_algorithm_config
    from rllib_depoint.policies.rl_modules import ACTIONS, DEP, DEP_NEXT, NEXT_OBS, OBS, REWARDS

    _nan_powers(monkeypatch, lambda k: k % 3 == 1)  # episodes 1 and 4 of 0..4: NaN powers throughout
    cfg = make_algorithm_config(short_env(tmp_path), POLICY, seed=2, num_envs_per_env_runner=1,
                                **{"td3.warmup_steps": 200, "td3.hidden": [32, 32], "estimator.hidden": 16,
                                   "td3.updates_per_env_step": 1.0})  # pinned: the counts below are asserted
    algo = cfg.build_algo()
    try:
        results = [algo.train() for _ in range(5)]
        buf = algo._buffer
        for key in (OBS, NEXT_OBS, ACTIONS, REWARDS, DEP, DEP_NEXT):
            assert np.isfinite(buf._data[key][: len(buf)]).all(), key
        learner = algo.learner_group._learner
        assert learner._num_skipped_nonfinite == 0  # nothing non-finite reached the networks
    finally:
        algo.stop()
    last = results[-1]  # one 200-step episode per iteration; iteration 1 is the warm-up
    dropped = [r["td3/dropped_nonfinite_rows_lifetime"] for r in results]
    assert dropped == [0, 200, 200, 200, 400]  # the two bad episodes, whole
    assert last["td3/dropped_nonfinite_chunks_lifetime"] == 8  # 50-step chunks
    # every sampled step is either in the buffer or counted as dropped
    assert last["td3/env_steps_lifetime"] + dropped[-1] == last["num_env_steps_sampled_lifetime"] == 1000
    assert learner._num_critic_updates >= 400
    for res in results[2:4]:  # the good episodes after the bad one trained as usual
        assert np.isfinite(res["learners"]["default_policy"]["critic_loss"])
    assert any("non-finite observations" in r.getMessage() for r in caplog.records)


def test_an_env_that_gives_only_nonfinite_values_stops_with_a_clear_error(ray_session, tmp_path, monkeypatch,
                                                                        capsys):
    _nan_powers(monkeypatch, lambda k: True)
    run = tmp_path / "run"
    code = main(["train", "--env", short_env(tmp_path), "--policy", POLICY, "--steps", "2000", "--out", str(run),
                 "--no-progress", "--no-track", *TINY])
    err = capsys.readouterr().err
    assert code == 2, err[-2000:]
    assert "non-finite observations" in err and "noise.extra_sigma_db=" in err and "parabolic_1d" in err
    assert "Traceback" not in err


def test_observations_stay_finite_when_a_measured_power_overflows(monkeypatch):
    """A power beyond float32 (an overflow upstream) is clipped to the observation space's bound instead of
    becoming inf in the observation, and a NaN action moves no UAV."""
    from rllib_depoint.env.batched import OBS_LIMIT, BatchedDepointEnv

    env = BatchedDepointEnv(str(ROOT / "env" / "parabolic_1d.yaml"), num_envs=2, seed=0)
    measure = BatchedDepointEnv._measure
    monkeypatch.setattr(BatchedDepointEnv, "_measure", lambda self, d: measure(self, d) * 0 + 1e300)
    obs = env.reset()
    before = env.positions.copy()
    obs, reward, _, _ = env.step(np.full((2, 2, 1), np.nan))
    assert np.isfinite(obs).all() and np.abs(obs).max() <= OBS_LIMIT
    assert np.isfinite(env.positions).all()
    assert np.allclose(env.positions, before)


# ------------------------------------------------------------------------------------ unwritable --out
def _cli(args: list[str], ray_tmp: Path, prefix: list[str] | None = None) -> subprocess.CompletedProcess:
    """``depoint <args>`` in a subprocess whose Ray, if it started one, would live under ``ray_tmp``."""
    env = {**os.environ, "RAY_TMPDIR": str(ray_tmp)}
    return subprocess.run([*(prefix or []), sys.executable, "-m", "rllib_depoint.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def _train_cli(out: str, ray_tmp: Path, prefix: list[str] | None = None) -> subprocess.CompletedProcess:
    return _cli(["train", "--env", str(ROOT / "env" / "parabolic_1d.yaml"), "--policy", POLICY, "--steps", "200",
                 "--out", out, "--no-progress", "--no-track", "--set", "residual_gate.episodes=4"], ray_tmp, prefix)


def _refused_before_ray(result: subprocess.CompletedProcess, ray_tmp: Path) -> None:
    assert result.returncode == 2, result.stdout[-1000:] + result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert not ray_tmp.exists(), "Ray was started"  # ray.init creates <RAY_TMPDIR>/ray first


def test_out_in_a_folder_without_write_permission_is_refused_before_ray_starts(tmp_path):
    """These machines run as root, which writes anywhere; a process without CAP_DAC_OVERRIDE (setpriv) meets
    the permission bits as any user would."""
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    drop = ["setpriv", "--inh-caps=-dac_override,-dac_read_search",
            "--bounding-set=-dac_override,-dac_read_search", "--"]
    probe = subprocess.run([*drop, "sh", "-c", f"touch {locked}/x"], capture_output=True)
    assert probe.returncode != 0  # the capability really is gone
    result = _train_cli(str(locked / "run"), tmp_path / "ray", prefix=drop)
    _refused_before_ray(result, tmp_path / "ray")
    assert "not writable" in result.stderr and str(locked) in result.stderr
    assert list(locked.iterdir()) == []


def test_out_on_a_full_disk_is_refused_before_ray_starts(tmp_path):
    """A 256 KiB tmpfs filled to the last byte, mounted in a mount namespace of the test's own
    (``unshare -m``: invisible to the rest of the machine, gone with the process)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    script = (f"mount -t tmpfs -o size=256k tmpfs {mnt} && (dd if=/dev/zero of={mnt}/fill bs=4k 2>/dev/null; true) && "
              f"exec \"$@\"")
    result = _train_cli(str(mnt / "run"), tmp_path / "ray", prefix=["unshare", "-m", "sh", "-c", script, "sh"])
    _refused_before_ray(result, tmp_path / "ray")
    assert "the disk is full" in result.stderr and str(mnt / "run") in result.stderr
    # a little space left, less than a run needs: refused too
    script2 = f"mount -t tmpfs -o size=1m tmpfs {mnt} && exec \"$@\""
    result = _train_cli(str(mnt / "run"), tmp_path / "ray", prefix=["unshare", "-m", "sh", "-c", script2, "sh"])
    _refused_before_ray(result, tmp_path / "ray")
    assert "MiB free" in result.stderr


def test_out_with_a_regular_file_in_the_way_is_refused_for_train(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "run"):
        assert main(["train", "--env", str(ROOT / "env" / "parabolic_1d.yaml"), "--policy", POLICY, "--out",
                     str(out), "--no-progress", "--no-track"]) == 2
        assert "is a file" in capsys.readouterr().err
    assert blocker.read_text() == "x"


@pytest.mark.parametrize("flag", ["--num-env-runners", "--num-learners"])
def test_num_env_runners_must_be_a_non_negative_integer(capsys, flag):
    for bad in ("-1", "two", "1.5"):
        with pytest.raises(SystemExit) as exc:
            main(["train", "--resume", "--out", "x", flag, bad])
        assert exc.value.code == 2
        assert f"{flag}: expected an integer >= 0" in capsys.readouterr().err


def test_resume_into_a_full_disk_is_refused_before_ray_starts(tmp_path):
    import json

    from rllib_depoint.env import load_scenario
    from rllib_depoint.policies.config import load_policy_config

    config = tmp_path / "config.json"  # a real run's config (resume reads it first)
    config.write_text(json.dumps({"scenario": load_scenario(str(ROOT / "env" / "parabolic_1d.yaml")).model_dump(),
                                  "policy": load_policy_config(POLICY).model_dump(), "seed": 0, "steps": 200}))
    mnt = tmp_path / "disk"
    mnt.mkdir()
    script = (f"mount -t tmpfs -o size=256k tmpfs {mnt} && mkdir {mnt}/run && cp {config} {mnt}/run/ && "
              f"(dd if=/dev/zero of={mnt}/fill bs=4k 2>/dev/null; true) && exec \"$@\"")
    result = _cli(["train", "--resume", "--out", str(mnt / "run"), "--no-progress", "--no-track"], tmp_path / "ray",
                  prefix=["unshare", "-m", "sh", "-c", script, "sh"])
    _refused_before_ray(result, tmp_path / "ray")
    assert "the disk is full" in result.stderr

