"""A trained learned filter as a column of ``depoint evaluate`` (``--learned-filter DIR``), beside the
classical baselines on the same test episodes, behind a gate chosen on validation episodes.

The column flies the filter's base formation (the Kalman controller's, or the Bayes filter's on its own
prediction, rotating for a ``bayes_scan`` base: ``bayes_base``) and reports as its own measurement the
base's posterior plus the GRU's correction, the GRU state carried from the reset's match, as in training.

The gate: the learned output is used only where the filter's own validation episodes (filter.json's
``training.val_episodes``, flown exactly as training validated on them) say that it beats its base by more
than the paired standard error of the difference, and still does without its single most favourable
episode (``evaluate.beats``: a gain one episode carries is not one); otherwise the column reports the
base's posterior.  The decision is kept in ``<filter>/gate_validation.json`` (keyed by the weights' sha256 and the rule: a
retrained filter is gated again), so the test episodes never choose it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from ..env.batched import BatchedDepointEnv
from ..env.config import ScenarioConfig
from ..errors import UserInputError
from ..evaluation.compare import Condition
from ..outputs import sha256_file
from . import DEFAULT_CACHE
from .bayes_base import base_of
from .data import RecordingKalmanController, collect, feature_names, filter_scenario, load_npz
from .evaluate import beats
from .model import META_FILE, WEIGHTS_FILE, LearnedFilter, load_filter
from .train import DATA_SEED, data_key, episode_rmse_deg, scored_rows

#: the gate's record, kept in the filter's folder
GATE_FILE = "gate_validation.json"
FLAG = "--learned-filter"
#: the gate's rule, in words (``evaluate.beats``), kept in its record
RULE = ("learned used only if learned - base < -(paired SE) on these validation episodes, and still so "
        "without the one episode most in the learned filter's favour")


class LearnedFilterController:
    """The base's recording controller (its formation, no exploration) with, as its own measurement, the
    base's posterior plus the learned correction (``use_learned``; else the base's posterior alone)."""

    name = "learned_filter"

    def __init__(self, env: BatchedDepointEnv, model: LearnedFilter, base, use_learned: bool):
        # particle seed 0, as the bayes_powers / bayes_scan columns: the gated-off column is that column
        self.base = RecordingKalmanController(env) if base is None else base.make_controller(env, None, 0)
        self.model, self.use_learned = model, bool(use_learned)
        base_name = "kalman" if base is None else base.name
        self.own_measurement = ("filtered", "learned filter (its own)" if use_learned
                                else f"its base {base_name}'s estimate (gated off)")

    def initial_positions_deg(self, env):
        return self.base.initial_positions_deg(env)

    def reset(self, env):
        self.base.reset(env)  # takes (and records) the reset's match
        self._state, self._fed, self._correction = None, 0, None
        self._advance()

    def act(self, obs, env):
        action = self.base.act(obs, env)
        self._advance()
        return action

    def estimate_deg(self, obs):
        """The de-pointing (E, d), degrees, after the step just taken: the base's posterior (+ the correction)."""
        self.base.estimate_deg(obs)
        self._advance()
        est = self.base.tracker_deg[-1].astype(np.float64)
        return est + self._correction if self.use_learned else est

    @torch.no_grad()
    def _advance(self) -> None:
        # the rows the base recorded since the last call, through the GRU with its state carried on
        rows = self.base.rows
        if len(rows) == self._fed:
            return
        y, self._state = self.model(torch.as_tensor(np.stack(rows[self._fed:], axis=1)), self._state)
        self._correction = y[:, -1].numpy().astype(np.float64)
        self._fed = len(rows)


def _differences(a, b, prefix: str = "") -> list[tuple[str, object, object]]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(a.keys() | b.keys()):
            out += _differences(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [(prefix.rstrip("."), a, b)]


def load_checked_filter(folder: str | Path, cfg: ScenarioConfig):
    """(model, filter.json, base) of the filter in ``folder``, checked against the scenario ``cfg`` it is to
    fly (step actions); UserInputError naming the flag, the file and the field otherwise."""
    folder = Path(folder)
    try:
        model, meta = load_filter(folder)
        base = base_of(meta)
    except UserInputError as exc:
        raise UserInputError(f"{FLAG} {folder}: {exc}") from exc
    trained = meta.get("scenario")
    if not isinstance(trained, dict):
        raise UserInputError(f"{FLAG} {folder}: {META_FILE} has no field 'scenario' (the scenario it was trained on)")
    wrong = _differences(trained, filter_scenario(cfg).model_dump(mode="json"))
    if wrong:
        shown = "; ".join(f"{k}: filter {a!r}, here {b!r}" for k, a, b in wrong[:5])
        more = f" and {len(wrong) - 5} more" if len(wrong) > 5 else ""
        raise UserInputError(f"{FLAG} {folder}: trained for scenario {trained.get('name')!r}, not this one "
                             f"({cfg.name!r}, {cfg.geometry.n_uavs} UAVs): field scenario.{wrong[0][0]} differs "
                             f"({shown}{more}); train a filter on this scenario (depoint filter train)")
    names = (feature_names if base is None else base.feature_names)(cfg.geometry.n_uavs, cfg.geometry.dims)
    if meta.get("features") != names or model.n_features != len(names) or model.dims != cfg.geometry.dims:
        raise UserInputError(f"{FLAG} {folder}: {META_FILE} field 'features' ({meta.get('features')!r}) is not "
                             f"the {len(names)} inputs this version records for its base ({names!r})")
    training = meta.get("training")
    if not isinstance(training, dict) or not isinstance(training.get("val_episodes"), int) \
            or training["val_episodes"] < 1:
        raise UserInputError(f"{FLAG} {folder}: {META_FILE} field 'training.val_episodes' missing or not a "
                             f"positive integer (the validation episodes the gate is chosen on)")
    return model, meta, base


def _validation_data(cfg: ScenarioConfig, meta: dict, base, cache_dir) -> dict:
    """The filter's validation episodes as training flew them (``train.datasets``: its seed and batching),
    read from the training's cache where it is there (never written: the gate only reads)."""
    settings = meta.get("settings") or {}
    n = int(meta["training"]["val_episodes"])
    rs = float(settings.get("random_start_fraction", 0.0))
    names = (feature_names if base is None else base.feature_names)(cfg.geometry.n_uavs, cfg.geometry.dims)
    path = Path(cache_dir) / data_key(cfg, "validation", n, False, rs, base) if cache_dir else None
    if path is not None and path.is_file():
        return load_npz(path, len(names))
    return collect(cfg, "validation", n, explore=False, random_start_fraction=rs,
                   num_envs=int(settings.get("num_envs", 250)), seed=DATA_SEED,
                   make_controller=None if base is None else base.make_controller)


def stored_gate(folder: str | Path, flag: str = FLAG) -> dict | None:
    """The gate record kept in ``folder``/GATE_FILE if it holds these weights (sha256) and this rule, else None;
    UserInputError naming ``flag`` and the file where it is not JSON."""
    folder = Path(folder)
    stored = folder / GATE_FILE
    if not stored.is_file():
        return None
    try:
        record = json.loads(stored.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserInputError(f"{flag} {folder}: {stored.name} is not a gate record ({exc}); delete it to "
                             f"choose the gate again") from exc
    if isinstance(record, dict) and record.get("weights_sha256") == sha256_file(folder / WEIGHTS_FILE) \
            and "use_learned" in record and record.get("rule") == RULE:  # (an older rule's record: chosen again)
        return record
    return None


def validation_gate(folder: str | Path, model: LearnedFilter, meta: dict, base, cfg: ScenarioConfig,
                    cache_dir: str | Path | None = DEFAULT_CACHE) -> dict:
    """The gate's record: learned against base, paired, on the filter's validation episodes, and
    ``use_learned`` = ``evaluate.beats``: the learned filter's mean is below the base's by more than the
    paired SE, with and without the one episode most in its favour.  Read from
    ``folder``/GATE_FILE where it holds this filter's weights, else computed and written there."""
    folder = Path(folder)
    record = stored_gate(folder)
    if record is not None:
        return record
    sha, stored = sha256_file(folder / WEIGHTS_FILE), folder / GATE_FILE
    data = _validation_data(cfg, meta, base, cache_dir)
    rows = scored_rows(cfg, data["features"].shape[1])
    learned = episode_rmse_deg(data["tracker_deg"] + model.correct_episodes(data["features"]), data["truth_deg"],
                               rows)
    own_base = episode_rmse_deg(data["tracker_deg"], data["truth_deg"], rows)
    vs = beats(learned, own_base)
    trained_val = (meta.get("training") or {}).get("val_rmse_deg")
    record = {
        "weights_sha256": sha, "scenario": cfg.name, "base_tracker": "kalman" if base is None else base.name,
        "split": "validation", "validation_episodes": int(learned.size),
        "first_episode_seed": int(data["episode_seeds"][0]),
        "learned_mean_rmse_deg": float(learned.mean()), "base_mean_rmse_deg": float(own_base.mean()), **vs,
        "rule": RULE, "use_learned": vs.pop("beats"),
        # the same episodes training selected the filter on: its recorded validation RMSE, for a check
        "training_val_rmse_deg": trained_val,
    }
    try:  # kept beside the filter, atomically; a read-only folder only loses the cache
        tmp = stored.with_name(stored.name + ".tmp")
        tmp.write_text(json.dumps(record, indent=2))
        os.replace(tmp, stored)
    except OSError:
        pass
    return record


def gate_summary(gate: dict) -> str:
    used = "learned filter used" if gate["use_learned"] else f"its base {gate['base_tracker']} reported"
    return (f"learned filter gate: {used} (validation, {gate['validation_episodes']} episodes: learned - base "
            f"{gate['diff_deg']:+.5f} +- {gate['paired_se_deg']:.5f} deg paired SE, ratio {gate['ratio']:.3f}"
            + (f"; without its best episode {gate['diff_without_best_episode_deg']:+.5f} +- "
               f"{gate['paired_se_without_best_episode_deg']:.5f}" if "diff_without_best_episode_deg" in gate else "")
            + ")")


def learned_filter_condition(env: BatchedDepointEnv, folder: str | Path, checked=None, gate: dict | None = None,
                             cache_dir: str | Path | None = DEFAULT_CACHE) -> tuple[Condition, dict]:
    """The learned filter's condition on ``env`` (step actions, the filter's scenario) and its gate record;
    ``checked``, ``gate``: ``load_checked_filter``'s and ``validation_gate``'s results where the caller has
    them already."""
    model, meta, base = checked or load_checked_filter(folder, env.cfg)
    gate = gate or validation_gate(folder, model, meta, base, env.cfg, cache_dir)
    ctl = LearnedFilterController(env, model, base, gate["use_learned"])
    base_name = "kalman" if base is None else base.name
    label = (f"{env.cfg.name} learned filter {Path(folder).name} on the {base_name} base, in its formation "
             f"({env.cfg.geometry.n_uavs} sensors; gate: {'learned' if gate['use_learned'] else 'base'})")
    return Condition("learned_filter", label, ctl, env, kalman=False), gate
