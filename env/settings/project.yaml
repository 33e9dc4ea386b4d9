# This project's measurement-system setting, the default of every command (docs/results/README.md):
# actions are residuals on the CRB-optimal formation around the Kalman tracker's prediction, and the GRU
# refines the tracker's estimate, gated so that it never measures worse than the tracker it refines; the
# matcher's window centre is clipped to the plausible de-pointing range, and its grid point is refined to
# sub-grid (both chosen on validation episodes with `depoint select`, docs/calibration.md). Applied over the scenario YAML
# (then --env-set); `--setting paper` for the paper's, `--setting none` for the YAML as written.
name: project
description: this project's setting -- residual offsets on the CRB formation around the Kalman prediction, a gated GRU on the Kalman estimate
overrides:
  action.mode: offset
  action.base: crb
  action.offset_range_deg: 0.5
  action.anchor: kalman
  observation.include_estimate: true
  observation.include_kalman: true
  estimator.prior_limit_deg: 1.5
  estimator.refine: true
