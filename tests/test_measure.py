"""``depoint simulate`` / ``depoint measure`` and ``MeasurementSession`` (issue 21): on a session the policy flew,
the measurement equals ``depoint evaluate``'s chain for the same episode to 1e-9 deg; bad sessions are refused
with the column or row named (exit 2); a gap is reported, not filled.  The session's tiny training (tiny_run)."""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.cli import main
from rllib_depoint.env import BatchedDepointEnv
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.conditions import PolicyController
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.measure import chain as chain_mod
from rllib_depoint.measure.chain import check_session, load_measuring_policy, measure_session
from rllib_depoint.measure.format import read_session
from rllib_depoint.measure.session import MeasurementSession
from rllib_depoint.measure.simulate import simulate_sessions

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")


@pytest.fixture(scope="module")
def run(tiny_run):
    """The session's tiny training (conftest.tiny_run: 400 steps on a 200-step-episode scenario, project
    setting, ``short.yaml`` beside it): read only; every output here goes to tmp_path."""
    return tiny_run


class _Recording(PolicyController):
    """evaluate's controller, keeping the measurement run_episodes asks it for after every step."""

    def __init__(self, policy):
        super().__init__(policy)
        self.estimates = []

    def estimate_deg(self, obs):
        est = super().estimate_deg(obs)
        self.estimates.append(est)
        return est


def _evaluate_estimates(mp, episodes: int, num_envs: int | None = None) -> np.ndarray:
    """The measurement evaluate's rollout delivers on the first test episodes, (E, T, d), ``num_envs`` at a
    time (default all: evaluate's batches)."""
    first = int(seeds.TEST.seeds(episodes)[0])
    env = BatchedDepointEnv(mp.cfg, num_envs=num_envs or episodes, seed=first)
    ctl = _Recording(mp.policy)
    run_episodes(env, ctl, episodes, seed=first, with_crb=False)
    n_batches = -(-episodes // env.num_envs)
    t = len(ctl.estimates) // n_batches  # run_episodes asks after every step, batch after batch
    return np.concatenate([np.stack(ctl.estimates[b * t:(b + 1) * t], axis=1) for b in range(n_batches)])[:episodes]


def _series(folder: Path) -> dict[str, np.ndarray]:
    with (folder / "depointing.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_measure_on_a_policy_flown_session_equals_evaluate(run, tmp_path, capsys):
    mp = load_measuring_policy(str(run))
    ev = _evaluate_estimates(mp, 3)
    assert main(["simulate", "--policy", str(run), "--episodes", "3", "--out", str(tmp_path / "s")]) == 0
    files = sorted((tmp_path / "s").glob("*.csv"))
    assert [f.name for f in files] == [f"session_test_{seeds.TEST.start + i}.csv" for i in range(3)]
    for i in (0, 2):
        out = tmp_path / f"m{i}"
        assert main(["measure", str(files[i]), "--policy", str(run), "--out", str(out), "--format", "parquet"]) == 0
        s = _series(out)
        # row 0 is the formation's first measurement (before the first step); evaluate scores the steps after it
        assert np.abs(s["depointing_deg"][1:] - ev[i, :, 0]).max() <= 1e-9
        assert s["flew_suggested"][1:].all()  # the policy flew the session: its suggestions are the positions
        import pyarrow.parquet as pq

        table = pq.read_table(out / "depointing.parquet").to_pydict()
        assert np.array_equal(table["depointing_deg"], s["depointing_deg"])
        report = (out / "report.md").read_text()
        for figure in ("RMS / p95 / p99 / peak", "time beyond 0.2°", "time beyond 0.5°", "error RMS", "flew them"):
            assert figure in report
        assert (out / "depointing.png").stat().st_size > 10_000
        figs = json.loads((out / "measurement.json").read_text())
        assert figs["settle_rows"] == 51  # evaluate's steps >= reward.start_step (50): rows from 51
        assert figs["truth"]["rms_error_deg"] == pytest.approx(np.sqrt(np.mean(s["error_deg"][51:] ** 2)), rel=1e-9)


def test_the_grus_measurement_and_the_residual_formation_equal_evaluate_too(run, tmp_path):
    """The tiny run's gate keeps the tracker's estimate and no residual: here the GRU and the residual act.

    The GRU is float32: torch rounds it differently at another batch size (evaluate flies 100 episodes at a
    time, a replay one), by a unit in the last place (3e-8 deg at 0.3 deg).  Episode for episode at the
    replay's batch size evaluate's measurement is met to 1e-9; at evaluate's batch size to 1e-6."""
    mp = load_measuring_policy(str(run))
    mp.policy.residual_scale, mp.policy.estimate_scale = 1.0, 1.0
    for num_envs, tol in ((1, 1e-9), (2, 1e-6)):
        ev = _evaluate_estimates(mp, 2, num_envs)
        (tmp_path / str(num_envs)).mkdir()
        files = simulate_sessions(tmp_path / str(num_envs), 2, policy=mp, suffix=".parquet", num_envs=num_envs)
        for i, f in enumerate(files):
            got = measure_session(check_session(read_session(f), mp), mp)
            assert np.abs(got["estimate_deg"][1:] - ev[i]).max() <= tol
            assert got["flew_suggested"][1:].all()
        assert np.abs(got["estimate_deg"] - got["match_deg"]).max() > 1e-4  # the GRU, not the match


def test_planned_positions_are_where_the_env_would_fly(run):
    """The suggestion known before the next measurement is the env's own move one step later, exactly."""
    mp = load_measuring_policy(str(run))
    mp.policy.residual_scale = 1.0
    env = BatchedDepointEnv(mp.cfg, num_envs=2, seed=1)
    obs = env.reset(episode_seeds=seeds.VALIDATION.seeds(2))
    chain = chain_mod.MeasurementChain(mp.policy, mp.cfg, num_envs=2)
    plan = chain.step(env.positions, env.last_info["powers_db"]).next_positions_deg
    for _ in range(15):
        obs, *_ = env.step(mp.policy.act(obs))
        r = chain.step(env.positions, env.last_info["powers_db"])
        assert np.array_equal(chain.env.flown_deg, plan)
        plan = r.next_positions_deg


def test_kalman_session_measured_by_the_policy_says_its_suggestions_were_not_flown(run, tmp_path):
    assert main(["simulate", "--env", str(run.parent / "short.yaml"), "--episodes", "1", "--out",
                 str(tmp_path / "s")]) == 0
    session = next((tmp_path / "s").glob("*.csv"))
    meta = json.loads(session.with_suffix(".json").read_text())
    assert meta["source"] == "simulated" and meta["episode_seed"] == seeds.TEST.start and meta["aut"] == "parabolic_1d"
    assert main(["measure", str(session), "--policy", str(run), "--out", str(tmp_path / "m")]) == 0
    report = (tmp_path / "m" / "report.md").read_text()
    assert "suggested (the session flew another path)" in report
    assert not _series(tmp_path / "m")["flew_suggested"][1:].all()


def test_measurement_session_step_by_step_is_the_offline_measurement(run, tmp_path):
    mp = load_measuring_policy(str(run))
    f = simulate_sessions(tmp_path, 1, policy=mp)[0]
    session = check_session(read_session(f), mp)
    offline = measure_session(session, mp)
    live = MeasurementSession(load_measuring_policy(str(run)))
    for k in range(session.time_s.size):
        est, nxt = live.step(session.positions[k, :, 0].tolist(), session.powers[k].tolist())  # 1D: (N,)
        assert est.shape == (1,) and nxt.shape == (2, 1)
        assert np.array_equal(est, offline["estimate_deg"][k]) and np.array_equal(nxt, offline["next_positions_deg"][k])
    for bad, what in (([0.1, 0.2, 0.3], "positions_deg has shape"), ([0.1, float("nan")], "finite"),
                      ([0.1, 90.0], "outside the policy's test area")):
        with pytest.raises(UserInputError, match=what):
            live.step(bad, [-3.0, -4.0])
    with pytest.raises(UserInputError, match="powers_db has shape"):
        live.step([0.1, 0.2], [-3.0])


# ----------------------------------------------------------------------------------------------- bad input
def _edit(src: Path, dst_dir: Path, rows=None, header=None, meta=None) -> Path:
    """A copy of session ``src`` with its rows / header / sidecar changed."""
    dst_dir.mkdir(parents=True, exist_ok=True)
    with src.open() as fh:
        table = list(csv.reader(fh))
    head, body = table[0], table[1:]
    head, body = (header(head) if header else head), (rows(head, body) if rows else body)
    dst = dst_dir / src.name
    with dst.open("w", newline="") as fh:
        csv.writer(fh).writerows([head, *body])
    side = json.loads(src.with_suffix(".json").read_text())
    dst.with_suffix(".json").write_text(json.dumps(meta(side) if meta else side))
    return dst


def _col(head, body, name, fn):
    j = head.index(name)
    return [[fn(v) if i == j else v for i, v in enumerate(r)] for r in body]


def _to_rad(v: str) -> str:
    return repr(float(np.radians(float(v))))


def _to_watts(v: str) -> str:
    return repr(10 ** (float(v) / 10))  # the file's dB as dB re 1 W: converting back is exact


BAD = {
    "missing_column": (dict(header=lambda h: [c for c in h if c != "probe1_power_db"],
                            rows=lambda h, b: [r[:4] + r[5:] for r in b]), "missing column.*probe1_power_db"),
    "linear_watts": (dict(rows=lambda h, b: _col(h, b, "probe1_power_db", _to_watts)),
                     "'probe1_power_db'.*linear-power heuristic"),
    "radians": (dict(rows=lambda h, b: _col(h, _col(h, b, "uav0_deg", _to_rad), "uav1_deg", _to_rad)),
                "radians heuristic"),
    "time_backwards": (dict(rows=lambda h, b: b[:40] + [b[41], b[40]] + b[42:]), "'time_s' does not increase at row 41"),
    "nan_row": (dict(rows=lambda h, b: b[:7] + [[b[7][0], "nan", *b[7][2:]]] + b[8:]), "row 7, column 'uav0_deg'"),
    "three_uavs": (dict(header=lambda h: h[:3] + ["uav2_deg"] + h[3:5] + ["probe2_power_db"] + h[5:],
                        rows=lambda h, b: [r[:3] + ["0.5"] + r[3:5] + ["-5.0"] + r[5:] for r in b],
                        meta=lambda m: {**m, "n_uavs": 3}), "3 UAVs in 1D.*the policy flies 2 UAVs"),
    "other_aut": (dict(meta=lambda m: {**m, "aut": "ula_1d"}), "AUT 'ula_1d'.*the policy measures 'parabolic_1d'"),
    "other_step": (dict(rows=lambda h, b: _col(h, b, "time_s", lambda v: repr(float(v) * 2)), meta=lambda m: {
        **m, "step_s": None}), "'time_s' steps 0.2 s"),
    "not_a_number": (dict(rows=lambda h, b: b[:3] + [[b[3][0], "left", *b[3][2:]]] + b[4:]), "row 3 .*'uav0_deg'"),
    "old_format": (dict(meta=lambda m: {**m, "format_version": 99}), "format_version 99"),
}


@pytest.fixture(scope="module")
def kalman_session(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("ks")
    assert main(["simulate", "--env", str(run.parent / "short.yaml"), "--out", str(out / "s")]) == 0
    return next((out / "s").glob("*.csv"))


@pytest.mark.parametrize("case", list(BAD))
def test_bad_sessions_are_refused_naming_the_column_or_row(case, run, kalman_session, tmp_path, capsys):
    edit, message = BAD[case]
    bad = _edit(kalman_session, tmp_path / "bad", **edit)
    out = tmp_path / "m"
    assert main(["measure", str(bad), "--policy", str(run), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert not out.exists()  # nothing half-written


def test_unit_overrides_convert_and_measure_the_same(run, kalman_session, tmp_path):
    mp = load_measuring_policy(str(run))
    ref = measure_session(check_session(read_session(kalman_session), mp), mp)["estimate_deg"]
    edit, _ = BAD["radians"]
    rad = read_session(_edit(kalman_session, tmp_path / "rad", **edit))
    watts = read_session(_edit(kalman_session, tmp_path / "w", rows=lambda h, b: _col(
        h, _col(h, b, "probe0_power_db", _to_watts), "probe1_power_db", _to_watts)))
    for s, kw in ((rad, {"position_unit": "rad"}), (watts, {"power_unit": "w"})):
        got = measure_session(check_session(s, mp, **kw), mp)["estimate_deg"]
        assert np.abs(got - ref).max() < 1e-6
    # trusting the file as it is measures it as it is (no refusal)
    check_session(rad, mp, position_unit="deg")


def test_a_gap_is_reported_not_filled(run, kalman_session, tmp_path, capsys):
    gappy = _edit(kalman_session, tmp_path / "g", rows=lambda h, b: b[:60] + b[65:])
    out = tmp_path / "m"
    assert main(["measure", str(gappy), "--policy", str(run), "--out", str(out)]) == 0
    assert "gap in the data before row 60" in capsys.readouterr().err
    report = (out / "report.md").read_text()
    assert "gap in the data before row 60" in report and "not interpolated" in report
    rows = len(read_session(kalman_session).time_s)  # 201: the episode's 200 steps and the first measurement
    assert len(_series(out)["time_s"]) == rows - 5 == 196  # the 5 missing rows: none made up


def test_a_session_without_its_sidecar_is_refused(kalman_session, tmp_path):
    lone = tmp_path / kalman_session.name
    shutil.copy(kalman_session, lone)
    with pytest.raises(UserInputError, match="sidecar"):
        read_session(lone)
