# Network sweep (issue 12): actor/critic width and depth, GRU size, learning rates, target-policy and
# exploration noise of GRU-TD3 (centralized) on the 1D dish in this project's setting (Table I's setting),
# 2 UAVs, at the Table I 1D budget (20,000 env steps). Defaults trial: policies/centralized.yaml as shipped.
name: network
description: TD3/GRU network and learning settings, 1D dish, project setting
scenario: ../env/parabolic_1d.yaml
policy: ../policies/centralized.yaml
setting: project
n_uavs: 2
metric: validation_rmse_deg      # the GRU measurement's RMSE on the validation episodes
mode: min
budget:
  steps_per_trial: 20000
  report_every_steps: 2000       # one Tune iteration: validation + checkpoint
  grace_period_steps: 8000       # warm-up (5000 random steps) + 3 episodes of learning before ASHA may stop it
  reduction_factor: 2
  time_budget_s: 3600            # the whole sweep: about an hour on the shared 2-core box
trials: 24                       # at most; the time budget decides how many run
concurrency: 2
seed: 0
validation:
  episodes: 10
defaults_trial: true
space:
  policy:
    td3.hidden: {dist: layers, layers: {low: 1, high: 3}, width: {dist: choice, values: [32, 64, 128, 256]}}
    estimator.hidden: {dist: choice, values: [16, 32, 64, 128]}
    estimator.lr: {dist: loguniform, low: 3.0e-4, high: 3.0e-3}
    td3.actor_lr: {dist: loguniform, low: 1.0e-4, high: 1.0e-3}
    td3.critic_lr: {dist: loguniform, low: 1.0e-4, high: 1.0e-3}
    td3.target_noise: {dist: uniform, low: 0.05, high: 0.4}
    td3.exploration_noise: {dist: uniform, low: 0.02, high: 0.3}
