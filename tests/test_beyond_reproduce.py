"""The second table (issue 10): ``depoint reproduce --table beyond`` rows, its writer, and the scheduled
Kalman baseline of the scanned ESA."""

from __future__ import annotations

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario, obs_layout
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation.controllers import ScheduledKalmanController
from rllib_depoint.experiments import reproduce as rp
from rllib_depoint.experiments import reproduce_results as results
from rllib_depoint.experiments import reproduce_rows as rows
from rllib_depoint.resources import resolve


def test_beyond_rows_name_shipped_scenarios_with_layouts_the_policy_can_read(tmp_path):
    assert {r.key for r in rows.BEYOND} >= {"leo_550_dish", "esa_scan_2d", "real_uav_1d", "real_uav_1d_perfect",
                                          "ship_2d"}
    for row in rows.BEYOND:
        cfg = load_scenario(resolve(row.env, "scenario"), setting="project", n_uavs=row.n_uavs)
        assert row.policy is not None and row.steps <= 25_000
        if row.eval_env is not None:
            other = load_scenario(resolve(row.eval_env, "scenario"), setting="project", n_uavs=row.n_uavs)
            # evaluated on another scenario's UAVs: the policy's observation must not change
            assert obs_layout(other) == obs_layout(cfg) and other.uav is not None and cfg.uav is None
    # every condition of the beyond table starts alike: in the classical controllers' formation
    assert {r.start for r in rows.BEYOND} == {"formation"} and {r.start for r in rows.TABLE1} == {"random"}
    from rllib_depoint.evaluation.conditions import PolicyController
    from rllib_depoint.evaluation.controllers import ZeroResidualController

    f = np.array([[-1.0], [1.0]])
    assert ZeroResidualController(f).initial_positions_deg(None) is f
    assert ZeroResidualController().initial_positions_deg(None) is None

    class _P:
        has_estimator = True

    assert PolicyController(_P(), f).initial_positions_deg(None) is f
    assert PolicyController(_P()).initial_positions_deg(None) is None
    with pytest.raises(UserInputError, match="--table"):
        rp.reproduce(None, 1, True, tmp_path / "runs", tmp_path / "results", 1, 1, False,
                     report_only=True, table="table2")
    with pytest.raises(UserInputError, match="unknown row"):
        rp.reproduce(["1d_uav_parabolic"], 1, True, tmp_path / "runs", tmp_path / "results", 1, 1,
                     False, report_only=True, table="beyond")


def test_beyond_table_is_rewritten_and_keeps_its_analysis(tmp_path):
    row = {k: float("nan") for k in results.TABLE_COLUMNS}
    row.update(row="leo_550_dish", condition="LEO", seeds=3, ours_mean=0.07, ours_std=0.001, gru_mean=0.05,
               gru_std=0.002, kalman=0.06, follow=0.066, follow_kalman=0.04)
    results._write_beyond([row], tmp_path, False, 100)
    md = tmp_path / "beyond_paper.md"
    assert "| LEO | 0.0700 ± 0.0010 | 0.0500 ± 0.0020 |" in md.read_text()
    md.write_text(md.read_text() + "\n## What it says\n\nThe analysis.\n")
    row.update(ours_mean=0.08)
    results._write_beyond([row], tmp_path, False, 100)
    text = md.read_text()
    assert "| LEO | 0.0800 ± 0.0010 |" in text and text.endswith("## What it says\n\nThe analysis.\n")
    assert text.count(results.ANALYSIS_MARKER) == 1
    assert (tmp_path / "beyond_paper.csv").read_text().splitlines()[0].startswith("row,condition,seeds")


def test_scheduled_kalman_widens_the_formation_with_the_scan():
    env = BatchedDepointEnv(load_scenario(resolve("esa_scan_2d", "scenario")), num_envs=1)
    ctl = ScheduledKalmanController(env, n_schedule=3)
    ends, middle = ctl.formation_at(0), ctl.formation_at(500)
    assert env.scenario.beyond.steering_deg[ctl._at].tolist() == [[-50.0, 0.0], [0.0, 0.0], [50.0, 0.0]]
    along = np.ptp(ends[:, 0]) / np.ptp(middle[:, 0])
    across = np.ptp(ends[:, 1]) / np.ptp(middle[:, 1])
    assert along > 1.4  # the beam is 1 / cos(50 deg) = 1.56x wider along the scan
    assert across == pytest.approx(1.0, abs=0.1)
    np.testing.assert_allclose(ctl.formation_at(990), ctl.formation_at(1000))
    # on a scenario without a steered array it is the Kalman controller
    plain = BatchedDepointEnv(load_scenario(resolve("parabolic_1d", "scenario")), num_envs=1)
    ctl = ScheduledKalmanController(plain)
    assert ctl.formation_at(700) is ctl.offsets


def test_table1_keeps_its_hand_written_analysis_on_rewrite(tmp_path):
    """table1.md, like beyond_paper.md: a rerun of reproduce rewrites the table above the marker and keeps
    what was written below it (the round-8 tracker comparison in docs/results/table1.md)."""
    from rllib_depoint.experiments import reproduce_results as results

    md = tmp_path / "table1.md"
    md.write_text("old table\n\n" + results.ANALYSIS_MARKER + "\n\n## Hand-written\nkept text\n")
    results._write_keeping_analysis(md, ["# new table", "| a |"])
    text = md.read_text()
    assert text.startswith("# new table\n| a |\n") and "old table" not in text
    assert text.count(results.ANALYSIS_MARKER) == 1 and text.endswith("## Hand-written\nkept text\n")
    old = tmp_path / "beyond_paper.md"  # the marker's earlier wording is still recognised
    old.write_text("t\n\n" + results._OLD_MARKERS[0] + "\nanalysis\n")
    results._write_keeping_analysis(old, ["new"])
    assert old.read_text() == "new\n\n" + results.ANALYSIS_MARKER + "\nanalysis\n"
