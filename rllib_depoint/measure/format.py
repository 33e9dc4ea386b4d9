"""The recorded-session format (``docs/measurement.md``): one flight of N UAV-borne probes, one row per step.

A session is a data file, ``NAME.csv`` or ``NAME.parquet``, and its sidecar ``NAME.json``.  Columns (angles
in degrees off the AUT's commanded direction, powers in dB; UAVs and probes numbered from 0):

* ``time_s`` -- seconds, strictly increasing, one row per measurement step (``motion.step_s`` apart);
* ``uav{i}_deg`` (1D) or ``uav{i}_az_deg``, ``uav{i}_el_deg`` (2D) -- where UAV i was when it measured;
* ``probe{i}_power_db`` -- the power probe i received;
* optional ``esa_steering_deg`` / ``esa_steering_az_deg``, ``esa_steering_el_deg`` -- the ESA's steering;
* optional ``true_depointing_deg`` / ``true_depointing_az_deg``, ``true_depointing_el_deg`` -- the truth
  (simulated sessions).

The sidecar: ``format`` ("depoint-session"), ``format_version`` (1), ``aut`` (the scenario name the session
was flown with), ``n_uavs``, ``dims``, ``step_s``, ``units`` ({"time": "s", "position": "deg" | "rad",
"power": "dB" | "W"}) and free provenance (``source``, ``episode_seed``, ``controller`` ...).

``read_session`` checks what the file alone can tell (columns, NaN, time order); ``chain.check_session``
checks it against the policy that measures it (UAVs, AUT, units, area, time step, gaps).
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config_utils import read_format_json
from ..errors import UserInputError

# (here, not in chain.py: the CLI's parser reads them without importing the policies and RLlib)
#: ``--power-unit``: ``auto`` (the file's units, with the linear-power heuristic), ``db``, ``w`` (linear watts,
#: converted to dB as 10 log10 P)
POWER_UNITS = ("auto", "db", "w")
#: ``--position-unit``: ``auto`` (the file's units, with the radians heuristic), ``deg``, ``rad``
POSITION_UNITS = ("auto", "deg", "rad")

FORMAT = "depoint-session"
FORMAT_VERSION = 1
SUFFIXES = (".csv", ".parquet")
AXES = {1: ("",), 2: ("_az", "_el")}


def position_columns(n_uavs: int, dims: int) -> list[str]:
    """Position columns, UAV-major (the observation's order)."""
    return [f"uav{i}{ax}_deg" for i in range(n_uavs) for ax in AXES[dims]]


def power_columns(n_uavs: int) -> list[str]:
    return [f"probe{i}_power_db" for i in range(n_uavs)]


def angle_columns(prefix: str, dims: int) -> list[str]:
    """``esa_steering`` / ``true_depointing`` columns of a d-dimensional angle."""
    return [f"{prefix}{ax}_deg" for ax in AXES[dims]]


@dataclass
class Session:
    """One recorded flight, in the file's units until ``chain.check_session`` converts them."""

    meta: dict
    time_s: np.ndarray  # (T,)
    positions: np.ndarray  # (T, N, d)
    powers: np.ndarray  # (T, N)
    steering_deg: np.ndarray | None = None  # (T, d)
    truth_deg: np.ndarray | None = None  # (T, d)
    path: Path | None = None
    #: problems that do not stop the measurement but belong in its report (e.g. gaps in the data)
    notes: list[str] = field(default_factory=list)

    @property
    def n_uavs(self) -> int:
        return int(self.positions.shape[1])

    @property
    def dims(self) -> int:
        return int(self.positions.shape[2])

    @property
    def name(self) -> str:
        return self.path.stem if self.path is not None else "session"


def sidecar_path(path: Path) -> Path:
    return Path(path).with_suffix(".json")


def _columns(session_meta: dict, n: int, d: int, has_steering: bool, has_truth: bool) -> list[str]:
    cols = ["time_s", *position_columns(n, d), *power_columns(n)]
    if has_steering:
        cols += angle_columns("esa_steering", d)
    if has_truth:
        cols += angle_columns("true_depointing", d)
    return cols


def write_session(path: str | Path, session: Session) -> Path:
    """Write ``session`` (degrees, dB) as CSV or Parquet by ``path``'s suffix, with its sidecar JSON."""
    path = Path(path)
    if path.suffix not in SUFFIXES:
        raise UserInputError(f"{path}: a session file ends in {' or '.join(SUFFIXES)}")
    t, n, d = session.positions.shape
    cols = _columns(session.meta, n, d, session.steering_deg is not None, session.truth_deg is not None)
    parts = [session.time_s[:, None], session.positions.reshape(t, n * d), session.powers]
    parts += [a for a in (session.steering_deg, session.truth_deg) if a is not None]
    data = np.concatenate([np.asarray(p, float).reshape(t, -1) for p in parts], axis=1)
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "n_uavs": n, "dims": d,
            "units": {"time": "s", "position": "deg", "power": "dB"}, **session.meta}
    tmp = path.with_name(f".{path.name}.tmp")
    if path.suffix == ".csv":
        with tmp.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            w.writerows([[repr(float(v)) for v in row] for row in data])  # repr: exact round trip
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table({c: data[:, j] for j, c in enumerate(cols)}), tmp)
    os.replace(tmp, path)
    side = sidecar_path(path)
    side.with_name(f".{side.name}.tmp").write_text(json.dumps(meta, indent=2, default=float))
    os.replace(side.with_name(f".{side.name}.tmp"), side)
    return path


def _read_table(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV or Parquet file as float arrays (a cell that is no number: ``UserInputError``)."""
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise UserInputError(f"{path}: not a readable Parquet file ({exc})") from None
        out = {}
        for name in table.column_names:
            col = table.column(name)
            if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
                raise UserInputError(f"{path}: column {name!r} holds {col.type}, not numbers")
            out[name] = np.asarray(col.to_numpy(zero_copy_only=False), float)  # nulls become NaN
        return out
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"{path}: not a readable CSV file ({exc})") from None
    if not rows:
        raise UserInputError(f"{path}: empty file (expected a header row)")
    header = [h.strip() for h in rows[0]]
    values = np.full((len(rows) - 1, len(header)), np.nan)
    for r, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise UserInputError(f"{path}: row {r} (line {r + 2}) has {len(row)} cells, the header {len(header)}")
        for j, cell in enumerate(row):
            cell = cell.strip()
            if cell in ("", "nan", "NaN", "NA"):
                continue  # missing: NaN, refused by read_session with its row named
            try:
                values[r, j] = float(cell)
            except ValueError:
                raise UserInputError(f"{path}: row {r} (line {r + 2}), column {header[j]!r}: {cell!r} is not a "
                                     f"number") from None
    return {h: values[:, j] for j, h in enumerate(header)}


def _read_sidecar(path: Path) -> dict:
    side = sidecar_path(path)
    if not side.is_file():
        raise UserInputError(f"{path}: its sidecar {side.name} is missing (format, format_version, aut, n_uavs, "
                             f"dims, units: docs/measurement.md)")
    meta = read_format_json(side, FORMAT, FORMAT_VERSION, "recorded session's sidecar")
    for key, allowed in (("n_uavs", None), ("dims", (1, 2))):
        v = meta.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1 or (allowed and v not in allowed):
            raise UserInputError(f"{side}: field {key!r} {v!r}: allowed "
                                 f"{'a positive integer' if allowed is None else ' or '.join(map(str, allowed))}")
    if not isinstance(meta.get("aut"), str) or not meta["aut"]:
        raise UserInputError(f"{side}: field 'aut' (the scenario name the session was flown with) missing")
    units = meta.get("units", {})
    if not isinstance(units, dict):
        raise UserInputError(f"{side}: field 'units' must be an object like {{\"position\": \"deg\"}}")
    for key, allowed in (("time", ("s",)), ("position", ("deg", "rad")), ("power", ("dB", "W"))):
        if units.get(key, allowed[0]) not in allowed:
            raise UserInputError(f"{side}: units.{key} {units[key]!r}: allowed {', '.join(allowed)}")
    step = meta.get("step_s")
    if step is not None and (not isinstance(step, (int, float)) or not math.isfinite(step) or step <= 0):
        raise UserInputError(f"{side}: field 'step_s' {step!r}: allowed a finite number of seconds > 0")
    return meta


def read_session(path: str | Path) -> Session:
    """A session from its data file and sidecar; ``UserInputError`` naming the column or row for a missing
    column, a cell that is no number, a NaN or empty cell, and time that does not strictly increase."""
    path = Path(path)
    if path.suffix not in SUFFIXES or not path.is_file():
        raise UserInputError(f"{str(path)!r}: expected an existing session file ending in {' or '.join(SUFFIXES)}")
    meta = _read_sidecar(path)
    cols = _read_table(path)
    n, d = meta["n_uavs"], meta["dims"]
    required = ["time_s", *position_columns(n, d), *power_columns(n)]
    missing = [c for c in required if c not in cols]
    if missing:
        raise UserInputError(f"{path}: missing column(s) {', '.join(missing)} (a session of {n} UAVs in {d}D needs "
                             f"{', '.join(required)})")
    extra_pos = sorted(c for c in cols if c.startswith("uav") and c not in required)
    if extra_pos:
        raise UserInputError(f"{path}: column(s) {', '.join(extra_pos)} beyond the sidecar's n_uavs {n}")
    steer_cols, truth_cols = angle_columns("esa_steering", d), angle_columns("true_depointing", d)
    optional = [c for group in (steer_cols, truth_cols) if any(c in cols for c in group) for c in group]
    missing = [c for c in optional if c not in cols]
    if missing:
        raise UserInputError(f"{path}: missing column(s) {', '.join(missing)} (an optional angle has all its axes)")
    names = required + optional
    table = np.stack([cols[c] for c in names], axis=1) if cols["time_s"].size else np.zeros((0, len(names)))
    if table.shape[0] < 2:
        raise UserInputError(f"{path}: {table.shape[0]} row(s): a session needs at least 2 steps")
    bad = ~np.isfinite(table)
    if bad.any():
        r, j = np.argwhere(bad)[0]
        raise UserInputError(f"{path}: row {r}, column {names[j]!r} is NaN, empty or infinite "
                             f"({int(bad.any(axis=1).sum())} such row(s)); remove or repair them (nothing is "
                             f"interpolated)")
    t = cols["time_s"]
    dt = np.diff(t)
    if (dt <= 0).any():
        r = int(np.argmax(dt <= 0)) + 1
        raise UserInputError(f"{path}: column 'time_s' does not increase at row {r} ({t[r - 1]!r} s then {t[r]!r} s): "
                             f"time must strictly increase")
    k = len(required)

    def get(group):
        return table[:, [names.index(c) for c in group]] if group[0] in names else None

    return Session(meta=meta, time_s=t.copy(), positions=table[:, 1:1 + n * d].reshape(-1, n, d).copy(),
                   powers=table[:, 1 + n * d:k].copy(), steering_deg=get(steer_cols), truth_deg=get(truth_cols),
                   path=path)
