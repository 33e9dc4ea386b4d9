"""A trained learned filter in the measurement path (``depoint measure / serve --learned-filter DIR``,
``MeasurementSession(learned_filter=DIR)``): on a session flown in the Kalman controller's formation it
delivers the ``depoint evaluate --learned-filter`` column's estimates for the same episode, gated by the
filter's stored validation gate; a bad folder, a filter of another scenario, no gate and a session off
the filter's formation exit 2 naming the field, nothing written.  The filter is conftest's ``land_filter``
(the tiny land-vehicle filter test_evaluate_learned_filter scores)."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from conftest import land_filter_scenario
from test_evaluate_bayes_scan import export, scenario
from test_measure import _evaluate_estimates

from rllib_depoint.cli import main
from rllib_depoint.env import BatchedDepointEnv
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.learned_filter.baseline import GATE_FILE, learned_filter_condition, load_checked_filter
from rllib_depoint.learned_filter.baseline import validation_gate as choose_gate
from rllib_depoint.learned_filter.bayes_base import BayesBase
from rllib_depoint.learned_filter.data import PHASE_STEPS, filter_scenario
from rllib_depoint.learned_filter.model import LearnedFilter, save_filter
from rllib_depoint.learned_filter.train import TrainSettings
from rllib_depoint.measure.chain import check_session, load_measuring_policy, measure_session
from rllib_depoint.measure.format import read_session, write_session
from rllib_depoint.measure.learned import FORMATION_TOL_DEG, MeasuringFilter, filter_measuring_policy
from rllib_depoint.measure.server import SessionStore
from rllib_depoint.measure.session import MeasurementSession
from rllib_depoint.measure.simulate import simulate_sessions

EPISODES = 2


@pytest.fixture(scope="module")
def gated(land_filter):
    """The filter with its gate chosen (what depoint filter export / evaluate --learned-filter keep)."""
    cfg = filter_scenario(land_filter_scenario())
    gate = choose_gate(land_filter, *load_checked_filter(land_filter, cfg), cfg)
    assert gate["use_learned"]  # a little training beats the Kalman tracker on the land vehicle's validation
    return land_filter


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """The first test episodes flown in the Kalman controller's formation (depoint simulate --env)."""
    out = tmp_path_factory.mktemp("sessions")
    return simulate_sessions(out, EPISODES, cfg=land_filter_scenario())


class _Keep:
    """evaluate's controller, keeping the measurement run_episodes asks it for after every step."""

    def __init__(self, inner):
        self.inner, self.name, self.estimates = inner, inner.name, []

    def initial_positions_deg(self, env):
        return self.inner.initial_positions_deg(env)

    def reset(self, env):
        self.inner.reset(env)

    def act(self, obs, env):
        return self.inner.act(obs, env)

    def estimate_deg(self, obs):
        est = self.inner.estimate_deg(obs)
        self.estimates.append(est)
        return est


def _evaluate_column(folder) -> np.ndarray:
    """The evaluate --learned-filter column's per-step measurement (E, T, d) on the first test episodes."""
    env = BatchedDepointEnv(filter_scenario(land_filter_scenario()), num_envs=EPISODES)
    condition, _ = learned_filter_condition(env, folder)
    keep = _Keep(condition.controller)
    run_episodes(env, keep, EPISODES, seed=int(seeds.TEST.seeds(1)[0]), with_crb=False, with_kalman=False)
    return np.stack(keep.estimates, axis=1)


def _series(folder: Path) -> dict[str, np.ndarray]:
    with (folder / "depointing.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_measure_with_the_filter_delivers_evaluates_column(gated, sessions, tmp_path, capsys):
    ev = _evaluate_column(gated)
    policy = export(tmp_path / "policy", land_filter_scenario())
    for i, session in enumerate(sessions):
        out = tmp_path / f"m{i}"
        # the policy only names the scenario: the filter measures, in its own formation
        args = ["measure", str(session), "--learned-filter", str(gated), "--out", str(out)]
        assert main(args + (["--policy", str(policy)] if i else [])) == 0
        s = _series(out)
        # row 0 is the reset's measurement; run_episodes asks after every step: rows 1..
        np.testing.assert_allclose(s["depointing_deg"][1:], ev[i, :, 0], rtol=0, atol=1e-6)
        assert np.abs(s["depointing_deg"] - s["tracker_depointing_deg"]).max() > 1e-3  # the correction acts
        assert s["flew_suggested"][1:].all()  # its suggestions are the Kalman controller's formation, flown
        figs = json.loads((out / "measurement.json").read_text())
        assert figs["estimator"]["name"] == "learned_filter" and "validation gate chose it" in figs["estimator"]["why"]
        assert figs["estimator"]["gate"] == json.loads((gated / GATE_FILE).read_text())
        assert "Estimator: **learned_filter**" in (out / "report.md").read_text()
    assert "validation gate chose it" in capsys.readouterr().err


def test_a_gate_that_kept_the_base_delivers_the_kalman_posterior(gated, sessions, tmp_path):
    folder = tmp_path / "f"
    shutil.copytree(gated, folder)
    gate = json.loads((folder / GATE_FILE).read_text())
    (folder / GATE_FILE).write_text(json.dumps({**gate, "use_learned": False}))
    out = tmp_path / "m"
    assert main(["measure", str(sessions[0]), "--learned-filter", str(folder), "--out", str(out)]) == 0
    s = _series(out)
    assert np.array_equal(s["depointing_deg"], s["tracker_depointing_deg"])
    est = json.loads((out / "measurement.json").read_text())["estimator"]
    assert est["name"] == "kalman" and "kept its base" in est["why"]


def test_the_session_api_steps_the_same_and_refuses_a_row_off_the_formation(gated, sessions, tmp_path):
    raw = read_session(sessions[0])
    offline = tmp_path / "m"
    assert main(["measure", str(sessions[0]), "--learned-filter", str(gated), "--out", str(offline)]) == 0
    s = _series(offline)
    session = MeasurementSession(None, learned_filter=gated)
    assert session.estimator["name"] == "learned_filter"
    for k in range(160):
        if k == 20:  # a row off the suggestion is refused and changes nothing
            with pytest.raises(UserInputError, match="row 20, column 'uav1_deg'.*Kalman controller's formation"):
                session.step(raw.positions[k] + np.array([[0.0], [2 * FORMATION_TOL_DEG]]), raw.powers[k])
        est, nxt = session.step(raw.positions[k], raw.powers[k])
        assert est[0] == s["depointing_deg"][k]
        assert nxt[:, 0].tolist() == [s["suggested_next_uav0_deg"][k], s["suggested_next_uav1_deg"][k]]
    assert len(session.chain.ctl.base.rows) < 2 * PHASE_STEPS  # what the filter consumed is dropped: bounded memory


def _other_scenario_policy(tmp_path):
    return export(tmp_path / "policy_p1d", scenario("parabolic_1d", n_uavs=2, length=300, start=50))


@pytest.mark.parametrize("case, expected", [
    ("missing", "does not exist"),
    ("corrupt_json", "filter.json: not a learned filter record"),
    ("no_gate", "no gate_validation.json for these weights"),
    ("stale_gate", "no gate_validation.json for these weights"),
    ("corrupt_gate", "gate_validation.json is not a gate record"),
    ("other_scenario", "field scenario."),
    ("off_formation", "row 30, column 'uav0_deg'"),
    ("neither", "measure needs --policy"),
])
def test_bad_input_exits_2_naming_the_field(gated, sessions, tmp_path, capsys, case, expected):
    folder, session, extra = tmp_path / "f", sessions[0], []
    if case != "missing":
        shutil.copytree(gated, folder)
    if case == "corrupt_json":
        (folder / "filter.json").write_text("{not json")
    elif case == "no_gate":
        (folder / GATE_FILE).unlink()
    elif case == "stale_gate":
        gate = json.loads((folder / GATE_FILE).read_text())
        (folder / GATE_FILE).write_text(json.dumps({**gate, "weights_sha256": "0" * 64}))
    elif case == "corrupt_gate":
        (folder / GATE_FILE).write_text("{half")
    elif case == "other_scenario":
        extra = ["--policy", str(_other_scenario_policy(tmp_path))]
    elif case == "off_formation":
        raw = read_session(session)
        raw.positions[30, 0, 0] += 0.3
        session = write_session(tmp_path / "moved.csv", raw)
    out = tmp_path / "m"
    args = ["measure", str(session), "--out", str(out), *extra]
    assert main(args + ([] if case == "neither" else ["--learned-filter", str(folder)])) == 2
    err = capsys.readouterr().err
    assert expected in err, err
    assert case == "neither" or "--learned-filter" in err, err
    assert not out.exists()  # nothing written
    if case == "no_gate":
        assert not (folder / GATE_FILE).exists()  # the measurement never chooses a gate


def test_the_server_store_measures_with_the_filter(gated, sessions):
    """``depoint serve --learned-filter``'s sessions (``server.SessionStore``): the filter's measurement per
    step, a row off the formation refused (the route answers 422 with this message), the session unchanged."""
    raw = read_session(sessions[1])
    mf = MeasuringFilter(gated, land_filter_scenario())
    store = SessionStore(filter_measuring_policy(mf), max_sessions=2, idle_timeout_s=3600, learned=mf)
    alone = MeasurementSession(None, learned_filter=gated)
    sid = store.open()
    for k in range(30):
        if k == 10:
            with pytest.raises(UserInputError, match="row 10, column 'uav0_deg'"):
                store.step(sid, (raw.positions[k] - 0.5).tolist(), raw.powers[k].tolist())
        (est, nxt), steps = store.step(sid, raw.positions[k].tolist(), raw.powers[k].tolist())
        want_est, want_nxt = alone.step(raw.positions[k], raw.powers[k])
        assert steps == k + 1 and np.array_equal(est, want_est) and np.array_equal(nxt, want_nxt)


@pytest.mark.parametrize("name, n_uavs", [("land_1d", None), ("ship_2d", None)])
def test_a_vehicle_or_ship_session_replays_as_evaluate_flies_it(name, n_uavs, tmp_path):
    """The replay takes a vehicle's or ship's motion (it only draws the truth, which the recording's powers
    replace): a session a policy flew on it measures as evaluate's rollout (an untrained GRU policy)."""
    cfg = scenario(name, n_uavs=n_uavs, length=40, start=10)
    policy = export(tmp_path / "policy", cfg)
    mp = load_measuring_policy(str(policy))
    ev = _evaluate_estimates(mp, 1)
    raw = read_session(simulate_sessions(tmp_path, 1, policy=mp)[0])
    result = measure_session(check_session(raw, mp), mp)
    assert np.abs(result["estimate_deg"][1:] - ev[0]).max() <= 1e-6
    assert result["flew_suggested"][1:].all()


def test_a_filter_on_a_bayes_base_is_refused(tmp_path, sessions, capsys):
    cfg, base = land_filter_scenario(), BayesBase()
    names = base.feature_names(cfg.geometry.n_uavs, cfg.geometry.dims)
    meta = {"scenario": filter_scenario(cfg).model_dump(mode="json"), "features": names,
            "settings": asdict(TrainSettings(val_episodes=2, num_envs=2)), "base_tracker": base.record(),
            "training": {"val_episodes": 2}}
    save_filter(LearnedFilter(len(names), 1, hidden=8), tmp_path / "f", meta)
    out = tmp_path / "m"
    assert main(["measure", str(sessions[0]), "--learned-filter", str(tmp_path / "f"), "--out", str(out)]) == 2
    assert "field 'base_tracker' is 'bayes_powers'" in capsys.readouterr().err and not out.exists()
