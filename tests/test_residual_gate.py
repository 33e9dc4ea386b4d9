"""The actor's gate (experiments/residual_gate.py): the residual formation's scale is chosen on validation
episodes, written with its checkpoint, and applied wherever the run's policy is loaded."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from rllib_depoint.cli import main
from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import SETTINGS
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.controllers import ZeroResidualController
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.experiments.residual_gate import GATE_FILE, load_run_policy, read_gate, select_scale
from rllib_depoint.policies import make_algorithm_config
from rllib_depoint.policies.export import export_policy, load_policy
from rllib_depoint.policies.inference import _acting

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")
TINY = ["--set", "td3.warmup_steps=200", "--set", "td3.hidden=[32, 32]", "--set", "estimator.hidden=16",
        "--set", "residual_gate.episodes=4"]


def _short_env(folder: Path) -> str:
    p = folder / "short.yaml"
    p.write_text((ROOT / "env" / "parabolic_1d.yaml").read_text().replace("length: 1000", "length: 200"))
    return str(p)


@pytest.fixture(scope="module")
def random_residual_policy(ray_session, tmp_path_factory):
    """A no-GRU policy in the project setting whose actor has random weights: a residual that only hurts."""
    folder = tmp_path_factory.mktemp("gate") / "policy"
    scen = load_scenario(_short_env(folder.parent), **SETTINGS["project"])
    algo = make_algorithm_config(scen, POLICY, seed=3, env_steps_per_iteration=200, **{
        "td3.hidden": [16], "td3.warmup_steps": 100, "estimator.kind": "none"}).build_algo()
    try:
        mrm = algo.learner_group._learner.module
        g = torch.Generator().manual_seed(0)
        with torch.no_grad():
            for p in _acting({k: mrm[k] for k in mrm.keys()})[0].actor.parameters():
                p.copy_(torch.randn(p.shape, generator=g) * 3.0)  # saturated: residuals at +-offset_range
        export_policy(algo, folder)
    finally:
        algo.stop()
    return load_policy(folder), scen


def test_the_gate_closes_on_a_residual_that_hurts_and_scores_on_validation_episodes(random_residual_policy):
    policy, scen = random_residual_policy
    record = select_scale(policy, scen, [1.0, 0.0, 0.5], episodes=6)
    by = {r["scale"]: r["rmse_deg"] for r in record["candidates"]}
    assert list(by) == [0.0, 0.5, 1.0] and record["scale"] == 0.0
    assert by[0.0] < by[1.0]
    assert record["split"] == "validation" and record["first_episode_seed"] in seeds.VALIDATION
    assert record["score"] == "kalman_on_match"  # no GRU: the Kalman filter on its match, Table I's 'ours'
    assert policy.residual_scale == 1.0  # choosing does not change the policy
    # scale 0 is the zero-residual controller exactly: the same formation on the same validation episodes
    first = record["first_episode_seed"]
    ref = run_episodes(BatchedDepointEnv(scen, num_envs=6, seed=first), ZeroResidualController(), 6, seed=first,
                       with_crb=False)
    assert by[0.0] == pytest.approx(float(ref.kalman_rmse_deg.mean()), rel=1e-12)


def test_ties_keep_the_actor_as_trained(random_residual_policy):
    policy, scen = random_residual_policy
    actor = policy.modules[0].actor
    saved = {k: v.clone() for k, v in actor.state_dict().items()}
    try:
        with torch.no_grad():
            for p in actor.parameters():
                p.zero_()  # a zero actor: every scale flies the same formation
        record = select_scale(policy, scen, [0.0, 1.0], episodes=2)
        assert record["candidates"][0]["rmse_deg"] == record["candidates"][1]["rmse_deg"]
        assert record["scale"] == 1.0
    finally:
        actor.load_state_dict(saved)


def test_a_scaled_policy_exports_and_loads_with_its_gate(random_residual_policy, tmp_path):
    policy, _ = random_residual_policy
    lay = policy.modules[0].layout
    blocks = (np.random.default_rng(0).normal(size=(3, lay.horizon, lay.n_features)) * 1.5).astype(np.float32)
    full = policy.act(blocks)
    policy.residual_scale = 0.25
    try:
        assert np.allclose(policy.act(blocks), 0.25 * full, atol=1e-7)
        folder = export_policy(policy, tmp_path / "gated")
        again = load_policy(folder)
        assert again.residual_scale == 0.25 and np.allclose(again.act(blocks), 0.25 * full, atol=1e-7)
        # the flight graph carries the gate too
        import onnxruntime as ort

        from rllib_depoint.policies.onnx_export import export_onnx

        onnx_path = export_onnx(again, tmp_path / "gated.onnx")
        sess = ort.InferenceSession(str(onnx_path))
        out = sess.run(None, {sess.get_inputs()[0].name: blocks})[0]
        assert np.allclose(out.reshape(full.shape), 0.25 * full, atol=1e-5)
    finally:
        policy.residual_scale = 1.0
    meta = json.loads((folder / "policy.json").read_text())
    meta["residual_scale"] = 2
    (folder / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(UserInputError, match=r"residual_scale 2: allowed a number in \[0, 1\]"):
        load_policy(folder)


def test_train_chooses_the_gate_and_evaluate_applies_it(tmp_path, ray_session, capsys):
    env, run = _short_env(tmp_path), tmp_path / "run"
    assert main(["train", "--env", env, "--policy", POLICY, "--setting", "project", "--steps", "400",
                 "--out", str(run), "--no-progress", "--no-track", *TINY]) == 0
    record = json.loads((run / GATE_FILE).read_text())
    latest = (run / "checkpoints" / "latest").resolve()
    assert record["checkpoint"] == latest.name and record["episodes"] == 4 and record["split"] == "validation"
    assert [c["scale"] for c in record["candidates"]] == [0.0, 0.5, 1.0]
    assert "residual gate: scale" in capsys.readouterr().out
    assert read_gate(run, latest) == record["scale"]
    assert read_gate(run, latest.parent / "ckpt-999999") == 1.0  # another checkpoint: not gated

    # closed by hand: the policy then flies the zero-residual formation on the same test episodes
    assert main(["gate", str(run), "--scales", "0", "--episodes", "2"]) == 0
    assert load_run_policy(latest, run).residual_scale == 0.0
    assert main(["evaluate", str(run), "--episodes", "4", "--baselines", "static", "--overwrite"]) == 0
    rows = {r["controller"]: r for r in json.loads((run / "eval" / "summary.json").read_text())}
    assert rows["policy"]["condition"].endswith("residual x0")
    assert rows["policy"]["mean_rmse_deg"] == rows["formation"]["mean_rmse_deg"]

    (run / GATE_FILE).write_text("{not json")
    assert main(["evaluate", str(run), "--episodes", "2", "--baselines", "static", "--overwrite"]) == 2
    assert GATE_FILE in capsys.readouterr().err


def test_gate_refuses_a_run_without_a_residual_formation(tmp_path, ray_session, capsys):
    env, run = _short_env(tmp_path), tmp_path / "paper"
    assert main(["train", "--env", env, "--policy", POLICY, "--setting", "paper", "--steps", "300",
                 "--out", str(run), "--no-progress", "--no-track", *TINY]) == 0
    assert not (run / GATE_FILE).exists()  # step actions: nothing to gate
    capsys.readouterr()
    assert main(["gate", str(run)]) == 2
    assert "no residual formation to gate" in capsys.readouterr().err
    assert main(["gate", str(run), "--scales", "1.5"]) == 2
    assert "scales" in capsys.readouterr().err
