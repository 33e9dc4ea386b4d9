"""MLflow registry of trained policies on a real sqlite store: register (tags, champion rule, failure
leaves the registry as it was), evaluate and export from a models:/ URI, load by alias, serve it with
``mlflow models serve``; the training checkpoint holds the safe export that evaluation loads without
unpickling.  On the session's one tiny training (``tiny_run``)."""

from __future__ import annotations

import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import cloudpickle
import numpy as np
import onnxruntime as ort
import pytest
import torch
from mlflow_store import sqlite_store

from rllib_depoint.cli import main
from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.experiments import checkpoints
from rllib_depoint.policies import load_inference_policy
from rllib_depoint.policies.export import load_policy
from rllib_depoint.tracking import registry

ROOT = Path(__file__).resolve().parents[1]
NAME = "depoint-parabolic-1d-2uav"
CHAMP = f"models:/{NAME}@champion"


@pytest.fixture(scope="module")
def run(tiny_run):
    """The session's tiny training (tests/conftest.py: a 400-step training on 200-step episodes), which
    these tests only read: register, evaluate, export and serve it."""
    return tiny_run


@pytest.fixture
def store(tmp_path, monkeypatch):
    (tmp_path / "store").mkdir()
    (tmp_path / "cwd").mkdir()
    uri = sqlite_store(tmp_path / "store" / "mlflow.db")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path / "cwd")
    return uri


def _client(uri):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=uri, registry_uri=uri)


def _snapshot(uri):
    """Everything the registry shows: models, their tags and aliases, versions and their tags."""
    c = _client(uri)
    out = {}
    for m in c.search_registered_models():
        versions = {v.version: dict(v.tags) for v in c.search_model_versions(f"name='{m.name}'")}
        out[m.name] = {"tags": dict(m.tags), "aliases": dict(m.aliases), "versions": versions}
    return out


def _obs(policy, n, seed=20_000_123):
    env = BatchedDepointEnv(load_scenario(policy.meta["scenario"]), num_envs=n, seed=seed)
    obs = env.reset()
    for _ in range(7):  # a few steps in: blocks with history
        obs, *_ = env.step(policy.act(obs))
    return np.asarray(obs, np.float32)


def _gated(run: Path):
    """The run's policy as it is registered: its checkpoint with the run's gate (residual_gate.py) applied."""
    from rllib_depoint.experiments.run_folder import load_run_policy

    return load_run_policy(checkpoints.find_checkpoint(run / "checkpoints").path, run)


def test_checkpoint_holds_the_safe_export_and_evaluate_uses_it(run, monkeypatch):
    ckpt = checkpoints.find_checkpoint(run / "checkpoints")
    manifest = json.loads((ckpt.path / checkpoints.MANIFEST).read_text())["files"]
    assert {"policy/policy.json", "policy/policy.safetensors"} <= set(manifest)  # hashed with the checkpoint
    safe = load_policy(ckpt.path / "policy")
    ref = load_inference_policy(ckpt.path)  # the RLlib checkpoint (unpickles)
    obs = _obs(safe, 9)
    assert np.array_equal(safe.act(obs), ref.act(obs)) and np.array_equal(safe.estimate_deg(obs), ref.estimate_deg(obs))
    assert safe.meta["scenario"]["episode"]["length"] == 200 and safe.structure == "centralized"

    from rllib_depoint.experiments.evaluate import evaluate_policy

    expected = evaluate_policy(run, episodes=3, baselines=())  # reference, before unpickling is forbidden

    def refuse(*a, **k):
        raise AssertionError("evaluate unpickled something")

    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule

    for target, attr in ((pickle, "loads"), (pickle, "load"), (cloudpickle, "loads"), (torch, "load"),
                         (MultiRLModule, "from_checkpoint")):
        monkeypatch.setattr(target, attr, refuse)
    rows = evaluate_policy(run, episodes=3, baselines=())
    assert rows == expected and rows[0]["controller"] == "policy"


def test_register_tags_and_champion_rule(run, store, capsys):
    t0 = time.monotonic()
    assert main(["register", str(run)]) == 0
    out = capsys.readouterr().out
    assert f"models:/{NAME}/1" in out and "no champion yet" in out
    c = _client(store)
    v1 = c.get_model_version_by_alias(NAME, "champion")
    assert str(v1.version) == "1"
    tags = v1.tags
    assert (tags["depoint.aut"], tags["depoint.dims"], tags["depoint.n_uavs"]) == ("parabolic", "1", "2")
    assert tags["depoint.structure"] == "centralized" and tags["depoint.setting"] == "project"  # every command's default setting
    assert tags["depoint.eval_episodes"] == "100" and tags["depoint.eval_seeds"].startswith("validation 20000000")
    # the tag is the standard evaluation: recomputed here on the same episodes
    with registry.downloaded_policy(CHAMP) as (folder, mv):
        assert str(mv.version) == "1"
        again = registry.standard_evaluation(folder)
    assert float(tags["depoint.rmse_deg"]) == pytest.approx(again["rmse_deg"], abs=1e-6)
    assert c.get_registered_model(NAME).tags["depoint.aut"] == "parabolic"
    model_meta = c.get_model_version(NAME, "1")
    assert model_meta.run_id  # logged in an MLflow run
    print(f"first registration {time.monotonic() - t0:.1f} s", file=sys.stderr)

    # the same policy again: not better -> kept without the alias, and the command says why
    assert main(["register", str(run)]) == 0
    out = capsys.readouterr().out
    assert "not champion" in out and "is not better than champion v1" in out
    assert str(c.get_model_version_by_alias(NAME, "champion").version) == "1"
    assert "is not better" in c.get_model_version(NAME, "2").tags["depoint.champion_decision"]

    # a champion whose per-episode scores are worse (its tag says so): the new version takes the alias
    c.set_model_version_tag(NAME, "1", "depoint.episode_rmse_deg", ",".join(["99.0"] * 100))  # worse on every episode
    assert main(["register", str(run)]) == 0
    assert "champion moves" in capsys.readouterr().out
    assert str(c.get_model_version_by_alias(NAME, "champion").version) == "3"

    # a champion scored under another protocol is re-evaluated on these episodes (same policy: a tie)
    c.set_model_version_tag(NAME, "3", "depoint.eval_protocol", "older protocol")
    c.set_model_version_tag(NAME, "3", "depoint.rmse_deg", "99.0")
    assert main(["register", str(run)]) == 0
    out = capsys.readouterr().out
    assert "re-evaluated" in out and "not better" in out
    assert str(c.get_model_version_by_alias(NAME, "champion").version) == "3"

    # --name: another model; a name that holds another antenna's policies is refused
    assert main(["register", str(run), "--name", "lab-dish"]) == 0
    assert str(c.get_model_version_by_alias("lab-dish", "champion").version) == "1"
    capsys.readouterr()
    c.set_registered_model_tag("lab-dish", "depoint.aut", "ula")
    assert main(["register", str(run), "--name", "lab-dish"]) == 2
    assert "depoint.aut='ula'" in capsys.readouterr().err
    assert main(["register", str(run), "--name", "bad/name"]) == 2
    assert "--name 'bad/name'" in capsys.readouterr().err


@pytest.mark.parametrize("failing", ["set_model_version_tag", "set_registered_model_alias"])
def test_failed_registration_leaves_the_registry_as_it_was(run, store, monkeypatch, failing):
    from mlflow.tracking import MlflowClient

    assert main(["register", str(run)]) == 0
    runs_before = {r.info.run_id for r in _client(store).search_runs(
        [_client(store).get_experiment_by_name(registry.EXPERIMENT).experiment_id])}
    c = _client(store)
    c.set_model_version_tag(NAME, "1", "depoint.episode_rmse_deg", ",".join(["99.0"] * 100))  # the next one would win
    before = _snapshot(store)

    def crash(self, *a, **k):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(MlflowClient, failing, crash)
    with pytest.raises(RuntimeError, match="injected"):
        registry.register_run(run)
    monkeypatch.undo()
    assert _snapshot(store) == before  # no half-made version, champion unchanged
    exp = c.get_experiment_by_name(registry.EXPERIMENT).experiment_id
    assert {r.info.run_id for r in c.search_runs([exp])} == runs_before  # its MLflow run deleted too

    # a model this call would have created is removed again as well
    monkeypatch.setattr(MlflowClient, failing, crash)
    with pytest.raises(RuntimeError):
        registry.register_run(run, name="fresh-model")
    monkeypatch.undo()
    assert "fresh-model" not in _snapshot(store)


def test_evaluate_and_export_a_registered_model(run, store, tmp_path, capsys):
    assert main(["register", str(run)]) == 0
    # evaluated like the run folder: the same policy on the same test episodes gives the same table
    assert main(["evaluate", CHAMP, "--episodes", "4", "--baselines", "static", "--out", str(tmp_path / "ev")]) == 0
    assert main(["evaluate", str(run), "--episodes", "4", "--baselines", "static", "--out", str(tmp_path / "er")]) == 0
    from_model = json.loads((tmp_path / "ev" / "summary.json").read_text())
    from_run = json.loads((tmp_path / "er" / "summary.json").read_text())
    assert {"policy", "policy_gru", "static"} <= {r["controller"] for r in from_model}
    assert [(r["controller"], r["mean_rmse_deg"]) for r in from_model] == \
        [(r["controller"], r["mean_rmse_deg"]) for r in from_run]
    assert (tmp_path / "ev" / "report.md").stat().st_size > 0
    # default output folder for a model source
    assert main(["evaluate", f"models:/{NAME}/1", "--episodes", "2", "--baselines"]) == 0
    assert (Path(f"eval_{NAME}_v1") / "summary.json").is_file()

    # loaded by alias through MLflow (the pyfunc from code) it gives the local policy's actions
    import mlflow

    model = mlflow.pyfunc.load_model(CHAMP)
    local = _gated(run)
    obs = _obs(local, 6)
    pred = model.predict(obs)
    assert pred.shape == (6, 2) and pred.dtype == np.float32
    assert np.array_equal(pred, local.act(obs).reshape(6, -1))
    sig = model.metadata.signature
    assert list(sig.inputs.to_dict()[0]["tensor-spec"]["shape"]) == [-1, *obs.shape[1:]]
    assert model.metadata.get_input_schema() is not None
    import yaml

    files = Path(mlflow.artifacts.download_artifacts(f"models:/{NAME}/1", dst_path=str(tmp_path / "mm")))
    flavor = yaml.safe_load((files / "MLmodel").read_text())["flavors"]["python_function"]
    assert flavor["loader_module"] == "mlflow.pyfunc.loaders.code_model"  # models from code
    assert not list(files.rglob("*.pkl")) and (files / "pyfunc_model.py").is_file()  # nothing pickled
    assert not list(files.rglob("__pycache__"))
    # the store's artifacts live beside the sqlite file, not in the working directory
    assert not (Path.cwd() / "mlruns").exists() and (Path(store[len("sqlite:///"):]).parent / "mlruns").is_dir()
    reqs = Path(mlflow.artifacts.download_artifacts(f"models:/{NAME}/1/requirements.txt",
                                                    dst_path=str(tmp_path / "rq"))).read_text()
    assert "torch==" in reqs and "safetensors==" in reqs

    # ONNX for flight, from the run and from the model URI: onnxruntime gives the torch actions
    capsys.readouterr()
    for source, path in ((str(run), tmp_path / "run.onnx"), (CHAMP, tmp_path / "model.onnx")):
        assert main(["export", source, "--onnx", str(path)]) == 0
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        for b in (1, 7):
            o = _obs(local, b, seed=20_000_500 + b)
            a, est = sess.run(None, {"obs": o})
            np.testing.assert_allclose(a, local.act(o).reshape(b, -1), rtol=0, atol=1e-5)
            np.testing.assert_allclose(est, local.estimate_deg(o), rtol=0, atol=1e-5)
    assert main(["export", str(run), "--onnx", str(tmp_path / "run.onnx")]) == 2  # exists: needs --overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main(["export", str(run), "--onnx", str(tmp_path / "run.onnx"), "--overwrite"]) == 0
    foreign = tmp_path / "foreign.onnx"
    foreign.write_bytes(b"not mine")
    assert main(["export", str(run), "--onnx", str(foreign), "--overwrite"]) == 2
    assert "not written by depoint" in capsys.readouterr().err and foreign.read_bytes() == b"not mine"
    assert main(["export", str(run), "--onnx", str(tmp_path / "x.txt")]) == 2


BAD_URIS = [
    ("models:/", "malformed"),
    ("models:/a/b/c", "malformed"),
    ("models:/x@", "malformed"),
    ("models:nope", "malformed"),
    (f"models:/{NAME}-typo@champion", "no registered model"),
    (f"models:/{NAME}@best", "has no alias 'best'"),
    (f"models:/{NAME}/42", "has no version 42"),
]


def test_bad_model_uris_exit_2_naming_the_uri(run, store, capsys):
    assert main(["register", str(run)]) == 0  # one registry for all cases: real name, real alias
    capsys.readouterr()
    for uri, message in BAD_URIS:
        assert main(["evaluate", uri, "--episodes", "2"]) == 2, uri
        err = capsys.readouterr().err
        assert message in err and repr(uri) in err, (uri, err)
        assert main(["export", uri, "--onnx", "p.onnx"]) == 2, uri
        assert message in capsys.readouterr().err, uri
    assert not Path("p.onnx").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_mlflow_models_serve_returns_the_policy_actions(run, store, tmp_path):
    assert main(["register", str(run)]) == 0
    port = _free_port()
    venv_bin = str(Path(sys.executable).parent)  # mlflow execs `uvicorn` from PATH
    env = {**os.environ, "MLFLOW_TRACKING_URI": store, "PATH": venv_bin + os.pathsep + os.environ.get("PATH", "")}
    mlflow_bin = str(Path(venv_bin) / "mlflow")
    log = (tmp_path / "serve.log").open("w")
    proc = subprocess.Popen([mlflow_bin, "models", "serve", "-m", CHAMP, "--env-manager", "local",
                             "--host", "127.0.0.1", "--port", str(port)], env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 180
        while True:
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()[-3000:]
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/ping", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            assert time.monotonic() < deadline, "server did not come up"
            time.sleep(0.5)
        local = _gated(run)
        obs = _obs(local, 5)
        req = urllib.request.Request(f"http://127.0.0.1:{port}/invocations",
                                     data=json.dumps({"inputs": obs.tolist()}).encode(),
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=60) as r:
            body = json.loads(r.read())
        got = np.asarray(body["predictions"], np.float32)
        assert got.shape == (5, 2)
        assert np.array_equal(got, local.act(obs).reshape(5, -1))
        # a block of the wrong shape is refused by the signature, not answered
        bad = urllib.request.Request(f"http://127.0.0.1:{port}/invocations",
                                     data=json.dumps({"inputs": obs[:, :, :3].tolist()}).encode(),
                                     headers={"Content-Type": "application/json"})
        with pytest.raises(urllib.error.HTTPError) as info:
            urllib.request.urlopen(bad, timeout=60)
        assert info.value.code == 400
    finally:
        # the server's own process group (uvicorn and its worker): TERM, then KILL what is left
        for sig, wait in ((signal.SIGTERM, 20), (signal.SIGKILL, 10)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait)
                break
            except subprocess.TimeoutExpired:
                continue
        log.close()


def test_model_names_uris_and_bad_register_input(run, tmp_path, capsys):
    ura = load_scenario("env/ura_2d.yaml", n_uavs=3).model_dump()
    assert registry.model_name_for(ura) == "depoint-ura-2d-3uav"
    assert registry.model_name_for(load_scenario("env/parabolic_1d.yaml").model_dump()) == NAME
    custom = {"name": "Lab dish", "aut": {"kind": "parabolic"}, "geometry": {"dims": 2, "n_uavs": 4}}
    assert registry.model_name_for(custom) == "depoint-lab-dish-2d-4uav"
    assert registry.parse_model_uri(CHAMP) == (NAME, "champion", None)
    assert registry.parse_model_uri(f"models:/{NAME}/7") == (NAME, None, "7")
    assert main(["register", str(run), "--tracking-uri", "none"]) == 2
    assert "needs a tracking URI" in capsys.readouterr().err
    assert main(["register", str(tmp_path / "nowhere"), "--tracking-uri", f"sqlite:///{tmp_path}/m.db"]) == 2
    assert "does not exist" in capsys.readouterr().err
