# The paper's own setting on the 2D dish with 3 UAVs (step actions, GRU on raw positions and powers), which
# did not learn at the shipped settings (docs/results/paper_setting.md: 1.36 deg after 30k steps, against
# 0.063 deg for the follow baseline). Sweeps the learner: network and GRU sizes, learning rates,
# exploration noise and warm-up. Defaults trial: policies/centralized.yaml as shipped.
name: paper_2d
description: learner settings in the paper's setting, 2D dish, 3 UAVs
scenario: ../env/parabolic_2d.yaml
policy: ../policies/centralized.yaml
setting: paper
n_uavs: 3
metric: validation_rmse_deg
mode: min
budget:
  steps_per_trial: 25000
  report_every_steps: 2500
  grace_period_steps: 10000
  reduction_factor: 2
  time_budget_s: 3600            # the whole sweep: about an hour on the shared 2-core box
trials: 16                       # at most; the time budget decides how many run
concurrency: 2
seed: 0
validation:
  episodes: 10
defaults_trial: true
space:
  policy:
    td3.hidden: {dist: layers, layers: {low: 1, high: 3}, width: {dist: choice, values: [64, 128, 256]}}
    estimator.hidden: {dist: choice, values: [32, 64, 128]}
    estimator.lr: {dist: loguniform, low: 3.0e-4, high: 3.0e-3}
    td3.actor_lr: {dist: loguniform, low: 1.0e-4, high: 1.0e-3}
    td3.exploration_noise: {dist: uniform, low: 0.05, high: 0.4}
    td3.warmup_steps: {dist: int, low: 2000, high: 8000}
