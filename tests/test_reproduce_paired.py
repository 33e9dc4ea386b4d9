"""The paired comparison of two reproduce settings on the gate's validation episodes
(``experiments/reproduce_paired.py``): arithmetic on hand-made run folders, and bad folders exit 2."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from rllib_depoint.experiments.reproduce_paired import compare, main, row_summary
from rllib_depoint.experiments.reproduce_rows import parse_run_name, run_name
from rllib_depoint.experiments.residual_gate import EPISODES_FILE
from rllib_depoint.experiments.run_folder import GATE_FILE


def _run(folder, chosen, scores):
    """A run folder with a gate choice (scale, measurement) and per-candidate validation RMSEs."""
    folder.mkdir(parents=True)
    (folder / GATE_FILE).write_text(json.dumps(
        {"by_start": {"random": {"scale": chosen[0], "measurement": chosen[1]}}}))
    with (folder / EPISODES_FILE).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["start", "scale", "measurement", "episode_seed", "rmse_deg"])
        for (scale, meas), values in scores.items():
            for i, v in reversed(list(enumerate(values))):  # out of order: compare sorts by episode seed
                w.writerow(["random", scale, meas, 20_000_000 + i, v])


def test_run_name_round_trip_and_refusal():
    assert parse_run_name(run_name("2d_2uav_rate", 2)) == ("2d_2uav_rate", 2)
    assert parse_run_name("1d_uav_parabolic_nogru_s10") == ("1d_uav_parabolic_nogru", 10)
    for bad in ("2d_2uav_rate", "2d_2uav_rate_sx", "_s1"):
        with pytest.raises(ValueError, match="<row key>_s<seed>"):
            parse_run_name(bad)


def test_paired_difference_and_two_sided_rule(tmp_path):
    k = [0.5, 0.6, 0.7, 0.8]
    old_g = [0.40, 0.50, 0.45, 0.55]
    new_g = [0.30, 0.41, 0.34, 0.46]  # better by ~0.1 on every episode
    for s in range(2):
        _run(tmp_path / "old" / run_name("2d_2uav_rate", s), (1.0, "gru"), {(0.0, "kalman"): k, (1.0, "gru"): old_g})
        _run(tmp_path / "new" / run_name("2d_2uav_rate", s), (1.0, "gru"), {(0.0, "kalman"): k, (1.0, "gru"): new_g})
    recs = compare(tmp_path / "old", tmp_path / "new")
    d = np.subtract(new_g, old_g)
    assert [r["seed"] for r in recs] == [0, 1]
    assert recs[0]["diff_deg"] == pytest.approx(d.mean())
    assert recs[0]["paired_se_deg"] == pytest.approx(d.std(ddof=1) / 2.0)
    (summary,) = row_summary(recs)
    # identical old seeds: zero spread, so only the SE decides, and a clearly better setting is not "unchanged"
    assert not summary["unchanged"] and summary["better"]


def test_missing_old_run_falls_back_to_the_kalman_candidate(tmp_path):
    k = [0.5, 0.6, 0.7]
    _run(tmp_path / "new" / run_name("1d_uav_ula", 0), (0.0, "kalman"), {(0.0, "kalman"): k, (1.0, "gru"): [1, 1, 1]})
    (tmp_path / "old").mkdir()
    (rec,) = compare(tmp_path / "old", tmp_path / "new")
    assert rec["old_source"] == "0K" and rec["diff_deg"] == 0.0


@pytest.mark.parametrize("damage", ["no_old_folder", "corrupt_gate", "bad_name", "empty"])
def test_bad_folders_exit_2(tmp_path, capsys, damage):
    k = {(0.0, "kalman"): [0.5, 0.6]}
    (tmp_path / "old").mkdir()
    name = "not-a-run" if damage == "bad_name" else run_name("1d_uav_ula", 0)
    if damage != "empty":
        _run(tmp_path / "new" / name, (0.0, "kalman"), k)
    else:
        (tmp_path / "new").mkdir()
    if damage == "corrupt_gate":
        (tmp_path / "new" / name / GATE_FILE).write_text("{not json")
    old = tmp_path / ("missing" if damage == "no_old_folder" else "old")
    assert main([str(old), str(tmp_path / "new")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    expected = {"no_old_folder": "OLD_RUNS", "corrupt_gate": GATE_FILE, "bad_name": "<row key>_s<seed>",
                "empty": "no run folder"}[damage]
    assert expected in err
