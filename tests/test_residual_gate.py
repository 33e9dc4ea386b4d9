"""The actor's gate (experiments/residual_gate.py): the residual formation's scale is chosen on validation
episodes, written with its checkpoint, and applied wherever the run's policy is loaded."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny import short_env

from rllib_depoint.cli import main
from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import SETTINGS
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.controllers import ZeroResidualController
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.experiments import checkpoints
from rllib_depoint.experiments.residual_gate import EPISODES_FILE, choose_by_rule, choose_gate, select_scale
from rllib_depoint.experiments.run_folder import GATE_FILE, load_run_policy, read_gate
from rllib_depoint.policies import load_policy_config, make_algorithm_config
from rllib_depoint.policies.export import export_policy, load_policy
from rllib_depoint.policies.inference import _acting

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")


@pytest.fixture(scope="module")
def random_residual_policy(ray_session, tmp_path_factory):
    """A no-GRU policy in the project setting whose actor has random weights: a residual that only hurts."""
    folder = tmp_path_factory.mktemp("gate") / "policy"
    scen = load_scenario(short_env(folder.parent), **SETTINGS["project"])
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
    # no GRU: the only measurement is the Kalman filter on its match (Table I's 'ours')
    assert {c["measurement"] for c in record["candidates"]} == {"kalman"} and record["measurement"] == "kalman"
    assert policy.residual_scale == 1.0  # choosing does not change the policy
    # scale 0 is the zero-residual controller exactly: the same formation on the same validation episodes
    first = record["first_episode_seed"]
    ref = run_episodes(BatchedDepointEnv(scen, num_envs=6, seed=first), ZeroResidualController(), 6, seed=first,
                       with_crb=False)
    assert by[0.0] == pytest.approx(float(ref.kalman_rmse_deg.mean()), rel=1e-12)


def test_the_one_standard_error_rule_keeps_the_base_formation_unless_the_residual_is_clearly_better():
    rng = np.random.default_rng(0)
    base = rng.normal(0.04, 0.004, size=200)
    noise = rng.normal(0.0, 0.002, size=(2, 200))
    noise -= noise.mean(axis=1, keepdims=True)  # paired differences of std 0.002 deg: one SE is 0.00014 deg
    # the residual better by 0.0001 / 0.00005 deg on the mean, within one paired standard error: the base
    slightly = np.stack([base, base - 0.0001 + noise[0], base - 0.00005 + noise[1]])
    assert choose_by_rule([0.0, 0.5, 1.0], slightly, "best") != 0  # the lowest mean is a residual ...
    assert choose_by_rule([0.0, 0.5, 1.0], slightly, "one_se") == 0  # ... but not by more than validation tells
    # better by 0.002 deg (5 %) with the same noise: the residual is kept; of two residuals within one SE of
    # each other the smaller one
    clearly = np.stack([base, base - 0.002 + noise[0], base - 0.00205 + noise[1]])
    assert choose_by_rule([0.0, 0.5, 1.0], clearly, "best") == 2
    assert choose_by_rule([0.0, 0.5, 1.0], clearly, "one_se") == 1
    # exact ties: one_se keeps the base formation, best the actor as trained
    ties = np.stack([base, base])
    assert choose_by_rule([0.0, 1.0], ties, "one_se") == 0 and choose_by_rule([0.0, 1.0], ties, "best") == 1
    # a GRU that learned nothing reports its anchor to float32 rounding: a tie, not a win
    rounding = np.stack([base, base - 1e-9 * (1 + rng.random(200))])
    assert choose_by_rule([0.0, 1.0], rounding, "one_se") == 0
    with pytest.raises(UserInputError, match="allowed one_se, best"):
        choose_by_rule([0.0, 1.0], ties, "median")


def test_ties_keep_the_actor_as_trained_under_the_best_rule(random_residual_policy):
    policy, scen = random_residual_policy
    actor = policy.modules[0].actor
    saved = {k: v.clone() for k, v in actor.state_dict().items()}
    try:
        with torch.no_grad():
            for p in actor.parameters():
                p.zero_()  # a zero actor: every scale flies the same formation
        record = select_scale(policy, scen, [0.0, 1.0], episodes=2, rule="best")
        assert record["candidates"][0]["rmse_deg"] == record["candidates"][1]["rmse_deg"]
        assert record["scale"] == 1.0
        assert select_scale(policy, scen, [0.0, 1.0], episodes=2)["scale"] == 0.0  # one_se: the base formation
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


def test_train_chooses_the_gate_and_evaluate_applies_it(tiny_run, tmp_path, capsys):
    # the session's tiny training (tests/conftest.py: project setting, a 4-episode gate); this test writes
    # gates into the run, so it works on a copy
    run = Path(shutil.copytree(tiny_run, tmp_path / "run", symlinks=True))
    record = json.loads((run / GATE_FILE).read_text())
    latest = (run / "checkpoints" / "latest").resolve()
    assert record["checkpoint"] == latest.name and record["episodes"] == 4 and record["split"] == "validation"
    assert record["rule"] == "one_se" and set(record["by_start"]) == {"random", "formation"}
    for start, rec in record["by_start"].items():  # one gate per start protocol, on the same validation episodes
        # every scale with both measurements, the classical one first (the order of simplicity)
        assert rec["start"] == start and [(c["scale"], c["measurement"]) for c in rec["candidates"]] == [
            (0.0, "kalman"), (0.0, "gru"), (0.5, "kalman"), (0.5, "gru"), (1.0, "kalman"), (1.0, "gru")]
        assert rec["first_episode_seed"] == seeds.VALIDATION.start
        assert read_gate(run, latest, start) == rec["scale"]
    assert record["scale"] == record["by_start"]["random"]["scale"]
    lines = (run / EPISODES_FILE).read_text().splitlines()
    assert lines[0] == "start,scale,measurement,episode_seed,rmse_deg" and len(lines) == 1 + 2 * 6 * 4
    assert "residual gate (random starts): scale" in (tiny_run.parent / "train_stdout.txt").read_text()
    assert read_gate(run, latest) == record["scale"]
    assert read_gate(run, latest.parent / "ckpt-999999") == 1.0  # another checkpoint: not gated

    # the rule applied again to the stored validation scores, without flying
    assert main(["gate", str(run), "--from-scores", "--rule", "best"]) == 0
    again = json.loads((run / GATE_FILE).read_text())
    assert again["rule"] == "best" and all(r["rule"] == "best" for r in again["by_start"].values())
    assert [c["rmse_deg"] for c in again["by_start"]["random"]["candidates"]] == pytest.approx(
        [c["rmse_deg"] for c in record["by_start"]["random"]["candidates"]], abs=1e-7)
    # closed by hand: the policy then flies the zero-residual formation on the same test episodes
    assert main(["gate", str(run), "--scales", "0", "--episodes", "2"]) == 0
    assert load_run_policy(latest, run).residual_scale == 0.0
    # the measurement gate: with the GRU's correction scaled by 0 the policy reports the tracker's estimate,
    # which is the Kalman filter on its own matches; export and the ONNX graph carry it
    policy = load_run_policy(latest, run)
    policy.estimate_scale = 0.0
    scen = load_scenario(json.loads((run / "config.json").read_text())["scenario"])
    first = seeds.VALIDATION.start
    from rllib_depoint.evaluation.conditions import PolicyController

    stats = run_episodes(BatchedDepointEnv(scen, num_envs=3, seed=first), PolicyController(policy), 3, seed=first,
                         with_crb=False)
    np.testing.assert_allclose(stats.own_rmse_deg, stats.kalman_rmse_deg, rtol=1e-6)
    again = load_policy(export_policy(policy, tmp_path / "kalman_measured"))
    assert again.estimate_scale == 0.0
    lay = again.modules[0].layout
    blocks = np.random.default_rng(1).normal(size=(2, lay.horizon, lay.n_features)).astype(np.float32)
    anchor = again.modules[0].estimator.anchor(torch.as_tensor(blocks))[:, -1].numpy()
    np.testing.assert_allclose(again.estimate_deg(blocks), anchor, atol=1e-6)
    import onnxruntime as ort

    from rllib_depoint.policies.onnx_export import export_onnx

    sess = ort.InferenceSession(str(export_onnx(again, tmp_path / "kalman_measured.onnx")))
    np.testing.assert_allclose(sess.run(None, {sess.get_inputs()[0].name: blocks})[1], anchor, atol=1e-5)
    assert main(["evaluate", str(run), "--episodes", "4", "--baselines", "static", "--overwrite"]) == 0
    rows = {r["controller"]: r for r in json.loads((run / "eval" / "summary.json").read_text())}
    assert "residual x0" in rows["policy"]["condition"]
    assert rows["policy"]["mean_rmse_deg"] == rows["formation"]["mean_rmse_deg"]
    # from the formation start with its own (closed) gate: the policy flies the Kalman controller's formation
    # (to float rounding: the offset actions are scaled and clipped)
    assert main(["evaluate", str(run), "--episodes", "4", "--baselines", "kalman", "--start", "formation",
                 "--out", str(tmp_path / "eval_formation")]) == 0
    rows = {r["controller"]: r for r in json.loads((tmp_path / "eval_formation" / "summary.json").read_text())}
    assert rows["policy"]["mean_rmse_deg"] == rows["formation"]["mean_rmse_deg"]
    assert rows["policy_kalman"]["mean_rmse_deg"] == pytest.approx(rows["kalman_filtered"]["mean_rmse_deg"], rel=1e-4)

    (run / GATE_FILE).write_text("{not json")
    assert main(["evaluate", str(run), "--episodes", "2", "--baselines", "static", "--overwrite"]) == 2
    assert GATE_FILE in capsys.readouterr().err


def _write_unread_checkpoint(folder: Path) -> None:
    folder.mkdir(parents=True)
    (folder / "algorithm_state.pkl").write_bytes(b"never read: the gate refuses the run before loading it")


def test_gate_refuses_a_run_without_a_residual_formation(tmp_path, capsys):
    """A paper-setting run (step actions) has nothing to gate. ``depoint train`` calls ``choose_gate`` on
    its final checkpoint (test_train_chooses_the_gate_and_evaluate_applies_it: it writes the gate); here it
    returns None and writes nothing, before the checkpoint is read, so a run folder with the paper
    setting's config and an unread checkpoint is all it needs (no training)."""
    run = tmp_path / "paper"
    run.mkdir()
    scen = load_scenario(short_env(tmp_path), **SETTINGS["paper"])
    (run / "config.json").write_text(json.dumps({
        "scenario": scen.model_dump(mode="json"), "policy": load_policy_config(POLICY).model_dump(mode="json"),
        "seed": 0, "steps": 300}))
    ckpt = checkpoints.save(run / "checkpoints", 1, 300, _write_unread_checkpoint)
    assert choose_gate(run, ckpt.path) is None
    assert not (run / GATE_FILE).exists() and not (run / EPISODES_FILE).exists()  # step actions: nothing to gate
    assert main(["gate", str(run)]) == 2
    assert "no residual formation to gate" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # outside [0, 1]: the flag's usage error (argtypes.finite_float)
        main(["gate", str(run), "--scales", "1.5"])
    assert exc.value.code == 2 and "--scales" in capsys.readouterr().err
