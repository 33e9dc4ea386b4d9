"""``depoint filter export DIR``: the learned filter's GRU step as ONNX (features + state in, correction +
new state out), run by onnxruntime equal to torch to float32 rounding (1e-5 deg asked) on real steps, and
what ``depoint measure / serve --backend onnx --learned-filter`` runs.  System tier: the dynamo export
traces for ~15 s.  The filter is conftest's ``land_filter``."""

from __future__ import annotations

import json
import shutil

import numpy as np
import onnx
import pytest
import torch
from conftest import land_filter_scenario
from safetensors.torch import save_file

from rllib_depoint.cli import main
from rllib_depoint.errors import UserInputError
from rllib_depoint.learned_filter.baseline import GATE_FILE
from rllib_depoint.learned_filter.data import collect
from rllib_depoint.learned_filter.model import load_filter
from rllib_depoint.learned_filter.onnx_export import METADATA_KEY, ONNX_FILE, OnnxFilter
from rllib_depoint.measure.format import read_session
from rllib_depoint.measure.session import MeasurementSession
from rllib_depoint.measure.simulate import simulate_sessions

pytestmark = pytest.mark.system

STEPS = 60


@pytest.fixture(scope="module")
def exported(land_filter, tmp_path_factory):
    """A copy of the filter, exported (and gated) by the CLI."""
    folder = tmp_path_factory.mktemp("exported") / "land_s0"
    shutil.copytree(land_filter, folder)
    assert main(["filter", "export", str(folder)]) == 0
    return folder


def test_onnxruntime_equals_torch_on_real_steps(exported):
    model, _ = load_filter(exported)
    ort_filter = OnnxFilter(exported, exported / ONNX_FILE)
    feats = collect(land_filter_scenario(), "test", 3)["features"][:, :STEPS]  # (3, T, F): batch 3, the state carried
    with torch.no_grad():
        want, want_state = model(torch.as_tensor(feats))
    state, got = None, []
    for t in range(STEPS):  # the graph's own step, its state fed back
        y, state = ort_filter.step(feats[:, t], state)
        got.append(y)
    got = np.stack(got, axis=1)
    assert np.abs(got - want.numpy()).max() <= 1e-5  # degrees
    assert np.abs(state - want_state.numpy()).max() <= 1e-5
    assert np.abs(want.numpy()).max() > 1e-3  # a correction that acts, not zeros agreeing
    # what the file says it is: the weights (the gate's key) and the inputs it takes
    props = {p.key: p.value for p in onnx.load(str(exported / ONNX_FILE)).metadata_props}
    meta = json.loads(props[METADATA_KEY])
    assert meta["weights_sha256"] == json.loads((exported / GATE_FILE).read_text())["weights_sha256"]
    assert len(meta["features"]) == model.n_features and meta["scenario"] == "land_1d"
    assert json.loads((exported / GATE_FILE).read_text())["use_learned"]  # export chose the gate


def test_the_onnx_backend_measures_a_session_as_torch(exported, tmp_path):
    session = simulate_sessions(tmp_path, 1, cfg=land_filter_scenario())[0]
    raw = read_session(session)
    by = {b: MeasurementSession(None, backend=b, learned_filter=exported) for b in ("torch", "onnx")}
    for k in range(120):
        (e_t, n_t), (e_o, n_o) = (by[b].step(raw.positions[k], raw.powers[k]) for b in ("torch", "onnx"))
        assert np.abs(e_t - e_o).max() <= 1e-5
        assert np.abs(n_t - n_o).max() <= 1e-5


def test_export_refuses_to_overwrite_and_a_stale_onnx_is_refused(exported, tmp_path, capsys):
    assert main(["filter", "export", str(exported)]) == 2  # filter.onnx is there
    assert "--overwrite" in capsys.readouterr().err
    other = tmp_path / "other"
    shutil.copytree(exported, other)
    weights = load_filter(other)[0].state_dict()
    weights["head.2.bias"] += 0.01  # retrained weights: the old graph no longer describes them
    save_file({k: v.contiguous() for k, v in weights.items()}, str(other / "filter.safetensors"))
    with pytest.raises(UserInputError, match="export again"):
        OnnxFilter(other, other / ONNX_FILE)
