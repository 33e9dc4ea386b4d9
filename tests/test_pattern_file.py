"""Measured pattern files: CSV and NPZ, 1D and 2D round trips, and clear errors for malformed files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.errors import ConfigError, PatternFileError, UserInputError
from rllib_depoint.physics.pattern_file import load_pattern_file
from rllib_depoint.physics.patterns import GAIN_FLOOR_DB, ParabolicDish

REPO = Path(__file__).resolve().parents[1]

DISH = ParabolicDish()
DISH_2D = ParabolicDish(dims=2)
ANGLES = np.round(np.arange(-10.0, 10.0 + 1e-9, 0.05), 10)
AZ = np.round(np.arange(-6.0, 6.0 + 1e-9, 0.1), 10)
EL = np.round(np.arange(-5.0, 5.0 + 1e-9, 0.125), 10)  # a different spacing on purpose


def _gain_1d(angles=ANGLES):
    return DISH.gain_db(angles[:, None], np.zeros(1))


def _gain_2d(az=AZ, el=EL):
    a, e = np.meshgrid(az, el, indexing="ij")
    return DISH_2D.gain_db(np.stack([a, e], -1), np.zeros(2))


def write_csv_1d(path: Path, angles=ANGLES, gains=None, header="angle_deg,gain_db") -> Path:
    gains = _gain_1d(angles) if gains is None else gains
    lines = [header] + [f"{float(a)!r},{float(g)!r}" for a, g in zip(angles, gains)]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_csv_2d(path: Path, az=AZ, el=EL, gains=None, shuffle=True) -> Path:
    gains = _gain_2d(az, el) if gains is None else gains
    rows = [(a, e, gains[i, j]) for i, a in enumerate(az) for j, e in enumerate(el)]
    if shuffle:  # any row order is accepted
        order = np.random.default_rng(0).permutation(len(rows))
        rows = [rows[k] for k in order]
    path.write_text("az_deg,el_deg,gain_db\n" + "".join(f"{float(a)!r},{float(e)!r},{float(g)!r}\n" for a, e, g in rows))
    return path


# ------------------------------------------------------------------------------------- round trips
def test_csv_1d_round_trip(tmp_path):
    pat = load_pattern_file(write_csv_1d(tmp_path / "cut.csv"))
    assert pat.dims == 1
    np.testing.assert_allclose(pat.grid_deg[0], ANGLES)
    # on the grid points the loaded pattern is the analytic one
    np.testing.assert_allclose(pat.gain_db(ANGLES[:, None], np.zeros(1)), _gain_1d(), atol=1e-9)
    # between them: linear interpolation, close in the main lobe
    theta = np.linspace(-2.0, 2.0, 801)[:, None]
    for beam in (0.0, 0.3):
        err = pat.gain_db(theta, np.array([beam])) - DISH.gain_db(theta, np.array([beam]))
        assert np.abs(err).max() < 0.05
    assert pat.hpbw_deg() == pytest.approx(DISH.hpbw_deg(), rel=0.01)


def test_npz_1d_round_trip(tmp_path):
    path = tmp_path / "cut.npz"
    np.savez(path, angle_deg=ANGLES, gain_db=_gain_1d())
    pat = load_pattern_file(path)
    assert pat.dims == 1
    np.testing.assert_allclose(pat.gain_db(ANGLES[:, None], np.zeros(1)), _gain_1d(), atol=1e-12)


def test_csv_2d_round_trip(tmp_path):
    pat = load_pattern_file(write_csv_2d(tmp_path / "grid.csv"))
    assert pat.dims == 2
    np.testing.assert_allclose(pat.grid_deg[0], AZ)
    np.testing.assert_allclose(pat.grid_deg[1], EL)
    np.testing.assert_allclose(pat.values_db, _gain_2d(), atol=1e-9)
    a, e = np.meshgrid(AZ[::7], EL[::5], indexing="ij")
    pts = np.stack([a, e], -1)
    np.testing.assert_allclose(pat.gain_db(pts, np.zeros(2)), DISH_2D.gain_db(pts, np.zeros(2)), atol=1e-9)


def test_npz_2d_round_trip_and_bilinear_interpolation(tmp_path):
    path = tmp_path / "grid.npz"
    np.savez(path, az_deg=AZ, el_deg=EL, gain_db=_gain_2d())
    pat = load_pattern_file(path)
    assert pat.dims == 2
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.5, 1.5, (500, 2))
    beam = np.array([0.2, -0.1])
    err = pat.gain_db(pts, beam) - DISH_2D.gain_db(pts - beam, np.zeros(2))
    assert np.abs(err).max() < 0.1
    # a linear function of the grid is interpolated exactly
    lin = 0.3 * AZ[:, None] - 0.7 * EL[None, :] - 20.0
    np.savez(path, az_deg=AZ, el_deg=EL, gain_db=lin)
    pat = load_pattern_file(path)
    expected = 0.3 * pts[:, 0] - 0.7 * pts[:, 1] - 20.0
    np.testing.assert_allclose(pat.gain_db(pts, np.zeros(2)), expected - lin.max(), atol=1e-9)


def test_gains_are_renormalised_to_a_0db_peak_and_floored_outside(tmp_path):
    gains = _gain_1d() + 37.5  # e.g. absolute dBi
    pat = load_pattern_file(write_csv_1d(tmp_path / "abs.csv", gains=gains))
    assert pat.values_db.max() == pytest.approx(0.0)
    np.testing.assert_allclose(pat.values_db, _gain_1d() - _gain_1d().max(), atol=1e-9)
    far = pat.gain_db(np.array([[50.0], [-50.0]]), np.zeros(1))
    assert np.all(far == pat.values_db.min())
    assert np.all(np.isfinite(far)) and np.all(far >= GAIN_FLOOR_DB)


def test_non_uniform_grid_and_few_points(tmp_path):
    angles = np.array([-5.0, -1.0, -0.2, 0.0, 0.5, 3.0])
    gains = -(angles**2)
    pat = load_pattern_file(write_csv_1d(tmp_path / "coarse.csv", angles=angles, gains=gains))
    assert pat.gain_db(np.array([[0.25]]), np.zeros(1))[0] == pytest.approx(-0.125)
    assert pat.gain_db(np.array([[-3.0]]), np.zeros(1))[0] == pytest.approx(-13.0)


def test_csv_tolerates_whitespace_and_blank_lines(tmp_path):
    path = tmp_path / "ws.csv"
    path.write_text(" angle_deg , gain_db \n-1.0, -3.0\n\n0.0,0.0\n1.0 ,-3.0\n\n")
    pat = load_pattern_file(path)
    np.testing.assert_allclose(pat.grid_deg[0], [-1.0, 0.0, 1.0])


# --------------------------------------------------------------------------------- malformed files
def _raises(path, *needles):
    with pytest.raises(PatternFileError) as exc:
        load_pattern_file(path)
    msg = str(exc.value)
    assert str(path) in msg or Path(path).name in msg, msg
    for needle in needles:
        assert needle.lower() in msg.lower(), msg
    assert isinstance(exc.value, UserInputError)
    return msg


def test_missing_file(tmp_path):
    _raises(tmp_path / "nope.csv", "does not exist")


@pytest.mark.parametrize("name", ["pattern.txt", "pattern.mat", "pattern"])
def test_wrong_extension(tmp_path, name):
    path = write_csv_1d(tmp_path / name)
    _raises(path, "extension", ".csv", ".npz")


def test_csv_non_monotonic_grid(tmp_path):
    angles = ANGLES.copy()
    angles[[10, 11]] = angles[[11, 10]]
    _raises(write_csv_1d(tmp_path / "swap.csv", angles=angles), "strictly increasing")


def test_csv_repeated_angle(tmp_path):
    angles = ANGLES.copy()
    angles[5] = angles[4]
    _raises(write_csv_1d(tmp_path / "dup.csv", angles=angles), "strictly increasing")


def test_csv_nan_gain(tmp_path):
    gains = _gain_1d()
    gains[3] = np.nan
    _raises(write_csv_1d(tmp_path / "nan.csv", gains=gains), "gain_db", "NaN")


def test_csv_nan_angle(tmp_path):
    angles = ANGLES.copy()
    angles[3] = np.nan
    _raises(write_csv_1d(tmp_path / "nan_angle.csv", angles=angles), "NaN")


def test_csv_missing_column(tmp_path):
    path = tmp_path / "one_col.csv"
    path.write_text("angle_deg\n" + "".join(f"{a}\n" for a in ANGLES))
    _raises(path, "header", "angle_deg,gain_db", "az_deg,el_deg,gain_db")


def test_csv_wrong_header(tmp_path):
    _raises(write_csv_1d(tmp_path / "hdr.csv", header="theta,gain"), "header", "got theta,gain")


def test_csv_row_missing_a_value(tmp_path):
    path = write_csv_1d(tmp_path / "short_row.csv")
    lines = path.read_text().splitlines()
    lines[7] = lines[7].split(",")[0]
    path.write_text("\n".join(lines) + "\n")
    _raises(path, "2 columns", "data row 7 has 1")


def test_csv_non_numeric(tmp_path):
    path = write_csv_1d(tmp_path / "text.csv")
    lines = path.read_text().splitlines()
    lines[3] = "1.0,minus three"
    path.write_text("\n".join(lines) + "\n")
    _raises(path, "non-numeric")


def test_csv_empty_and_header_only(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    _raises(empty, "empty")
    header_only = tmp_path / "header_only.csv"
    header_only.write_text("angle_deg,gain_db\n")
    _raises(header_only, "no data rows")


def test_csv_single_point(tmp_path):
    _raises(write_csv_1d(tmp_path / "one.csv", angles=np.array([0.0]), gains=np.array([0.0])), "at least 2")


def test_csv_2d_incomplete_grid(tmp_path):
    path = write_csv_2d(tmp_path / "holes.csv", shuffle=False)
    lines = path.read_text().splitlines()
    del lines[5]
    path.write_text("\n".join(lines) + "\n")
    _raises(path, "full az x el grid")


def test_csv_2d_duplicate_point(tmp_path):
    # a duplicated (az, el) point in place of a missing one keeps the row count right
    path = write_csv_2d(tmp_path / "dup2d.csv", shuffle=False)
    lines = path.read_text().splitlines()
    lines[5] = lines[4]
    path.write_text("\n".join(lines) + "\n")
    _raises(path, "duplicate")


def test_npz_shape_mismatch(tmp_path):
    path = tmp_path / "shape.npz"
    np.savez(path, az_deg=AZ, el_deg=EL, gain_db=_gain_2d().T)
    _raises(path, "shape", str((AZ.size, EL.size)))
    np.savez(path, angle_deg=ANGLES, gain_db=_gain_1d()[:-1])
    _raises(path, "shape")


def test_npz_missing_arrays(tmp_path):
    path = tmp_path / "missing.npz"
    np.savez(path, angle_deg=ANGLES)
    _raises(path, "missing array 'gain_db'")
    np.savez(path, az_deg=AZ, gain_db=_gain_2d())
    _raises(path, "'az_deg' and 'el_deg'")


def test_npz_nan_and_non_monotonic(tmp_path):
    path = tmp_path / "bad.npz"
    g = _gain_2d()
    g[2, 3] = np.nan
    np.savez(path, az_deg=AZ, el_deg=EL, gain_db=g)
    _raises(path, "NaN")
    np.savez(path, az_deg=AZ[::-1], el_deg=EL, gain_db=_gain_2d())
    _raises(path, "first angle grid", "strictly increasing")
    el = EL.copy()
    el[4] = el[3]
    np.savez(path, az_deg=AZ, el_deg=el, gain_db=_gain_2d())
    _raises(path, "second angle grid", "strictly increasing")


def test_npz_not_a_zip(tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_text("this is not an npz archive\n")
    _raises(path, "not a readable .npz")


# --------------------------------------------------------------------------- scenario integration
def _scenario_yaml(path: Path, pattern_ref: str, dims: int = 1, n_uavs: int = 2) -> Path:
    data = yaml.safe_load((REPO / "env" / "parabolic_1d.yaml").read_text())
    data["name"] = "measured_test"
    data["aut"] = {"kind": "measured", "path": pattern_ref}
    data["geometry"]["dims"] = dims
    data["geometry"]["n_uavs"] = n_uavs
    data["episode"]["length"] = 60
    path.write_text(yaml.safe_dump(data))
    return path


def test_measured_scenario_resolves_path_relative_to_the_yaml(tmp_path, monkeypatch):
    (tmp_path / "patterns").mkdir()
    write_csv_1d(tmp_path / "patterns" / "dish.csv")
    cfg_path = _scenario_yaml(tmp_path / "measured.yaml", "patterns/dish.csv")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the path must not depend on the working directory
    cfg = load_scenario(cfg_path)
    assert Path(cfg.aut.path).is_absolute()
    assert Path(cfg.aut.path) == (tmp_path / "patterns" / "dish.csv").resolve()
    env = BatchedDepointEnv(cfg, num_envs=4, seed=0)
    obs = env.reset(positions_deg=np.array([[-1.3], [1.3]]))
    assert obs.shape == (4,) + env.obs_shape
    errors = []
    for _ in range(60):
        obs, reward, truncated, info = env.step(np.zeros((4, 2, 1)))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
        errors.append(info["error_deg"])
    assert truncated.all()
    # a copy of the analytic dish, two sensors around the beam: it measures like the analytic scenario
    assert np.sqrt(np.mean(np.square(errors))) < 0.2


def test_measured_2d_scenario(tmp_path):
    path = tmp_path / "grid.npz"
    np.savez(path, az_deg=AZ, el_deg=EL, gain_db=_gain_2d())
    cfg = load_scenario(_scenario_yaml(tmp_path / "m2d.yaml", "grid.npz", dims=2, n_uavs=3),
                        **{"estimator.search_halfwidth_deg": 0.5})
    env = BatchedDepointEnv(cfg, num_envs=2, seed=1)
    env.reset()
    _, reward, _, info = env.step(np.zeros((2, 3, 2)))
    assert np.all(np.isfinite(reward)) and info["estimate_deg"].shape == (2, 2)


def test_measured_scenario_missing_file_is_a_config_error(tmp_path):
    cfg_path = _scenario_yaml(tmp_path / "measured.yaml", "patterns/nothing.csv")
    with pytest.raises(ConfigError, match="aut.path"):
        load_scenario(cfg_path)


def test_measured_scenario_dims_mismatch(tmp_path):
    write_csv_1d(tmp_path / "dish.csv")
    cfg = load_scenario(_scenario_yaml(tmp_path / "bad_dims.yaml", "dish.csv", dims=2, n_uavs=3))
    with pytest.raises(ConfigError, match="1D.*geometry.dims is 2"):
        BatchedDepointEnv(cfg, num_envs=1)


def test_measured_scenario_malformed_file_raises_pattern_file_error(tmp_path):
    angles = ANGLES.copy()
    angles[[0, 1]] = angles[[1, 0]]
    write_csv_1d(tmp_path / "bad.csv", angles=angles)
    cfg = load_scenario(_scenario_yaml(tmp_path / "bad.yaml", "bad.csv"))
    with pytest.raises(PatternFileError, match="strictly increasing"):
        BatchedDepointEnv(cfg, num_envs=1)
