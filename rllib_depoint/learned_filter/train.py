"""Supervised training of the learned filter, apart from the RL: MSE on the residual over the tracker by
truncated BPTT (the GRU state carried across the episode's chunks, gradients cut between them), early
stopping and model selection on validation-seed episodes only.

The loss counts the steps the Table I metric scores (steps >= the reward's start step); the earlier steps
still feed the state.  Validation episodes are flown exactly as the evaluation flies them (the Kalman
controller's formation from its start, no exploration residual).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch

from ..env.config import ScenarioConfig
from .data import cached, collect, feature_names, filter_scenario
from .model import LearnedFilter, save_filter

#: bump when the features or the data protocol change (the cache key)
DATA_VERSION = 1
#: the seed of the data's batching and base-tracker draws (``data.collect``): the validation episodes a gate
#: re-flies (``learned_filter.baseline``) are the training's exactly
DATA_SEED = 17


@dataclass
class TrainSettings:
    train_episodes: int = 1000
    val_episodes: int = 50
    random_start_fraction: float = 0.5
    hidden: int = 64
    layers: int = 1
    chunk_steps: int = 50  # truncated BPTT length
    batch_episodes: int = 32
    lr: float = 2e-3
    #: "plateau": x0.3 once validation stalls for half the patience; "cosine": a cosine decay to 0 over
    #: ``max_epochs`` (the step size that let the first epochs move fast stops stirring the end's minimum)
    lr_schedule: str = "plateau"
    max_epochs: int = 30
    patience: int = 4  # validations without improvement before stopping
    validations_per_epoch: int = 4
    max_minutes: float = 10.0
    seed: int = 0
    threads: int = 1  # torch intra-op threads (the box is shared: one by default)
    num_envs: int = 250


def scored_rows(cfg: ScenarioConfig, n_rows: int) -> np.ndarray:
    """Which rows of a recorded episode the Table I metric scores: row 0 is the reset's match, row k the
    match of step k - 1, and steps >= start_step count (``evaluation.rollout.episode_rmse``)."""
    return np.arange(n_rows) - 1 >= cfg.reward.start_step


def episode_rmse_deg(estimate_deg: np.ndarray, truth_deg: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Per-episode RMSE (n,), degrees, of the error norm over the scored rows; arrays (n, T, d)."""
    err = np.linalg.norm(estimate_deg[:, rows] - truth_deg[:, rows], axis=-1)
    return np.sqrt(np.mean(err**2, axis=1))


def cosine_lr(lr: float, step: int, total_steps: int) -> float:
    """The cosine schedule's step size at ``step`` of ``total_steps``: ``lr`` at 0, ``lr`` / 2 halfway, 0 at the end."""
    return 0.5 * lr * (1.0 + np.cos(np.pi * min(step, total_steps) / max(total_steps, 1)))


def data_key(cfg: ScenarioConfig, split: str, n: int, explore: bool, random_start_fraction: float,
             base=None) -> str:
    """The cache file's name; ``base``: another base tracker than the Kalman one (``bayes_base``)."""
    key = {"cfg": filter_scenario(cfg).model_dump(mode="json"), "v": DATA_VERSION, "split": split, "n": n,
           "explore": explore, "rs": random_start_fraction}
    if base is not None:
        key["base"] = base.record()
    text = json.dumps(key, sort_keys=True)
    tag = "" if base is None else f"{base.name}_"
    return f"{cfg.name}_{cfg.geometry.n_uavs}u_{tag}{split}_{n}_{hashlib.sha256(text.encode()).hexdigest()[:12]}.npz"


def datasets(cfg: ScenarioConfig, s: TrainSettings, cache_dir: Path, log=print, base=None):
    """(training, validation) data, from the cache where they are there; also the generation wall times.
    ``base``: the base tracker if not the Kalman one (``bayes_base.BayesBase``: its features and formation)."""
    names = (feature_names if base is None else base.feature_names)(cfg.geometry.n_uavs, cfg.geometry.dims)
    times = {}
    out = []
    for split, n, explore in (("training", s.train_episodes, True), ("validation", s.val_episodes, False)):
        path = cache_dir / data_key(cfg, split, n, explore, s.random_start_fraction, base)
        t0 = time.time()
        make = partial(collect, cfg, split, n, explore=explore, random_start_fraction=s.random_start_fraction,
                       num_envs=s.num_envs, seed=DATA_SEED, progress=partial(_progress, log, split),
                       make_controller=None if base is None else base.make_controller)
        data = cached(path, make, len(names))
        times[split] = {"seconds": round(time.time() - t0, 1), "file": str(path),
                        "steps": int(data["features"].shape[0] * data["features"].shape[1])}
        log(f"{split} data: {data['features'].shape} in {times[split]['seconds']} s ({path.name})")
        out.append(data)
    return out[0], out[1], times


def _progress(log, split: str, done: int, total: int) -> None:
    log(f"  {split}: {min(done, total)}/{total} episodes")


def _validate(model: LearnedFilter, val: dict, rows: np.ndarray) -> float:
    corr = model.correct_episodes(val["features"])
    return float(episode_rmse_deg(val["tracker_deg"] + corr, val["truth_deg"], rows).mean())


def train_filter(cfg: ScenarioConfig, out: Path, settings: TrainSettings, cache_dir: Path, log=print,
                 base=None) -> dict:
    """Train on ``settings.train_episodes`` training-seed episodes, select on validation; save into ``out``.
    ``base``: the base tracker if not the Kalman one (``bayes_base.BayesBase``), kept in filter.json."""
    s = settings
    torch.set_num_threads(int(s.threads))
    torch.manual_seed(s.seed)
    rng = np.random.default_rng(s.seed)
    train, val, data_times = datasets(cfg, s, cache_dir, log, base)
    x_np = train["features"]
    n, t_len, f = x_np.shape
    rows = scored_rows(cfg, t_len)
    y_np = train["truth_deg"] - train["tracker_deg"]
    flat = x_np.reshape(-1, f)
    mean, std = flat.mean(axis=0), flat.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)  # a constant feature (e.g. a fixed prior std) is left as it is
    scale = float(np.sqrt(np.mean(y_np[:, rows] ** 2))) or 1.0
    model = LearnedFilter(f, cfg.geometry.dims, s.hidden, s.layers, mean, std, scale)
    opt = torch.optim.Adam(model.parameters(), lr=s.lr)
    x, y = torch.from_numpy(x_np), torch.from_numpy(y_np.astype(np.float32))
    mask = torch.from_numpy(rows)
    tracker_val = float(episode_rmse_deg(val["tracker_deg"], val["truth_deg"], rows).mean())
    best = {"val_rmse_deg": _validate(model, val, rows), "epoch": 0.0,
            "state": {k: v.clone() for k, v in model.state_dict().items()}}
    log(f"validation: tracker {tracker_val:.5f} deg; untrained filter {best['val_rmse_deg']:.5f} deg")
    history, stale, t0 = [], 0, time.time()
    groups_per_epoch = -(-n // s.batch_episodes)
    groups_per_check = max(1, groups_per_epoch // s.validations_per_epoch)
    done = False
    for epoch in range(s.max_epochs):
        perm = rng.permutation(n)
        groups = [perm[i:i + s.batch_episodes] for i in range(0, n, s.batch_episodes)]
        for gi, g in enumerate(groups):
            if s.lr_schedule == "cosine":
                for pg in opt.param_groups:
                    pg["lr"] = cosine_lr(s.lr, epoch * groups_per_epoch + gi, s.max_epochs * groups_per_epoch)
            model.train()
            state, idx = None, torch.from_numpy(g)
            xb, yb = x[idx], y[idx]
            for c in range(0, t_len, s.chunk_steps):
                m = mask[c:c + s.chunk_steps]
                pred, state = model(xb[:, c:c + s.chunk_steps], state)
                state = state.detach()
                if not bool(m.any()):
                    continue
                loss = ((pred[:, m] - yb[:, c:c + s.chunk_steps][:, m]) ** 2).mean() / scale**2
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                opt.step()
            if (gi + 1) % groups_per_check and gi + 1 != len(groups):
                continue
            v = _validate(model, val, rows)
            at = round(epoch + (gi + 1) / len(groups), 2)
            history.append({"epoch": at, "val_rmse_deg": v, "seconds": round(time.time() - t0, 1)})
            log(f"epoch {at:5.2f}: validation {v:.5f} deg (tracker {tracker_val:.5f}), {time.time() - t0:.0f} s")
            if v < best["val_rmse_deg"]:
                best = {"val_rmse_deg": v, "epoch": at, "state": {k: t.clone() for k, t in model.state_dict().items()}}
                stale = 0
            else:
                stale += 1
                if stale == s.patience // 2 and s.lr_schedule == "plateau":  # halfway to stopping: a smaller step first
                    for pg in opt.param_groups:
                        pg["lr"] *= 0.3
            if stale >= s.patience or time.time() - t0 > 60 * s.max_minutes:
                done = True
                break
        if done:
            break
    model.load_state_dict(best["state"])
    names = (feature_names if base is None else base.feature_names)(cfg.geometry.n_uavs, cfg.geometry.dims)
    record = {"scenario": filter_scenario(cfg).model_dump(mode="json"), "features": names, "settings": asdict(s),
              "base_tracker": {"name": "kalman"} if base is None else base.record(),
        "training": {"train_steps": int(n * t_len), "train_episodes": int(n),
                     "train_seeds": [int(train["episode_seeds"][0]), int(train["episode_seeds"][-1])],
                     "val_episodes": int(len(val["features"])),
                     "val_seeds": [int(val["episode_seeds"][0]), int(val["episode_seeds"][-1])],
                     "data": data_times, "train_seconds": round(time.time() - t0, 1),
                     "best_epoch": best["epoch"], "val_rmse_deg": best["val_rmse_deg"],
                     "val_tracker_rmse_deg": tracker_val, "history": history}}
    save_filter(model, out, record)
    log(f"best validation {best['val_rmse_deg']:.5f} deg at epoch {best['epoch']} (tracker {tracker_val:.5f}; "
        f"ratio {best['val_rmse_deg'] / tracker_val:.3f}); saved to {out}")
    return record
