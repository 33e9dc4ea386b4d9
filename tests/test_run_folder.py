"""experiments/run_folder.py: the public writer of a run's config.json (what the sweep's --export uses)."""

from __future__ import annotations

import json

import pytest

from rllib_depoint.env import load_scenario
from rllib_depoint.experiments.run_folder import CONFIG_FILE, read_run_config, write_run_config


def test_written_config_reads_back_as_a_run_config(tmp_path):
    cfg = {"scenario": load_scenario({}).model_dump(), "policy": {"name": "p"}, "setting": "project",
           "seed": 3, "steps": 400}
    path = write_run_config(tmp_path, cfg)
    assert path == tmp_path / CONFIG_FILE and not list(tmp_path.glob("*.tmp"))  # renamed into place
    assert read_run_config(path)["seed"] == 3 and json.loads(path.read_text()) == cfg


def test_a_config_missing_a_field_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match="setting"):
        write_run_config(tmp_path, {"scenario": {}, "policy": {}, "seed": 0, "steps": 1})
    assert not (tmp_path / CONFIG_FILE).exists()
