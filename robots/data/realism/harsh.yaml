# The realistic cell on a bad day: badly lit (strong gain, wider exposure and white-balance error, the light from
# anywhere within 60 deg), badly calibrated (a larger mount error, and a camera taken off and put back since the
# demos were recorded: every episode has its own re-mount, the demos of a bank share the session's mount),
# cluttered (2-4 distractors), a plain table and plain-coloured shapes (nothing but their outlines for the flow to
# hold on to). Sensor, arm and depth numbers are those of realistic.yaml unless a comment says otherwise; their
# sources are given there. Fixed before any evaluation run.
name: harsh
description: >
  realistic, badly lit, badly calibrated and cluttered: high gain, a camera re-mounted since the demos in every
  episode, 2-4 distractors, a plain table and plain-coloured shapes.
depth:
  baseline: 0.050
  focal_px: 424.0
  subpixel_rms: 0.10       # px; the upper end of Intel's "Subpixel RMS error of less than 0.1" (BKMs for tuning D4xx)
  correlation_px: 1.5
  depth_unit: 0.001
  min_z: 0.195
  max_z: 10.0
  edge_band_px: 2          # wider rims at steps under poor exposure; assumption
  edge_jump: 0.04
  occlusion_shadow: true
  dark_level: 30.0         # assumption: more surfaces counted as too dark (the visible grey stands in for the IR reflectance; realistic.yaml)
  dark_invalid: 0.5
  specular_level: 245.0
  specular_invalid: 0.5
  scale_error: 0.019       # the same camera as realistic: its depth-scale bias and source
colour:
  full_well_e: 4500
  read_noise_e: 2.5
  gain: [2.0, 6.0]         # dim light: auto-exposure raises the gain; assumption
  exposure: [0.7, 1.3]
  white_balance: 0.10      # residual after the auto white balance (realistic.yaml says which model); twice realistic's, assumption
  blur_sigma_px: [0.5, 1.2]
  native_focal_px: 1370    # the same sensor and frame as realistic (its source and derivation)
  latency_s: [0.06, 0.14]  # as realistic: the D435's colour latency does not depend on the light
lighting:
  direction_cone_deg: 60
  colour_temperature_k: [2700, 7000]
  ambient: [0.30, 0.60]
  diffuse: [0.30, 0.70]
  specular: [0.02, 0.20]
  shadows: true
calibration:
  mount_translation_mm: 2.0     # a quick calibration: twice the realistic error; assumption
  mount_rotation_deg: 0.5
  remount_translation_mm: 1.5   # per episode: the camera taken off and put back since the demos' session; assumption
  remount_rotation_deg: 0.5
  focal_error: 0.008       # twice realistic's assumed 0.4 % (a quick calibration); assumption
  principal_point_px: 2.0
actuation:
  repeatability_mm:
    ur3: 0.1
    iiwa: 0.15
  latency_s: 0.067         # two camera frames at 30 fps; assumption (a loaded host)
scene:
  table: plain
  table_colour_jitter: 40
  objects: plain
  distractors: [2, 4]
  fixture_position_jitter_m: 0.03
  fixture_yaw_jitter_deg: 15.0
  friction: [0.8, 0.8]     # see realistic.yaml: the simulator cannot hold the shapes at lower friction
  mass_kg: [0.018, 0.032]
