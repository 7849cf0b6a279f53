# realistic.yaml with the paper's own low-texture simulation: plain-coloured shapes on a plain table and no
# distractors. Every other number is realistic's, with its source (kept identical: a test checks that only
# scene.table, scene.objects and scene.distractors differ). Fixed before any evaluation run.
name: plain
description: >
  realistic with plain-coloured shapes on a plain table and no distractors (the paper's low-texture simulation): the
  same D435, light, calibration and arm.
depth:
  # D435 in its recommended depth mode, 848x480 at 30 fps (librealsense wiki "D400 Series Visual Presets").
  baseline: 0.050          # m; Keselman et al., "Intel RealSense Stereoscopic Depth Cameras" (arXiv:1705.05548) and Intel's tuning whitepaper: 50 mm
  focal_px: 424.0          # px at 848 wide; Intel's formula f = 0.5 * Xres / tan(HFOV / 2) with HFOV = 90 deg (Intel, "Subpixel Linearity Improvement for D400", rev 1.3)
  subpixel_rms: 0.08       # px; "best to use about 0.08" (A. Grunnet-Jepsen, Intel RealSense CTO, librealsense issue #3904); RMS_z = z^2 * 0.08 / (f * B)
  correlation_px: 1.5      # px (native); assumption: Intel publishes no matching-window size; errors of neighbours are shared over a window of a few pixels, modelled as white disparity noise blurred with sigma 1.5 px
  depth_unit: 0.001        # m; the default depth unit, "1mm" (librealsense issue #999)
  min_z: 0.195             # m; D435 Min-Z at 848x480, D400 data sheet (Table 4-12, as quoted); the formula f*B/126 disparities gives 0.168 m
  max_z: 10.0              # m; D435 range up to ~10 m (D400 data sheet); beyond the scene here
  edge_band_px: 1          # px; assumption: the D4 invalidates mixed-surface matches at depth steps, seen as 1-2 px rims of zeros in D435 images
  edge_jump: 0.04          # relative depth step between neighbours treated as a discontinuity; assumption (a 1 cm step at 0.25 m)
  occlusion_shadow: true   # the left imager is the reference; what the right imager cannot see has no depth (D400 data sheet, "Invalid Depth Band")
  # Dark surfaces absorb the 850 nm pattern and lose depth: "dark grey or black absorbs light ... the darker the color
  # shade ... the less depth detail" (Intel support, realsense-ros issue #2789); glossy black ABS parts were invisible
  # to a D415 (librealsense issue #8225). Both qualitative, and a matte black surface can match well (librealsense
  # issue #6834), so the dropout is partial. The visible grey level stands in for the IR reflectance (assumption).
  dark_level: 20.0         # grey level; assumption: only near-black surfaces (the sources above, qualitative)
  dark_invalid: 0.3        # probability; assumption (no published dropout rate; partial, as #6834 says black can match)
  specular_level: 250.0    # grey level; highlights saturate the IR imagers; assumption
  specular_invalid: 0.5    # probability; assumption
  # Depth-scale bias, one per camera (drawn once per robot, like the mount): a camera whose calibrated f*B is off by a
  # fraction reads every depth off by it. An out-of-the-box D435 averaged 980.70 mm over 10^6 readings of a target at
  # 1000 mm, 1.93 % short (M. Calvert, "Improving the depth map accuracy of RealSense cameras by an order of
  # magnitude", calvert.ch, 2018). One camera: taking its error as one std is an assumption.
  scale_error: 0.019       # relative std (the measurement above)
colour:
  # The D435's colour imager is an OmniVision OV2740 (1920x1080, ~1.4 um pixels, rolling shutter; FRAMOS D435e manual).
  # EMVA 1288 noise model: shot noise (variance = electrons) plus read noise, scaled by the gain.
  full_well_e: 4500        # electrons; assumption: OmniVision publishes no EMVA data for the OV2740; ~4.5 ke- is the order of 1.4 um pixels
  read_noise_e: 2.5        # electrons RMS; assumption, same reason
  gain: [1.0, 2.0]         # analog gain drawn per episode; auto-exposure indoors; assumption
  exposure: [0.85, 1.15]   # residual brightness of auto-exposure between episodes; assumption
  # White balance, model (a): the D435 streams colour with auto white balance on (librealsense issue #9152 turns it
  # off through enable_auto_white_balance), so the camera divides out the light's tint. Its estimate is the known
  # illuminant, the colour a neutral surface facing up takes under TinyRenderer's light (the table, most of every
  # view), as a stand-in for the AWB's own estimate: grey-world on these frames would take the brown table for the
  # light's colour. TinyRenderer leaves its ambient white, so shadows and faces turned from a warm light stay cooler.
  white_balance: 0.05      # per-channel gain 1 +- 0.05 left after the balance: residual auto white balance; assumption
  blur_sigma_px: [0.3, 0.7]  # px at 256x256; the fixed-focus f/2.0 lens (FRAMOS D435e manual) is slightly soft at 0.2-0.3 m; assumption
  # Noise at the sensor's scale: the frame is the 1920x1080 image, streamed at 848x480 (the colour modes are the whole
  # 16:9 field scaled: Fx 306.2 px at 424x240 is a third of 918.6 at 1280x720, librealsense issue #7300), centre-cropped
  # to its 480 rows and resized to 256x256 (robots/real/realsense.py), so (1080/256)^2 = 17.8 native pixels average
  # into one frame pixel and the noise std falls by their square root. The simulator computes it from focal lengths,
  # (native_focal_px / frame fx)^2 = (1370/326.6)^2 = 17.6, fx from the 42.8 deg vertical FOV at 256 px (ROBOT.yaml).
  native_focal_px: 1370    # px at 1920x1080; factory colour Fx at 1280x720 of a D435i, 908.8 px (realsense-ros issue #2456), and a D435, 918.6 px (librealsense issue #7300), x 1.5
  # seconds from exposure to the host, drawn per episode: a frame shows the world that long ago. Intel (librealsense
  # issue #1242, 2018): the RGB stream has the most latency, 100-140 ms on Windows, less on Linux; librealsense's
  # latency tool (issue #4955) measured 85-133 ms at 30 fps on a D415 (424x240 to 640x480); realsense-ros issue
  # #2686: ~66 ms mean RGB latency on a D435.
  latency_s: [0.06, 0.14]
lighting:
  direction_cone_deg: 30   # the main light within 30 deg of the nominal direction: another lamp or window; assumption
  colour_temperature_k: [3000, 6500]  # K; lamps from warm to daylight white (EN 12464-1 groups: < 3300, 3300-5300, > 5300 K)
  ambient: [0.45, 0.65]    # TinyRenderer coefficients around the ideal 0.55 / 0.45 / 0.05; assumption
  diffuse: [0.35, 0.55]    # assumption, as ambient
  specular: [0.02, 0.10]   # assumption, as ambient
  shadows: true            # the main light casts shadows, as a lamp does
calibration:
  # The best published flange hand-eye residual, with a 3D scanner, is < 0.28 mm and < 0.25 deg (arXiv:2407.16041).
  # A wrist RGB camera calibrated from a printed board does worse; assumption: 1 mm and 0.25 deg per axis.
  mount_translation_mm: 1.0   # std per axis, per robot (assumption above)
  mount_rotation_deg: 0.25    # std per axis, per robot (assumption above)
  remount_translation_mm: 0.0   # the camera stays on the robot between the demos' session and the episodes
  remount_rotation_deg: 0.0     # as remount_translation_mm
  # Intel publishes no accuracy for the factory colour intrinsics (the 1.9 % once cited here is a depth-scale error:
  # depth.scale_error). Assumption: 0.4 % of fx (5.5 px at 1920 wide, 1.3 px at 256), a fraction of a percent.
  focal_error: 0.004       # relative std of fx, fy per robot (assumption above)
  principal_point_px: 1.0  # px at 256x256; assumption
actuation:
  repeatability_mm:        # ISO 9283 pose repeatability
    ur3: 0.1               # UR3 (CB3) technical specifications: +-0.1 mm
    iiwa: 0.15             # KUKA LBR iiwa 14 R820 specification: +-0.15 mm
  latency_s: 0.033         # one camera frame at 30 fps (the depth mode above) between the image and the command taking effect
scene:
  table: plain             # plain: one colour, no texture (the paper's low-texture simulation)
  table_colour_jitter: 25  # grey levels per channel around the nominal table colour; assumption
  objects: plain           # plain-coloured shapes: nothing but their outlines and colour for the flow
  distractors: [0, 0]      # none: the paper's simulated scenes hold only the task's objects
  fixture_position_jitter_m: 0.02   # sorter / surface placed by hand: +-2 cm; assumption
  fixture_yaw_jitter_deg: 10.0      # placed by hand: +-10 deg; assumption
  # Wood on wood is ~0.45 static ("very general" handbook value; eng-tips thread 218777), but PyBullet cannot hold
  # these convex meshes at that friction: at 0.4 a resting shape sank 2.4 mm into the table and crept 2-16 mm in
  # 2 s with nothing touching it (measured, seeds 0-2), which no wooden block does. The shapes keep the friction
  # the simulator holds them with (0.8, as the ideal world) until the contact model is fixed.
  friction: [0.8, 0.8]
  mass_kg: [0.018, 0.032]  # 27-42 cm^3 shapes in beech at ~700-750 kg/m^3 (commonly quoted beech density)
