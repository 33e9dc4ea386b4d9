"""Safe policy export (safetensors + JSON) and the ONNX export for flight.

Every structure (centralized, ctde_joint, ctde_local, the no-GRU ablation, both settings) is exported
from a live algorithm whose acting weights and normalisation buffers were set to random values, loaded
back with ``load_policy`` while every unpickling entry point raises, and compared action for action and
estimate for estimate with the RLlib modules themselves.
"""

from __future__ import annotations

import json
import pickle

import cloudpickle
import numpy as np
import onnxruntime as ort
import pytest
import torch

from rllib_depoint.env import load_scenario
from rllib_depoint.env.config import SETTINGS
from rllib_depoint.errors import UserInputError
from rllib_depoint.policies import load_inference_policy, make_algorithm_config
from rllib_depoint.policies.export import JSON_NAME, WEIGHTS_NAME, export_policy, load_policy
from rllib_depoint.policies.inference import _acting

SMALL = {"td3.hidden": [32, 24], "td3.batch_size": 64, "td3.warmup_steps": 300, "estimator.hidden": 16}

CASES = {
    "centralized": ("centralized", "paper", {}),
    "centralized_project": ("centralized", "project", {}),
    "ctde_joint": ("ctde_joint", "paper", {}),
    "ctde_local": ("ctde_local", "project", {}),
    "ctde_local_paper": ("ctde_local", "paper", {}),
    "no_gru": ("centralized", "paper", {"estimator.kind": "none"}),
}


def _randomize(algo, seed: int) -> None:
    """Random acting weights and buffers (positive where they divide), so nothing is at its init value."""
    g = torch.Generator().manual_seed(seed)
    mrm = algo.learner_group._learner.module
    for m in _acting({k: mrm[k] for k in mrm.keys()}):
        for part in (m.estimator, m.featurizer, m.actor):
            if part is None:
                continue
            with torch.no_grad():
                for name, t in list(part.named_parameters()) + list(part.named_buffers()):
                    if not t.is_floating_point():
                        continue
                    r = torch.randn(t.shape, generator=g)
                    if "std" in name or "scale" in name:
                        t.copy_(r.abs() + 0.3)
                    else:
                        t.copy_(r * 0.4)


@pytest.fixture(scope="module")
def algos(ray_session):
    built = {}
    try:
        for i, (key, (structure, setting, extra)) in enumerate(CASES.items()):
            scen = load_scenario("env/parabolic_1d.yaml", **SETTINGS[setting])
            algo = make_algorithm_config(scen, f"policies/{structure}.yaml", seed=5,
                                         env_steps_per_iteration=300, **{**SMALL, **extra}).build_algo()
            _randomize(algo, seed=100 + i)
            built[key] = algo
        yield built
    finally:
        for algo in built.values():
            algo.stop()


def _blocks(policy, n: int, seed: int) -> np.ndarray:
    lay = policy.modules[0].layout
    return (np.random.default_rng(seed).normal(size=(n, lay.horizon, lay.n_features)) * 1.5).astype(np.float32)


@pytest.fixture
def no_unpickling(monkeypatch):
    """Every way a checkpoint could be unpickled raises while the test body loads policies."""
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModule

    def refuse(*args, **kwargs):
        raise AssertionError("unpickling / RLlib checkpoint loading was called")

    for target, name in ((pickle, "loads"), (pickle, "load"), (pickle, "Unpickler"), (cloudpickle, "loads"),
                         (cloudpickle, "load"), (torch, "load"), (MultiRLModule, "from_checkpoint")):
        monkeypatch.setattr(target, name, refuse)
    yield


@pytest.mark.parametrize("case", list(CASES))
def test_loaded_policy_acts_and_estimates_exactly_like_the_original(case, algos, tmp_path, no_unpickling):
    algo = algos[case]
    structure = CASES[case][0]
    folder = export_policy(algo, tmp_path / "policy")
    assert sorted(p.name for p in folder.iterdir()) == [JSON_NAME, WEIGHTS_NAME]
    meta = json.loads((folder / JSON_NAME).read_text())
    assert meta["structure"] == structure and meta["format_version"] == 1
    assert len(meta["modules"]) == (1 if structure == "centralized" else 2)
    assert meta["modules"][0]["hidden"] == [32, 24]
    assert meta["estimator"]["kind"] == ("none" if case == "no_gru" else "gru")
    assert meta["scenario_summary"]["setting"] == CASES[case][1]
    assert meta["action"]["mode"] == ("offset" if CASES[case][1] == "project" else "step")

    loaded = load_policy(folder)  # pickle & co. raise here (fixture)
    # the reference: the RLlib modules, through the (already loaded) algorithm, not through a file
    ref = load_inference_policy(algo)
    for seed, n in ((1, 1), (2, 7), (3, 33)):
        obs = _blocks(loaded, n, seed)
        a_ref, a = ref.act(obs), loaded.act(obs)
        assert a.shape == (n, 2, 1) and np.abs(a).max() > 1e-3  # non-trivial actions
        assert np.array_equal(a, a_ref)
        e_ref, e = ref.estimate_deg(obs), loaded.estimate_deg(obs)
        if case == "no_gru":
            assert e is None and e_ref is None and not loaded.has_estimator
        else:
            assert np.array_equal(e, e_ref)
            assert np.array_equal(loaded.act(obs), a_ref)  # the act() that reuses the GRU pass: same
    # an InferencePolicy exports too (and a loaded one again): same decisions
    again = load_policy(export_policy(loaded, tmp_path / "again"))
    from_ref = load_policy(export_policy(ref, tmp_path / "from_ref", scenario=algo.config.scenario_config()))
    obs = _blocks(loaded, 5, 9)
    assert np.array_equal(again.act(obs), ref.act(obs)) and np.array_equal(from_ref.act(obs), ref.act(obs))
    assert from_ref.structure == structure and again.meta["scenario"] == meta["scenario"]


def test_bad_exports_are_refused_with_a_named_reason(algos, tmp_path):
    folder = export_policy(algos["centralized"], tmp_path / "p")
    with pytest.raises(UserInputError, match="already holds a policy export"):
        export_policy(algos["centralized"], folder)
    with pytest.raises(UserInputError, match="not an exported policy"):
        load_policy(tmp_path / "missing")
    meta = json.loads((folder / JSON_NAME).read_text())
    (folder / JSON_NAME).write_text(json.dumps({**meta, "format_version": 99}))
    with pytest.raises(UserInputError, match="format_version 99"):
        load_policy(folder)
    (folder / JSON_NAME).write_text(json.dumps(meta))
    data = bytearray((folder / WEIGHTS_NAME).read_bytes())
    data[-3] ^= 0xFF
    (folder / WEIGHTS_NAME).write_bytes(bytes(data))
    with pytest.raises(UserInputError, match="differs from the sha256"):
        load_policy(folder)
    # a JSON that describes other modules than the weights hold
    other = export_policy(algos["centralized"], tmp_path / "q")
    meta = json.loads((other / JSON_NAME).read_text())
    meta["modules"][0]["hidden"] = [32, 32]
    (other / JSON_NAME).write_text(json.dumps(meta))
    with pytest.raises(UserInputError, match="do not match the modules"):
        load_policy(other)


@pytest.mark.parametrize("case", ["centralized_project", "ctde_local", "no_gru"])
def test_onnx_graph_gives_the_torch_policy_actions(case, algos, tmp_path):
    from rllib_depoint.policies.onnx_export import METADATA_KEY, export_onnx

    policy = load_policy(export_policy(algos[case], tmp_path / "policy"))
    path = export_onnx(policy, tmp_path / "policy.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [o.name for o in sess.get_outputs()] == (["actions"] if case == "no_gru" else ["actions", "estimate_deg"])
    assert METADATA_KEY in sess.get_modelmeta().custom_metadata_map
    for batch in (1, 7):  # one graph, dynamic batch dimension
        obs = _blocks(policy, batch, 20 + batch)
        out = sess.run(None, {"obs": obs})
        a = policy.act(obs).reshape(batch, -1)
        assert out[0].shape == a.shape and np.abs(a).max() > 1e-3
        np.testing.assert_allclose(out[0], a, rtol=0, atol=1e-5)
        if case != "no_gru":
            np.testing.assert_allclose(out[1], policy.estimate_deg(obs), rtol=0, atol=1e-5)
