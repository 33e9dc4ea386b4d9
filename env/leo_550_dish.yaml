# Beyond the paper (issue 10): a LEO pass. The 2D dish of parabolic_2d tracks a 550 km satellite through
# the zenith; 3 UAVs 200 m out hold the measuring formation around the moving commanded direction within
# their speed limit. Positions and de-pointing are offsets from the commanded direction in a frame that
# moves with it (env/beyond.py). See docs/results/beyond_paper.md.
name: leo_550_dish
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
track:                     # the commanded direction follows a 550 km LEO pass through the site's zenith
  kind: orbit
  start_s: null            # the episode (100 s) centred on the culmination
  aut_normal_azel_deg: [0.0, 90.0]   # (planar arrays only)
  altitude_km: 550.0       # zenith rate 0.760 deg/s with the Earth's rotation (0.790 without)
  inclination_deg: 53.0
  raan_deg: 0.0
  arg_latitude_deg: 20.0   # the pass happens at 15.9 deg N
  earth_rotation: true
  cross_track_km: 0.0      # a zenith pass
uav:                       # UAVs 200 m out: 3 m/s is 0.86 deg/s, so the 0.76 deg/s track takes most of it
  range_m: 200.0
  max_speed_m_s: 3.0
  max_accel_m_s2: 2.0
  position_error_m: 0.0
  separation_m: null       # geometry.collision_distance_deg
  gust: null
