"""Issue 22, data loss and security: no command unpickles a checkpoint the user did not ask to trust, no
marker makes a command delete a file it did not write, no results table is replaced by an emptier one, no
non-finite float flag, and the round's tracebacks end in exit 2 naming the field.  One tiny training for
the whole module (``run``), copied where a test damages it."""

from __future__ import annotations

import hashlib
import json
import pickle
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.cli import main
from rllib_depoint.errors import UserInputError
from rllib_depoint.experiments import checkpoints
from rllib_depoint.outputs import MARKER

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")
SCEN = str(ROOT / "env" / "parabolic_1d.yaml")


@pytest.fixture
def run(tiny_run):
    """The session's tiny training (conftest.py: project setting, so a residual to gate), read only: every
    test that damages a run copies it (``_copy``)."""
    assert json.loads((tiny_run / "config.json").read_text())["scenario"]["action"]["base"] != "none"
    return tiny_run


def _copy(run: Path, dest: Path) -> tuple[Path, Path]:
    shutil.copytree(run, dest, symlinks=True)
    return dest, (dest / "checkpoints" / "latest").resolve()


class _Bomb:
    """A pickle that writes ``path`` when it is loaded: what a hostile checkpoint holds."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return exec, (f"open({self.path!r}, 'w').write('unpickled')",)


def _rehash(ckpt: Path) -> None:
    """What an attacker (or an old version) does: a format-1 manifest listing every file with its hash."""
    old = json.loads((ckpt / checkpoints.MANIFEST).read_text())
    files = {str(p.relative_to(ckpt)): hashlib.sha256(p.read_bytes()).hexdigest()
             for p in sorted(ckpt.rglob("*")) if p.is_file() and p.name != checkpoints.MANIFEST}
    (ckpt / checkpoints.MANIFEST).write_text(json.dumps({"format": 1, "iteration": old["iteration"],
                                                         "env_steps": old["env_steps"], "files": files}))


def test_a_checkpoint_without_its_safe_export_is_never_unpickled(run, tmp_path, capsys):
    probe = tmp_path / "probe"
    pickle.loads(pickle.dumps(_Bomb(probe)))  # the planted pickle is live: loading it writes its file
    assert probe.read_text() == "unpickled"
    victim, ckpt = _copy(run, tmp_path / "victim")
    marker = tmp_path / "marker"
    shutil.rmtree(ckpt / "policy")
    planted = sorted(ckpt.rglob("*.pkl"))
    assert planted, "RLlib's checkpoint holds pickles"
    for p in planted:
        p.write_bytes(pickle.dumps(_Bomb(marker)))
    _rehash(ckpt)
    assert checkpoints.verify(ckpt).path == ckpt  # the hash list verifies: only the loader can refuse it
    store = f"sqlite:///{tmp_path / 'mlflow.db'}"
    for argv in (["evaluate", str(victim), "--episodes", "2", "--out", str(tmp_path / "eval")],
                 ["export", str(victim), "--onnx", str(tmp_path / "p.onnx")],
                 ["gate", str(victim), "--episodes", "2"],
                 ["register", str(victim), "--tracking-uri", store],
                 ["export-policy", str(victim)]):  # the opt-in, without its flag
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "--trust-pickle" in err and "Traceback" not in err, (argv, err)
        assert not marker.exists(), f"{argv[0]} unpickled the checkpoint"
    assert not (tmp_path / "eval").exists() and not (tmp_path / "p.onnx").exists()
    # the refusal names the way out; what it would have run is what the old fallback loaded
    from rllib_depoint.policies import load_inference_policy

    with pytest.raises(Exception):  # noqa: B017 - the bomb returns None where RLlib expects its data
        load_inference_policy(ckpt)
    assert marker.read_text() == "unpickled"


def test_export_policy_with_trust_pickle_restores_an_own_old_checkpoint(run, tmp_path, capsys):
    from rllib_depoint.policies.export import load_policy

    mine, ckpt = _copy(run, tmp_path / "mine")
    before = load_policy(ckpt / "policy")
    lay = before.modules[0].layout
    obs = np.random.default_rng(0).normal(size=(3, lay.horizon, lay.n_features)).astype(np.float32)
    shutil.rmtree(ckpt / "policy")  # a checkpoint as versions before the safe export wrote it
    _rehash(ckpt)
    assert main(["evaluate", str(mine), "--episodes", "2", "--out", str(tmp_path / "e1")]) == 2
    assert "export-policy" in capsys.readouterr().err
    assert main(["export-policy", str(mine), "--trust-pickle"]) == 0
    manifest = json.loads((ckpt / checkpoints.MANIFEST).read_text())
    assert manifest["format"] == 2 and "policy/policy.safetensors" in manifest["files"]
    assert checkpoints.verify(ckpt).signed
    after = load_policy(ckpt / "policy")
    np.testing.assert_allclose(after.act(obs), before.act(obs), atol=1e-6)  # the same actor, from the pickle
    assert main(["evaluate", str(mine), "--episodes", "2", "--out", str(tmp_path / "e2")]) == 0


def test_the_manifest_catches_a_swapped_config_or_policy_and_resume_needs_a_signature(run, tmp_path, capsys):
    manifest = json.loads(((run / "checkpoints" / "latest") / checkpoints.MANIFEST).read_text())
    assert manifest["format"] == 2 and manifest["config_sha256"] and manifest["hmac"]
    dtype, shape = next(iter(manifest["policy_tensors"].values()))  # the safetensors header, name -> [dtype, shape]
    assert dtype == "F32" and all(isinstance(n, int) for n in shape)
    # a config.json edited after training (or a checkpoint copied in from another run)
    other, _ = _copy(run, tmp_path / "other")
    saved = json.loads((other / "config.json").read_text())
    saved["seed"] = 99
    (other / "config.json").write_text(json.dumps(saved))
    assert main(["evaluate", str(other), "--episodes", "2", "--out", str(tmp_path / "e")]) == 2
    assert "config_sha256" in capsys.readouterr().err
    # policy weights of another shape under a rehashed file list
    swapped, ckpt = _copy(run, tmp_path / "swapped")
    from safetensors.torch import load_file, save_file

    weights = ckpt / checkpoints.POLICY_WEIGHTS
    tensors = load_file(str(weights))
    name = next(iter(tensors))
    tensors[name] = tensors[name].reshape(-1)[:-1].clone() if tensors[name].numel() > 1 else tensors[name].repeat(2)
    save_file(tensors, str(weights))
    data = json.loads((ckpt / checkpoints.MANIFEST).read_text())
    data["files"][checkpoints.POLICY_WEIGHTS] = hashlib.sha256(weights.read_bytes()).hexdigest()
    (ckpt / checkpoints.MANIFEST).write_text(json.dumps(data))
    with pytest.raises(checkpoints.CheckpointError, match="policy_tensors"):
        checkpoints.verify(ckpt)
    # a rehashed (unsigned) manifest: --resume would unpickle it, so it asks for --trust-pickle first
    unsigned, ckpt = _copy(run, tmp_path / "unsigned")
    _rehash(ckpt)
    assert not checkpoints.verify(ckpt).signed
    assert main(["train", "--resume", "--out", str(unsigned), "--no-progress", "--no-track"]) == 2
    err = capsys.readouterr().err
    assert "not signed with your key" in err and "--trust-pickle" in err


def test_resume_of_a_checkpoint_of_another_shape_is_exit_2(run, tmp_path, capsys):
    """A checkpoint whose networks do not fit the run's config (here an old, unhashed manifest and an
    edited config.json) fails in RLlib's restore with a TypeError; the user gets exit 2."""
    other, ckpt = _copy(run, tmp_path / "other")
    saved = json.loads((other / "config.json").read_text())
    saved["policy"]["td3"]["hidden"] = [8]
    saved["policy"]["estimator"]["hidden"] = 4
    (other / "config.json").write_text(json.dumps(saved))
    _rehash(ckpt)  # format 1: no config hash to catch the edit
    metrics = (other / "metrics.csv").read_bytes()
    assert main(["train", "--resume", "--trust-pickle", "--out", str(other), "--steps", "800", "--no-progress",
                 "--no-track"]) == 2
    err = capsys.readouterr().err
    assert "does not restore into the algorithm" in err and "Traceback" not in err
    assert (other / "metrics.csv").read_bytes() == metrics


def test_a_residual_gate_json_that_is_a_folder_is_refused(run, tmp_path, capsys):
    gated, _ = _copy(run, tmp_path / "gated")
    (gated / "residual_gate.json").unlink()
    (gated / "residual_gate.json").mkdir()
    assert main(["evaluate", str(gated), "--episodes", "2", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "residual_gate.json is not a file" in err and not (tmp_path / "e").exists()
    assert main(["gate", str(gated), "--episodes", "2"]) == 2
    assert "residual_gate.json is not a file" in capsys.readouterr().err
    assert (gated / "residual_gate.json").is_dir()


@pytest.mark.system  # four baseline runs
def test_an_output_marker_never_deletes_what_the_command_did_not_write(tmp_path):
    out = tmp_path / "D"
    base = ["baseline", "--env", SCEN, "--episodes", "2", "--out", str(out)]
    assert main([*base, "--controller", "static"]) == 0
    marker = json.loads((out / MARKER).read_text())
    assert marker["sha256"]["baseline.csv"] == hashlib.sha256((out / "baseline.csv").read_bytes()).hexdigest()
    victim, absolute, target = tmp_path / "victim.txt", tmp_path / "abs_victim.txt", tmp_path / "linked.txt"
    for f in (victim, absolute, target):
        f.write_text("the user's")
    (out / "link.txt").symlink_to(target)
    (out / "edited.png").write_text("mine now")
    digest = {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in (victim, absolute, target)}
    marker["files"] += ["../victim.txt", str(absolute), "link.txt", "edited.png", "sub/../../victim.txt"]
    marker["sha256"].update({"../victim.txt": digest[str(victim)], str(absolute): digest[str(absolute)],
                             "link.txt": digest[str(target)], "edited.png": "0" * 64,
                             "sub/../../victim.txt": digest[str(victim)]})
    (out / MARKER).write_text(json.dumps(marker))
    (out / "trace_static.png").write_bytes(b"changed by the user")  # the command's own file, changed since
    with pytest.warns(UserWarning, match="ignored and kept"):
        assert main([*base, "--controller", "follow", "--overwrite"]) == 0
    for f in (victim, absolute, target):
        assert f.read_text() == "the user's"
    assert (out / "link.txt").is_symlink() and (out / "edited.png").read_text() == "mine now"
    assert (out / "trace_static.png").read_bytes() == b"changed by the user"  # not as written: kept
    assert (out / "trace_follow.png").is_file()
    # a marker from before the hashes: its files are kept (replaced only where the command writes them again)
    old = json.loads((out / MARKER).read_text())
    (out / MARKER).write_text(json.dumps({"kind": old["kind"], "files": old["files"]}))
    with pytest.warns(UserWarning, match="without a recorded hash"):
        assert main([*base, "--controller", "static", "--overwrite"]) == 0
    assert (out / "trace_follow.png").is_file()
    # a folder of the user's where the command writes a file: refused, not removed
    (out / "baseline.csv").unlink()
    (out / "baseline.csv").mkdir()
    (out / "baseline.csv" / "mine.txt").write_text("kept")
    assert main([*base, "--controller", "static", "--overwrite"]) == 2
    assert (out / "baseline.csv" / "mine.txt").read_text() == "kept"


def _results_copy(folder: Path) -> Path:
    folder.mkdir()
    for name in ("table1.csv", "table1.md", "beyond_paper.csv", "beyond_paper.md"):
        shutil.copyfile(ROOT / "docs" / "results" / name, folder / name)
    return folder


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_reproduce_refuses_a_mistyped_or_foreign_runs_folder_and_keeps_the_results(run, tmp_path, capsys):
    results = _results_copy(tmp_path / "results")
    before = _snapshot(results)
    typo = tmp_path / "runs" / "tabel1"
    for extra in (["--reevaluate"], ["--report-only"], ["--report-only", "--table", "beyond"],
                  ["--reevaluate", "--table", "beyond"]):
        assert main(["reproduce", *extra, "--runs", str(typo), "--results", str(results)]) == 2, extra
        err = capsys.readouterr().err
        assert "--runs" in err and "holds no run of the selected rows" in err and "Traceback" not in err
    assert not typo.exists() and _snapshot(results) == before
    a_file = tmp_path / "runs.txt"
    a_file.write_text("not a folder")
    assert main(["reproduce", "--reevaluate", "--runs", str(a_file), "--results", str(results)]) == 2
    assert "is a file" in capsys.readouterr().err and a_file.read_text() == "not a folder"
    # a run trained on another configuration, where the row's seed-0 run belongs
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "1d_uav_parabolic_s0").symlink_to(run)
    assert main(["reproduce", "--report-only", "--rows", "1d_uav_parabolic", "--seeds", "1", "--runs", str(foreign),
                 "--results", str(results)]) == 2
    assert "not trained for their row" in capsys.readouterr().err
    assert _snapshot(results) == before


def test_reproduce_names_a_run_without_checkpoint_and_never_writes_an_emptier_table(tmp_path, capsys):
    from rllib_depoint.env import load_scenario
    from rllib_depoint.env.config import DEFAULT_SETTING
    from rllib_depoint.experiments.reproduce_rows import ROWS, _policy_file, _scenario_file
    from rllib_depoint.policies import load_policy_config

    row = ROWS["1d_uav_parabolic"]
    runs = tmp_path / "runs"
    run = runs / "1d_uav_parabolic_s0"
    run.mkdir(parents=True)  # a matching run whose training never saved a checkpoint
    scen = load_scenario(_scenario_file(row.env), setting=DEFAULT_SETTING, n_uavs=row.n_uavs, **row.env_overrides)
    pol = load_policy_config(_policy_file(row.policy), **row.overrides)
    (run / "config.json").write_text(json.dumps({"scenario": scen.model_dump(mode="json"),
                                                 "policy": pol.model_dump(mode="json"), "seed": 0, "steps": 10}))
    results = _results_copy(tmp_path / "results")
    before = _snapshot(results)
    args = ["reproduce", "--report-only", "--rows", "1d_uav_parabolic", "--seeds", "1", "--runs", str(runs),
            "--results", str(results)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "1d_uav_parabolic_s0 has no checkpoint" in err  # named, not skipped silently
    assert "filled row" in err and "--overwrite-results" in err
    assert _snapshot(results) == before
    assert main([*args, "--overwrite-results"]) == 0  # told to: the table of one empty row
    assert (results / "table1.csv").read_text().count("\n") == 2


def test_every_float_flag_is_finite_and_in_range(run, capsys):
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "rllib_depoint").rglob("*.py")
                 if re.search(r"(?<![\w.])type=float\b", p.read_text())]  # not dtype=float
    assert offenders == []  # every float flag goes through argtypes.finite_float
    for bad in ("nan", "inf", "-inf", "-1", "-0.5", "soon"):  # 0 is allowed: a checkpoint every iteration
        with pytest.raises(SystemExit) as exc:
            main(["train", "--env", SCEN, "--policy", POLICY, "--checkpoint-every-s", bad])
        assert exc.value.code == 2
        assert "--checkpoint-every-s" in capsys.readouterr().err
    for bad in ("nan", "1.5", "-0.1"):
        with pytest.raises(SystemExit) as exc:
            main(["gate", str(run), "--scales", "0", bad])
        assert exc.value.code == 2 and "--scales" in capsys.readouterr().err
    from rllib_depoint.experiments.train import train_run

    with pytest.raises(UserInputError, match="--checkpoint-every-s"):  # the library call too
        train_run(SCEN, POLICY, run.parent / "never", 10, 0, checkpoint_every_s=float("nan"))
    assert not (run.parent / "never").exists()


@pytest.mark.system  # loads and checks a shipped sweep twice
def test_sweep_out_that_is_a_file_is_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("mine")
    for out in (blocker, blocker / "sub"):
        assert main(["sweep", str(ROOT / "tune" / "network.yaml"), "--out", str(out), "--tracking-uri", "none"]) == 2
        err = capsys.readouterr().err
        assert "--out" in err and "is a file" in err and "Traceback" not in err
    assert blocker.read_text() == "mine"
