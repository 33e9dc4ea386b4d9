"""``depoint simulate``: recorded sessions written from the simulator, with the truth, so that every claim of
``depoint measure`` can be checked against it.

The episodes are ``depoint evaluate``'s: the same rollout (``evaluation.rollout.run_episodes``), seeds from
a named range (``evaluation/seeds.py``; test by default) and, with a policy, the same controller
(``PolicyController``) and gate.  A recorder around the controller reads what the env measured after every
step (``env.last_info``): the UAVs' positions, the probes' powers (dB) and the true de-pointing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..env import BatchedDepointEnv
from ..env.config import with_step_actions
from ..errors import UserInputError
from ..evaluation import seeds
from ..evaluation.conditions import PolicyController
from ..evaluation.controllers import KalmanController
from ..evaluation.limits import centred_formation_deg
from ..evaluation.rollout import run_episodes
from .format import Session, write_session


class _Recorder:
    """A controller that flies ``inner`` and records the env's measurement of each step (reset included)."""

    def __init__(self, inner):
        self.inner, self.name = inner, inner.name
        self.batches: list[list[dict]] = []
        self._own = getattr(inner, "estimate_deg", None)

    def _snap(self) -> None:
        info = self._env.last_info
        row = {k: info[k].copy() for k in ("positions_deg", "powers_db", "depointing_deg")}
        if self._env.layout.eval_angle is not None:  # an ESA's steering: the observation's evaluation angle
            env = self._env
            row["steering_deg"] = np.broadcast_to(env._evaluation_angle_deg(), (env.num_envs, env.dims)).copy()
        self.batches[-1].append(row)

    def initial_positions_deg(self, env):
        return self.inner.initial_positions_deg(env)

    def reset(self, env):
        self.inner.reset(env)
        self._env = env
        self.batches.append([])
        self._snap()

    def act(self, obs, env):
        return self.inner.act(obs, env)

    def estimate_deg(self, obs):
        # run_episodes asks for this right after every step: the step's measurement is in last_info
        self._snap()
        return self._own(obs) if self._own is not None else self._env.last_info["estimate_deg"]


def simulate_sessions(out: Path, episodes: int, cfg=None, policy=None, split: str = "test", start: str = "random",
                      suffix: str = ".csv", offset: int = 0, num_envs: int = 100) -> list[Path]:
    """Write ``episodes`` sessions into the existing folder ``out``: flown by ``policy`` (a
    ``chain.MeasuringPolicy``) on its scenario, or by the Kalman controller's formation on ``cfg``.  Episode
    i has seed ``split`` start + ``offset`` + i.  Returns the session files."""
    if suffix not in (".csv", ".parquet"):
        raise UserInputError(f"session format {suffix!r}: allowed .csv, .parquet")
    first = int(seeds.split(split).seeds(episodes, offset)[0])
    if policy is not None:
        cfg = policy.cfg
        env = BatchedDepointEnv(cfg, num_envs=min(num_envs, episodes), seed=first)
        starts = centred_formation_deg(env) if start == "formation" else None
        controller, flown_by = PolicyController(policy.policy, starts), policy.label
        meta_extra = {"policy": policy.source, "start": start}
    else:
        env = BatchedDepointEnv(with_step_actions(cfg), num_envs=min(num_envs, episodes), seed=first)
        controller, flown_by = KalmanController(env), f"{cfg.name} kalman (the Kalman controller's formation)"
        meta_extra = {"start": "formation"}
    rec = _Recorder(controller)
    run_episodes(env, rec, episodes, seed=first, with_crb=False, with_kalman=False)
    written = []
    step_s = cfg.motion.step_s
    for b, batch in enumerate(rec.batches):
        stacked = {k: np.stack([row[k] for row in batch], axis=1) for k in batch[0]}  # (E, T, ...)
        for j in range(env.num_envs):
            i = b * env.num_envs + j
            if i >= episodes:
                break
            t = stacked["positions_deg"].shape[1]
            meta = {"aut": cfg.name, "step_s": step_s, "source": "simulated", "controller": flown_by,
                    "split": split, "episode_seed": first + i, "episode": offset + i, **meta_extra}
            s = Session(meta=meta, time_s=np.arange(t) * step_s, positions=stacked["positions_deg"][j],
                        powers=stacked["powers_db"][j], truth_deg=stacked["depointing_deg"][j],
                        steering_deg=stacked["steering_deg"][j] if "steering_deg" in stacked else None)
            written.append(write_session(Path(out) / f"session_{split}_{first + i}{suffix}", s))
    return written
