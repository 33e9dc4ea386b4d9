"""Non-finite values from an env step never reach the replay buffer (and so never the networks).

``finite_rows`` converts the sampled episode chunks to replay rows one chunk at a time and drops every
chunk in which any observation, action, reward or de-pointing value is NaN or infinite, with a warning;
``TD3.training_step`` counts the dropped rows (``td3/dropped_nonfinite_rows_lifetime``,
``td3/dropped_nonfinite_chunks_lifetime``) and stops the run with a ``UserInputError`` naming the
scenario's settings when the env gives nothing but non-finite chunks for two episodes' worth of steps
(``NonFiniteGuard``): a scenario that can only produce NaN is bad input, not a training problem.
"""

from __future__ import annotations

import logging
from typing import Callable, Iterable

import numpy as np

from ..errors import UserInputError
from .rl_modules import ACTIONS, DEP, DEP_NEXT, NEXT_OBS, OBS, REWARDS

logger = logging.getLogger(__name__)

#: the row columns that must be finite (the step and hold-out bookkeeping columns may carry NaN markers)
CHECKED = {OBS: "observations", NEXT_OBS: "observations", ACTIONS: "actions", REWARDS: "rewards",
           DEP: "de-pointing", DEP_NEXT: "de-pointing"}


def nonfinite_columns(rows: dict[str, np.ndarray]) -> list[str]:
    """The quantities (``CHECKED`` names) in ``rows`` with a NaN or an infinity, in a stable order."""
    bad = []
    for key, what in CHECKED.items():
        if key in rows and not np.isfinite(rows[key]).all() and what not in bad:
            bad.append(what)
    return bad


def finite_rows(episodes: Iterable, to_rows: Callable[[list], dict | None]
                ) -> tuple[dict[str, np.ndarray] | None, int, int, list[str]]:
    """``(rows of the finite chunks or None, rows dropped, chunks dropped, what was non-finite)``;
    ``to_rows(list_of_chunks)`` is the usual conversion (``episodes_to_rows``)."""
    kept, dropped_rows, dropped_chunks, what = [], 0, 0, []
    for ep in episodes:
        rows = to_rows([ep])
        if rows is None:
            continue
        bad = nonfinite_columns(rows)
        if bad:
            dropped_rows += len(rows[REWARDS])
            dropped_chunks += 1
            what += [w for w in bad if w not in what]
        else:
            kept.append(rows)
    if not kept:
        return None, dropped_rows, dropped_chunks, what
    merged = kept[0] if len(kept) == 1 else {k: np.concatenate([p[k] for p in kept], axis=0) for k in kept[0]}
    return merged, dropped_rows, dropped_chunks, what


class NonFiniteGuard:
    """Counts dropped rows and decides when a run must stop: ``limit_rows`` dropped in a row, none kept."""

    def __init__(self, limit_rows: int, scenario_hint: str):
        self.limit_rows = int(limit_rows)
        self.scenario_hint = scenario_hint
        self.streak = 0

    def update(self, counters: dict, kept_rows: int, dropped_rows: int, dropped_chunks: int, what: list[str]) -> None:
        if dropped_rows:
            counters["dropped_nonfinite_rows"] = counters.get("dropped_nonfinite_rows", 0) + dropped_rows
            counters["dropped_nonfinite_chunks"] = counters.get("dropped_nonfinite_chunks", 0) + dropped_chunks
            n = counters["dropped_nonfinite_chunks"]
            if n <= 5 or n % 100 == 0:
                logger.warning("depoint: dropped %d episode chunk(s) (%d env steps) with non-finite %s; not stored "
                               "in the replay buffer (%d chunks dropped so far)", dropped_chunks, dropped_rows,
                               " and ".join(what), n)
        self.streak = 0 if kept_rows else self.streak + dropped_rows
        if self.streak >= self.limit_rows:
            raise UserInputError(
                f"every episode chunk of the last {self.streak} env steps had non-finite {' and '.join(what)} "
                f"(NaN or inf), so there is nothing to train on; the scenario cannot be simulated as configured: "
                f"{self.scenario_hint}")


def scenario_hint(scen) -> str:
    """The scenario's settings that shape the measured values, for the error message."""
    n = scen.noise
    return (f"scenario {scen.name!r}: check noise.peak_snr_db={n.peak_snr_db}, noise.extra_sigma_db="
            f"{n.extra_sigma_db}, noise.position_error_deg={n.position_error_deg}, noise.n_samples={n.n_samples} "
            f"and the antenna pattern (aut.kind={scen.aut.kind})")
