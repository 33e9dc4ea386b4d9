"""Feasibility probe of the GRU's warm start (issue 20 item 4; docs/results/paper_setting.md): can the paper
setting's GRU (raw positions and powers, 5-step block) learn the 2D 3-UAV measurement by supervised learning
on plenty of simulated data from exploratory formations?

Data: the Kalman controller from random starts with Gaussian action noise (std drawn per episode below 0.5
action units), training seeds; held out: 100 validation episodes flown by the Kalman controller without
noise.  Prints the per-step match's RMSE on the held-out steps (>= the reward's start step) and the GRU's after
each epoch (Adam 1e-3, batch 256, step size x0.7 every second epoch after the sixth).

    .venv/bin/python benchmarks/gru_warm_start_probe.py [TRAIN_EPISODES=200] [GRU_HIDDEN=64] [MINUTES=5]
"""

import sys
import time

import numpy as np
import torch

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.seeds import TRAINING, VALIDATION
from rllib_depoint.evaluation.controllers import KalmanController
from rllib_depoint.policies.nets import GRUEstimator

ENVS = 100


def collect(cfg, n_episodes: int, first_seed: int, noise_max: float, rng):
    """(blocks, de-pointing after, before, match error, step) of every step of ``n_episodes`` episodes."""
    env = BatchedDepointEnv(cfg, num_envs=ENVS)
    obs_rows, dep_rows, prev_rows, match_err, steps = [], [], [], [], []
    for b in range(n_episodes // ENVS):
        obs = env.reset(episode_seeds=first_seed + b * ENVS + np.arange(ENVS))
        controller = KalmanController(env)
        controller.reset(env)
        std = rng.uniform(0, noise_max, (ENVS, 1, 1))
        prev = env.last_info["depointing_deg"]
        for _ in range(env.episode_length):
            action = controller.act(obs, env) + std * rng.standard_normal((ENVS, env.n_uavs, env.dims))
            obs, _, _, info = env.step(np.clip(action, -1, 1))
            obs_rows.append(obs.astype(np.float32))
            dep_rows.append(info["depointing_deg"])
            prev_rows.append(prev)
            match_err.append(np.linalg.norm(info["estimate_deg"] - info["depointing_deg"], axis=-1))
            steps.append(info["step"].copy())
            prev = info["depointing_deg"]
    return tuple(np.concatenate(x) for x in (obs_rows, dep_rows, prev_rows, match_err, steps))


def main(train_episodes: int = 200, hidden: int = 64, minutes: float = 5.0) -> None:
    torch.set_num_threads(1)
    cfg = load_scenario("env/parabolic_2d.yaml", setting="paper", n_uavs=3)
    rng = np.random.default_rng(0)
    t0 = time.time()
    train = collect(cfg, train_episodes, TRAINING.start + 777_000, 0.5, rng)
    held = collect(cfg, 100, VALIDATION.start, 0.0, rng)
    print(f"collected {len(train[0])} training rows, {len(held[0])} held-out rows in {time.time() - t0:.0f} s",
          flush=True)
    net = GRUEstimator(BatchedDepointEnv(cfg, num_envs=1).layout, hidden=hidden)
    x, y, p = (torch.as_tensor(a, dtype=torch.float32) for a in train[:3])
    xv, yv = torch.as_tensor(held[0]), torch.as_tensor(held[1], dtype=torch.float32)
    scored = held[4] >= cfg.reward.start_step
    net.fit_normalizer(x[:50000], y[:50000])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def held_out_rmse() -> float:
        with torch.no_grad():
            est = torch.cat([net(xv[i:i + 20000])[:, -1] for i in range(0, len(xv), 20000)])
        return float(np.sqrt((est - yv).pow(2).sum(-1).numpy()[scored].mean()))

    print(f"held-out match RMSE {np.sqrt((held[3][scored] ** 2).mean()):.4f} deg, GRU before training "
          f"{held_out_rmse():.4f} deg", flush=True)
    gen, n, t0, epoch = torch.Generator().manual_seed(0), len(x), time.time(), 0
    mse = torch.nn.functional.mse_loss
    while time.time() - t0 < minutes * 60:
        perm = torch.randperm(n, generator=gen)
        for j in range(0, n - 255, 256):
            ix = perm[j:j + 256]
            est, s = net(x[ix]), net.dep_scale
            loss = mse(est[:, -1] / s, y[ix] / s) + mse(est[:, -2] / s, p[ix] / s)
            opt.zero_grad()
            loss.backward()
            opt.step()
        epoch += 1
        if epoch % 2 == 0 and epoch > 6:
            for group in opt.param_groups:
                group["lr"] *= 0.7
        print(f"epoch {epoch} ({time.time() - t0:.0f} s): held-out GRU RMSE {held_out_rmse():.4f} deg", flush=True)


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]), *(float(a) for a in sys.argv[3:4]))
