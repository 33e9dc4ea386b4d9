"""No data loss: output folders never delete what the project did not write, checkpoint swaps survive a
SIGKILL at every point, and a checkpoint that is not exactly what the project saved is refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from rllib_depoint.cli import main
from rllib_depoint.experiments import checkpoints
from rllib_depoint.outputs import MARKER

ROOT = Path(__file__).resolve().parents[1]
SCEN = str(ROOT / "env" / "parabolic_1d.yaml")
BASELINE = ["baseline", "--env", SCEN, "--controller", "static", "--episodes", "2"]


def test_out_dot_with_foreign_files_is_refused_and_untouched(tmp_path, monkeypatch, capsys):
    (tmp_path / "thesis.tex").write_text("years of work")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "raw.csv").write_text("1,2")
    monkeypatch.chdir(tmp_path)
    assert main([*BASELINE, "--out", "."]) == 2
    assert "not empty and was not written by depoint" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "thesis.tex"]
    assert (tmp_path / "data" / "raw.csv").read_text() == "1,2"


def test_own_output_needs_overwrite_and_keeps_foreign_files(tmp_path, capsys):
    out = tmp_path / "b"
    assert main([*BASELINE, "--out", str(out)]) == 0
    own = json.loads((out / MARKER).read_text())
    assert own["kind"] == "baseline" and "baseline.csv" in own["files"]
    (out / "my_notes.txt").write_text("keep me")
    assert main([*BASELINE, "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    before = (out / "baseline.csv").stat().st_mtime_ns
    assert main([*BASELINE, "--controller", "follow", "--out", str(out), "--overwrite"]) == 0
    assert (out / "my_notes.txt").read_text() == "keep me"
    assert (out / "baseline.csv").stat().st_mtime_ns != before
    assert not (out / "trace_static.png").exists()  # the old run's own file, not rewritten: removed
    assert (out / "trace_follow.png").is_file()
    assert "my_notes.txt" not in json.loads((out / MARKER).read_text())["files"]


def test_out_that_is_a_file_or_under_a_file_is_refused(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main([*BASELINE, "--out", str(blocker)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert main([*BASELINE, "--out", str(blocker / "sub")]) == 2
    assert "is a file" in capsys.readouterr().err
    assert blocker.read_text() == "x"


def test_outputs_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert main([*BASELINE, "--out", str(tmp_path / "b")]) == 0
    finally:
        os.umask(old)
    assert (tmp_path / "b").stat().st_mode & 0o777 == 0o755


def _write_fake(folder: Path, payload: str) -> None:
    folder.mkdir(parents=True)
    (folder / "algorithm_state.pkl").write_text(payload)
    (folder / "learner").mkdir()
    (folder / "learner" / "weights.pt").write_text(payload * 3)


_SAVER = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from test_outputs_and_checkpoints import _write_fake
from rllib_depoint.experiments import checkpoints
root = Path({root!r})
checkpoints.save(root, int(sys.argv[1]), 10 * int(sys.argv[1]), lambda p: _write_fake(p, "iter" + sys.argv[1]))
"""


@pytest.mark.parametrize("point", checkpoints.FAULT_POINTS)
def test_checkpoint_swap_survives_sigkill_at_every_point(tmp_path, point):
    root = tmp_path / "checkpoints"
    script = _SAVER.format(tests=str(Path(__file__).parent), root=str(root))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    assert subprocess.run([sys.executable, "-c", script, "1"], env=env).returncode == 0
    killed = subprocess.run([sys.executable, "-c", script, "2"], env={**env, checkpoints.FAULT_ENV: point})
    assert killed.returncode == -9  # SIGKILL, at that point of the swap
    found = checkpoints.find_checkpoint(root)
    assert found is not None
    # the pointer's rename is the commit: before it the old checkpoint is current, after it the new one
    assert found.iteration == (2 if point in ("linked", "pruned") else 1)
    assert (found.path / "algorithm_state.pkl").read_text() == f"iter{found.iteration}"
    # and the next save cleans up whatever the interrupted one left behind
    checkpoints.save(root, 3, 30, lambda p: _write_fake(p, "iter3"))
    assert sorted(p.name for p in root.iterdir()) == ["ckpt-000003", "latest"]
    assert checkpoints.find_checkpoint(root).iteration == 3


def test_a_modified_truncated_or_padded_checkpoint_is_refused(tmp_path):
    root = tmp_path / "checkpoints"
    ck = checkpoints.save(root, 1, 10, lambda p: _write_fake(p, "ok"))
    assert checkpoints.verify(ck.path).iteration == 1
    (ck.path / "evil.pkl").write_bytes(b"cos\nsystem\n(S'echo pwned'\ntR.")
    with pytest.raises(checkpoints.CheckpointError, match="not in its manifest"):
        checkpoints.verify(ck.path)
    (ck.path / "evil.pkl").unlink()
    (ck.path / "learner" / "weights.pt").write_text("ok")  # truncated
    with pytest.raises(checkpoints.CheckpointError, match="differs from the checkpoint's manifest"):
        checkpoints.verify(ck.path)
    (ck.path / "learner" / "weights.pt").unlink()
    with pytest.raises(checkpoints.CheckpointError, match="truncated"):
        checkpoints.find_checkpoint(root)
    (ck.path / checkpoints.MANIFEST).write_text("{not json")
    with pytest.raises(checkpoints.CheckpointError, match="unreadable manifest"):
        checkpoints.verify(ck.path)


def test_evaluate_refuses_a_foreign_checkpoint_and_a_damaged_run_config(tmp_path, capsys):
    run = tmp_path / "run"
    legacy = run / "checkpoints" / "latest"  # the layout of older versions, or a hand-made folder: no manifest
    legacy.mkdir(parents=True)
    (legacy / "algorithm_state.pkl").write_bytes(b"\x80\x04junk")
    (run / "config.json").write_text(json.dumps({"scenario": {}, "policy": {}, "seed": 0, "steps": 1}))
    assert main(["evaluate", str(run), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert "no depoint_manifest.json" in err and "Traceback" not in err
    good = checkpoints.save(run / "checkpoints", 1, 10, lambda p: _write_fake(p, "ok"))
    (run / "config.json").write_text('{"scenario": {"name": ')  # truncated by hand
    assert main(["evaluate", str(good.path), "--episodes", "2"]) == 2
    assert "not a readable run config" in capsys.readouterr().err
