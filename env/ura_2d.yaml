# A 2D electronically steered planar array (24 x 24, half-wavelength) evaluated at el 5 deg;
# n_uavs 2, 3 or 4 (override with --n-uavs). Calibration: see docs/calibration.md.
name: ura_2d
aut:
  kind: ura
  n_x: 24
  n_y: 24
  spacing_wl: 0.5
  taper: uniform
  element_exponent_q: 1.0
  evaluation_angle_deg: [0.0, 5.0]
geometry:
  dims: 2
  n_uavs: 3
  area_halfwidth_deg: 5.0
  max_step_deg: 0.1
  collision_distance_deg: 0.1
noise:
  peak_snr_db: 30.0
  n_samples: 1
  extra_sigma_db: 0.0
  position_error_deg: 0.0
motion:
  step_s: 0.1
  natural_freq_hz: 0.05
  damping: 0.5
  rms_deg: 0.6
estimator:
  search_halfwidth_deg: 1.0
  prior: centre
  refine: false
reward:
  start_step: 50
  collision_penalty: 0.1
episode:
  length: 1000
  history: 5
