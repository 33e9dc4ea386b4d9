# Centralized critic, decentralized actors (paper III-B): actor i sees the estimated state of all
# UAVs, a_i = mu_i(s_1..s_N); one critic shared by the team on the joint state and action, team reward.
name: ctde_joint
structure: ctde_joint
td3:            # Fujimoto et al. 2018 defaults (the code's, PolicyConfig), but for the nets and the update ratio:
                # this project's setting since 2026-12-25 (issue 20; docs/results/defaults_validation.md)
  gamma: 0.99
  tau: 0.005
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  batch_size: 256
  # 64-64: as accurate as Fujimoto's 256-256 here (docs/results/sweeps.md) and 2.5x faster; the code's defaults:
  # --set 'td3.hidden=[256, 256]' --set estimator.hidden=64 --set td3.updates_per_env_step=1.0
  # --set env_runners.num_envs_per_env_runner=1 (what Fig. 4 trains: reproduce_rows.FIG4_PINS)
  hidden: [64, 64]
  policy_delay: 2
  target_noise: 0.2
  target_noise_clip: 0.5
  exploration_noise: 0.1
  warmup_steps: 5000
  # RLlib training_intensity (Fujimoto's: 1.0). A quarter update per env step with 4 envs per runner: on the
  # demo row the gate's 200 validation episodes measure the same (0.02265 / 0.02265 deg, seeds 0-1) in 4.2-5.6x
  # less training time; on the Table I rows the same or better (defaults_validation.md), but the calibrated
  # 2D 2-UAV row, which keeps 1.0 and 1 env (reproduce_rows.OLD_TD3_SETTING)
  updates_per_env_step: 0.25
  buffer_capacity: 1000000
estimator:      # GRU de-pointing estimator (paper III-C, Fig. 3)
  kind: gru
  hidden: 32              # the code's default (and Fig. 4's) 64; 32 beside the 64-64 nets (reproduce_rows.NETS)
  num_layers: 1
  lr: 1.0e-3
  use_rate: true
  train_every: episode    # or: update (one GRU step per TD3 minibatch)
  data: buffer            # or: episode (only the episode just collected, the paper's wording)
  epochs: 20              # x one episode of rows per training (~80 GRU steps of 256)
  batch_size: 256
  gate: true              # a trained GRU acts only once it measures a fresh episode better
  warm_start:             # supervised GRU data before the RL: the Kalman controller's episodes (step actions only)
    episodes: 0           # 0: off (the shipped project setting's GRU refines the Kalman tracker from its first step)
    action_noise: 0.5     # largest per-episode std of the noise on its actions, action units
    epochs: 2             # passes over those rows with the warm-up data
    keep: 0.0             # share of every later GRU round's rows drawn from them (0: the warm start only)
env_runners:    # sampling (RLlib's env_runners naming)
  num_envs_per_env_runner: 4  # envs stepped together per EnvRunner (batched actor call); one training iteration
                              # is one episode of each, so a budget of env steps rounds up to 4 episodes
residual_gate:  # after training: the residual formation's scale, chosen on validation episodes (offset actions)
  enabled: true
  episodes: 200           # per candidate scale and start protocol (random, formation)
  scales: [0.0, 0.5, 1.0] # 0: the base formation (no residual), 1: the actor as trained
  rule: one_se            # the simplest (scale, measurement) within one paired SE of the best; or: best
