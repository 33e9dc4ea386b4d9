# Paper 2D cases: the same 0.6 m Ku-band dish (HPBW 2.55 deg), UAVs on the az/el sphere around it;
# n_uavs 2, 3 or 4 (override with --n-uavs). Calibration: see docs/calibration.md.
name: parabolic_2d
aut:
  kind: parabolic
  diameter_m: 0.6
  frequency_hz: 14.25e+9     # Hz (YAML needs the sign in the exponent to read a float)
  taper_p: 1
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
  kind: random_acceleration   # the paper's model (ship, land: env/beyond_config.py)
  step_s: 0.1
  natural_freq_hz: 0.05
  damping: 0.5
  rms_deg: 0.6
estimator:
  search_halfwidth_deg: 1.0
  prior: centre
  prior_limit_deg: null    # the project setting clips the window centre to 1.5 deg
  refine: false
  matcher: fast
  gain_offset: unknown
  calibration_error_db: 0.2
observation:               # the paper's observation (the settings in env/settings/ change it)
  include_estimate: false
  include_kalman: false
  tracker: kalman           # or bayes_powers: the particle filter on the raw powers (observation.bayes_powers)
  bayes_powers: {q_scale: 4.0, level_memory: 1.0, n_particles: 4000}
action:                    # the paper's step actions
  mode: step
  offset_range_deg: 2.0
  base: none
  anchor: match
  base_radius_scale: 1.0    # action.base crb: the base formation's offsets x this
  base_rotation_deg_per_step: 0.0  # 2D, action.base crb: the base turned per step (a conical scan)
reward:
  start_step: 50
  collision_penalty: 0.1
episode:
  length: 1000
  history: 5
track: null                # fixed commanded direction (orbit, tle, scan: env/beyond_config.py)
uav: null                  # the paper's perfect control (real UAVs: env/beyond_config.py)
