# Fully centralized GRU-TD3 (paper III-A, Fig. 2 left): one actor moves every UAV from the estimated
# state of all of them; one twin critic on the joint state and action; team reward.
name: centralized
structure: centralized
td3:            # Fujimoto et al. 2018 defaults
  gamma: 0.99
  tau: 0.005
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  batch_size: 256
  hidden: [256, 256]  # Fujimoto's; as accurate here at 64-64, 2.5x faster (docs/results/sweeps.md): --set 'td3.hidden=[64, 64]'
  policy_delay: 2
  target_noise: 0.2
  target_noise_clip: 0.5
  exploration_noise: 0.1
  warmup_steps: 5000
  # RLlib training_intensity. 1.0 (Fujimoto's) at these 256-256 nets. The Table I rows (64-64) train 0.25 with
  # 4 envs per runner since 2026-12-25, at 1.9-2.2x the env steps/s and the same or better validation RMSE once
  # the GRU's cadence was fixed (docs/results/defaults_validation.md); not yet validated at 256-256
  updates_per_env_step: 1.0
  buffer_capacity: 1000000
estimator:      # GRU de-pointing estimator (paper III-C, Fig. 3)
  kind: gru
  hidden: 64
  num_layers: 1
  lr: 1.0e-3
  use_rate: true
  train_every: episode    # or: update (one GRU step per TD3 minibatch)
  data: buffer            # or: episode (only the episode just collected, the paper's wording)
  epochs: 20              # x one episode of rows per training (~80 GRU steps of 256)
  batch_size: 256
  gate: true              # a trained GRU acts only once it measures a fresh episode better
env_runners:    # sampling (RLlib's env_runners naming)
  num_envs_per_env_runner: 1  # envs stepped together per EnvRunner (batched actor call); 4: see updates_per_env_step
residual_gate:  # after training: the residual formation's scale, chosen on validation episodes (offset actions)
  enabled: true
  episodes: 200           # per candidate scale and start protocol (random, formation)
  scales: [0.0, 0.5, 1.0] # 0: the base formation (no residual), 1: the actor as trained
  rule: one_se            # the simplest (scale, measurement) within one paired SE of the best; or: best
