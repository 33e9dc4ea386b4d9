# Reward sweep (issue 12): collision weight and distance, the reward's start step and the offset range of
# the residual formation, GRU-TD3 (centralized) on the 1D dish in this project's setting, 2 UAVs.
# Every trial is scored from step 50 (the base scenario's reward.start_step), whatever start step it trains with.
# Metric: the per-step match's RMSE with the policy's formation -- what the reward and the offset range act on;
# the GRU measurement (anchored on the Kalman tracker and gated, so never worse than it) is recorded beside it
# but sat within 0.0236-0.0247 deg for every network in tune/network.yaml. Nets fixed at the small sizes the
# network sweep found as accurate and about twice as fast (docs/results/sweeps.md).
name: reward
description: reward and action-range settings, 1D dish, project setting
scenario: ../env/parabolic_1d.yaml
policy: ../policies/centralized.yaml
setting: project
n_uavs: 2
metric: validation_match_rmse_deg
mode: min
budget:
  steps_per_trial: 20000
  report_every_steps: 2000
  grace_period_steps: 8000
  reduction_factor: 2
  time_budget_s: 3600            # the whole sweep: about an hour on the shared 2-core box
trials: 24                       # at most; the time budget decides how many run
concurrency: 2
seed: 0
validation:
  episodes: 10
fixed:
  policy: {td3.hidden: [64, 64], estimator.hidden: 32}
defaults_trial: true           # the scenario's reward and action fields as shipped
space:
  scenario:
    reward.collision_penalty: {dist: uniform, low: 0.0, high: 1.0}
    geometry.collision_distance_deg: {dist: uniform, low: 0.02, high: 0.3}
    reward.start_step: {dist: int, low: 0, high: 200}
    action.offset_range_deg: {dist: loguniform, low: 0.1, high: 2.0}
