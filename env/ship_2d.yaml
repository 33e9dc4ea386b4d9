# Beyond the paper (issue 10): a ship. The 2D dish of parabolic_2d on a ship in sea state 5; the
# de-pointing is what the antenna's tracking loop leaves of the roll and pitch (physics/vehicle.py). The
# Kalman tracker keeps its random-acceleration model, moment-matched to this motion.
name: ship_2d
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
motion:                    # a ship in sea state 5 (roll 12 deg, pitch 4 deg), seen through the tracking loop
  kind: ship
  step_s: 0.1
  los_azimuth_deg: 45.0    # the satellite 45 deg off the bow to port
  los_elevation_deg: 30.0
  axis: elevation          # (1D only)
  loop:                    # a slow type-2 loop (0.3 Hz): it leaves 11% of the roll and 30% of the pitch
    order: 2
    bandwidth_hz: 0.3
    damping: 0.7
  sea_state: 5
  roll_amplitude_deg: null
  roll_period_s: 10.0
  pitch_amplitude_deg: null
  pitch_period_s: 6.0
  yaw_amplitude_deg: 0.0
  yaw_period_s: 12.0
  components: 3            # an irregular sea: 3 sinusoids per axis, periods within +-15%
  period_spread: 0.15
estimator:
  search_halfwidth_deg: 1.0
  prior: centre
  prior_limit_deg: null    # the project setting clips the window centre to 1.5 deg
  refine: false
  matcher: grid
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
