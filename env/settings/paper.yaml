# The paper's measurement-system setting (docs/results/README.md): the UAVs are commanded by displacements
# (action = step * geometry.max_step_deg) and the GRU reads positions and powers only; the matcher's window
# follows the formation, unclipped, and the match is a grid point (the paper's 0.05 deg granularity). `--setting paper` applies these dotted scenario fields over the scenario
# YAML (then --env-set); `--setting none` runs the YAML as written.
name: paper
description: the paper's setting -- step actions, the GRU on positions and powers, an unclipped search window
overrides:
  action.mode: step
  action.base: none
  action.anchor: match
  observation.include_estimate: false
  observation.include_kalman: false
  estimator.prior_limit_deg: null
  estimator.refine: false
