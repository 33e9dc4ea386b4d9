"""Loading measured radiation patterns from CSV or NPZ files.

Accepted layouts (angles in degrees from the beam axis, gain in dB):

* 1D CSV: header ``angle_deg,gain_db``, one row per angle.
* 2D CSV: header ``az_deg,el_deg,gain_db``, one row per grid point of a full az x el grid (any order).
* 1D NPZ: arrays ``angle_deg`` (n,) and ``gain_db`` (n,).
* 2D NPZ: arrays ``az_deg`` (n_az,), ``el_deg`` (n_el,) and ``gain_db`` (n_az, n_el).

The grid must be strictly increasing and finite, the gains finite; anything else raises
``PatternFileError`` naming the file and what is wrong.  Gains are renormalised so the peak is 0 dB.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import PatternFileError
from .patterns import MeasuredPattern

_CSV_1D = ("angle_deg", "gain_db")
_CSV_2D = ("az_deg", "el_deg", "gain_db")


def load_pattern_file(path: str | Path, candidate_step_deg: float = 0.05) -> MeasuredPattern:
    """Read a measured pattern; raises ``PatternFileError`` on a malformed file."""
    path = Path(path)
    if not path.is_file():
        raise PatternFileError(f"pattern file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        grids, values = _read_csv(path)
    elif suffix == ".npz":
        grids, values = _read_npz(path)
    else:
        raise PatternFileError(f"pattern file {str(path)!r}: extension must be .csv or .npz, got {suffix!r}")
    for name, g in zip(("first", "second"), grids):
        if g.size < 2:
            raise PatternFileError(f"pattern file {str(path)!r}: the {name} angle grid needs at least 2 points")
        if not np.all(np.isfinite(g)):
            raise PatternFileError(f"pattern file {str(path)!r}: the {name} angle grid contains NaN or inf")
        if not np.all(np.diff(g) > 0):
            raise PatternFileError(f"pattern file {str(path)!r}: the {name} angle grid is not strictly increasing")
    expected = tuple(g.size for g in grids)
    if values.shape != expected:
        raise PatternFileError(
            f"pattern file {str(path)!r}: gain_db has shape {values.shape}, the angle grid needs {expected}")
    if not np.all(np.isfinite(values)):
        raise PatternFileError(f"pattern file {str(path)!r}: gain_db contains NaN or inf")
    values = values - values.max()
    return MeasuredPattern(grid_deg=tuple(grids), values_db=values, candidate_step_deg=candidate_step_deg)


def _read_npz(path: Path):
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # zip or pickle errors: not an NPZ we can read
        raise PatternFileError(f"pattern file {str(path)!r} is not a readable .npz: {exc}") from exc
    keys = set(data.files)
    if "gain_db" not in keys:
        raise PatternFileError(f"pattern file {str(path)!r}: missing array 'gain_db' (has {sorted(keys)})")
    if "angle_deg" in keys:
        return [np.asarray(data["angle_deg"], float).ravel()], np.asarray(data["gain_db"], float)
    if {"az_deg", "el_deg"} <= keys:
        grids = [np.asarray(data["az_deg"], float).ravel(), np.asarray(data["el_deg"], float).ravel()]
        return grids, np.asarray(data["gain_db"], float)
    raise PatternFileError(
        f"pattern file {str(path)!r}: needs 'angle_deg' (1D) or 'az_deg' and 'el_deg' (2D); has {sorted(keys)}")


def _read_csv(path: Path):
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = tuple(h.strip() for h in next(reader))
        except StopIteration:
            raise PatternFileError(f"pattern file {str(path)!r} is empty") from None
        rows = [r for r in reader if r and any(c.strip() for c in r)]
    if header not in (_CSV_1D, _CSV_2D):
        raise PatternFileError(
            f"pattern file {str(path)!r}: header must be {','.join(_CSV_1D)} (1D) or {','.join(_CSV_2D)} (2D), "
            f"got {','.join(header)}")
    if not rows:
        raise PatternFileError(f"pattern file {str(path)!r} has a header but no data rows")
    for i, r in enumerate(rows, start=1):  # checked before conversion: a ragged row is not "non-numeric"
        if len(r) != len(header):
            raise PatternFileError(
                f"pattern file {str(path)!r}: every row needs {len(header)} columns ({','.join(header)}); "
                f"data row {i} has {len(r)}")
    try:
        table = np.array([[float(c) for c in r] for r in rows], dtype=float)
    except ValueError as exc:
        raise PatternFileError(f"pattern file {str(path)!r}: non-numeric value ({exc})") from None
    if header == _CSV_1D:
        return [table[:, 0]], table[:, 1]
    az, el = np.unique(table[:, 0]), np.unique(table[:, 1])
    n_points = np.unique(table[:, :2], axis=0).shape[0]
    if n_points != table.shape[0]:
        raise PatternFileError(
            f"pattern file {str(path)!r}: {table.shape[0] - n_points} duplicate (az_deg, el_deg) point(s)")
    if az.size * el.size != table.shape[0]:
        raise PatternFileError(
            f"pattern file {str(path)!r}: rows do not form a full az x el grid "
            f"({az.size} x {el.size} needs {az.size * el.size} rows, has {table.shape[0]})")
    values = np.full((az.size, el.size), np.nan)
    values[np.searchsorted(az, table[:, 0]), np.searchsorted(el, table[:, 1])] = table[:, 2]
    return [az, el], values
