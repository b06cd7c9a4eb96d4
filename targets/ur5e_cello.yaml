# cellocc rig description: the reference UR5e cello rig (Sudhoff et al., 2026).
# Units are in the key names. Poses are [x, y, z, rx, ry, rz]: metres and an
# axis-angle rotation vector in radians, in the robot's base frame.
format_version: 1
name: ur5e_cello_reference
description: >-
  Reference UR5e cello rig whose calibration was used on a real UR5e; the
  eight waypoints were taught in Freedrive.

robot:
  model: ur5e
  # UR5e user manual v5.8 via Universal_Robots_ROS2_Description joint_limits.yaml
  joint_position_min_rad: [-6.283185, -6.283185, -3.141593, -6.283185, -6.283185, -6.283185]
  joint_position_max_rad: [6.283185, 6.283185, 3.141593, 6.283185, 6.283185, 6.283185]
  joint_speed_max_rad_s: [3.141593, 3.141593, 3.141593, 3.141593, 3.141593, 3.141593]
  # UR publishes no joint accelerations. These caps are a safety ceiling, not
  # a capability: the reference arm reached 99th percentiles of 2.1, 6.0, 12.2,
  # 9.8, 8.1, 2.0 rad/s^2 (peaks to ~44 on the elbow) in its own crossings
  # (RTDE log); the caps allow about 2.5x that on the elbow and 3x on the
  # wrists, stay below ur_rtde's 40 rad/s^2 input check, and every planned
  # crossing is also checked against the joint torques (below) through RNEA.
  joint_accel_max_rad_s2: [15.0, 15.0, 30.0, 30.0, 30.0, 30.0]
  # UR5e user manual v5.8 (ROS2 description): 150 N m base..elbow, 28 N m wrists
  joint_torque_max_n_m: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
  tcp_speed_max_m_s: 1.0
  control_period_s: 0.002
  # Speed/acceleration used by the unhurried approach from and retreat to the safe pose.
  approach_speed_rad_s: 0.5
  approach_accel_rad_s2: 1.0

tool:
  # T_flange_tcp: the bow's contact frame as set on the pendant.
  tcp_pose: [0.028210, -0.096107, -0.099690, 0.0, 0.0, 0.0]
  payload_kg: 0.26
  payload_cog_m: [0.050, -0.008, 0.024]

# frog / tip TCP poses per string, taught in Freedrive.
strings:
  A:
    frog: [0.300717, 0.793568, 0.099710, -1.543522, -2.354886, 1.346770]
    tip: [0.473130, 0.413197, 0.256308, -1.460523, -2.310116, 1.445804]
  D:
    frog: [0.302785, 0.749849, 0.117254, -1.664082, -2.084265, 1.037965]
    tip: [0.340414, 0.280157, 0.176342, -1.614554, -2.044811, 1.042279]
  G:
    frog: [0.281203, 0.681663, 0.104673, -1.812194, -1.940154, 0.493748]
    tip: [0.162016, 0.201321, 0.059415, -1.929773, -1.931323, 0.555056]
  C:
    frog: [0.256663, 0.610083, 0.062624, -1.743236, -1.524514, 0.163823]
    tip: [0.079816, 0.285182, -0.086655, -1.819646, -1.658258, 0.180931]

bowing:
  # interpolate: rotate from the frog's to the tip's taught rotation along the
  # stroke (what movel between the two taught poses does); hold_frog: keep
  # the frog's rotation along the whole line (the paper's convention).
  orientation: interpolate
  # Largest rotation difference frog->tip accepted on one string [deg].
  max_frog_tip_rotation_deg: 15.0
  # Bow left within this of the planned stroke: finish at the end pose (paper).
  finish_tolerance_m: 0.025
  # A note keeps at least this fraction of its written length sounding when
  # a crossing takes its time from the end of the note.
  min_sounding_fraction: 0.3
  # Notes above this MIDI pitch are refused (B5).
  highest_pitch: 83
  # default profile only: strokes move at least this fast, so short notes get
  # more than the paper's 7 mm of bow (the paper profile uses alpha alone).
  min_bow_speed_m_s: 0.08
  # Strokes never ask the bow for more acceleration than this [m/s^2] (ramps of
  # a quarter of the stroke): a very short note gets a short stroke instead.
  max_bow_accel_m_s2: 2.0

rests:
  # Rests at least this long lift the bow clear; shorter ones stop on the string.
  lift_min_s: 0.6
  lift_clearance_m: 0.03
  lift_time_s: 0.2

crossing:
  # default profile: lift along this base-frame direction by clearance_m.
  lift_direction: [0.1, 0.0, 0.5]
  clearance_m: 0.012
  # paper profile: the paper's Delta_out, clipped to what the arm reaches.
  paper_lift_m: [0.1, 0.0, 0.5]
  # Reach margin kept inside the workspace when a lift is clipped [m].
  reach_margin_m: 0.05

# What one score may ask (optional; these are the defaults): a longer note, a longer
# program or more notes is refused, naming the note, before anything is planned.
score_limits:
  max_note_s: 60.0
  max_program_s: 7200.0
  max_notes: 20000

# Joint configuration of the safe pose the program starts from and returns to
# (first sample of the reference Twinkle log: above the D string near the frog).
safe_joints_rad: [-2.425796, -0.622472, 1.273577, -1.439409, -1.432306, -2.703677]

# --- fitted geometry (appended by compiler/sim/rigfit.py; do not edit by hand) ---
# The taught poses fix neither the hair's place on the TCP nor the strings.
# rigfit.py fits a full-size cello (bridge spacing 14-17 mm on a 40-50 mm
# arc, 7.5 mm at the nut, 0.69 m strings, real gauges) and the hair (fixed
# in the tool frame) so that the hair presses its string with 1.5 N all
# along every taught stroke (as movel interpolates it) and, when they are
# beside the project, at every in-note pose of the real robot's RTDE logs
# (robust loss). Points are in the base frame [m] unless named *_tcp_m (tool
# frame); solids are boxes in the cello frame T_base_cello. `cellocc rig
# check` prints the residuals.
cello:
  fitted_by: compiler/sim/rigfit.py (cellocc rig check --write)
  hair:
    frog_tcp_m: [-0.022673, 0.04096, 0.128694]
    tip_tcp_m: [0.546666, 0.17863, -0.001305]
    normal_tcp: [0.198689, 0.099033, 0.975046]
    radius_m: 0.0005
  stick:
    frog_tcp_m: [-0.026647, 0.038979, 0.109193]
    tip_tcp_m: [0.544282, 0.177441, -0.013006]
    radius_m: 0.004
  strings:
    A:
      gauge_m: 0.0008
      bowing_point_m: [0.296244, 0.759283, -0.037158]
      bridge_m: [0.336737, 0.755174, -0.063286]
      nut_m: [-0.240949, 0.813789, 0.309464]
    D:
      gauge_m: 0.00105
      bowing_point_m: [0.280837, 0.747519, -0.021771]
      bridge_m: [0.338193, 0.741048, -0.058315]
      nut_m: [-0.241114, 0.806405, 0.310782]
    G:
      gauge_m: 0.00135
      bowing_point_m: [0.288725, 0.730542, -0.027565]
      bridge_m: [0.336397, 0.724396, -0.057975]
      nut_m: [-0.241918, 0.798949, 0.310934]
    C:
      gauge_m: 0.00175
      bowing_point_m: [0.276026, 0.71703, -0.027436]
      bridge_m: [0.331185, 0.709104, -0.063264]
      nut_m: [-0.243305, 0.791648, 0.309896]
  T_base_cello:
  - [-0.836962, -0.112003, 0.535677, 0.285458]
  - [0.101846, -0.993611, -0.048623, 0.738593]
  - [0.537701, 0.013861, 0.843022, -0.028483]
  - [0.0, 0.0, 0.0, 1.0]
  solids:
    bridge:
      center_m: [-0.059947, 0.0, -0.047268]
      half_m: [0.0025, 0.045, 0.042]
    fingerboard:
      center_m: [0.340053, 0.0, -0.020768]
      half_m: [0.29, 0.03, 0.0125]
    neck:
      center_m: [0.460053, 0.0, -0.061268]
      half_m: [0.17, 0.02, 0.028]
    scroll:
      center_m: [0.715053, 0.0, -0.053268]
      half_m: [0.085, 0.03, 0.045]
    upper_bout:
      center_m: [0.230053, 0.0, -0.164268]
      half_m: [0.11, 0.1725, 0.075]
    c_bout:
      center_m: [0.025053, 0.0, -0.164268]
      half_m: [0.095, 0.1175, 0.075]
    lower_bout:
      center_m: [-0.242447, 0.0, -0.164268]
      half_m: [0.1725, 0.22, 0.075]
  endpin_base_m: [0.795846, 0.673766, -0.551392]
  stand_base_m:
    foot: [0.322291, 0.729817, -0.551392]
    top: [0.322291, 0.729817, -0.35994]
    half_width_m: 0.02
  pedestal_radius_m: 0.08
  floor_z_m: -0.551392
  fit:
    arc_radius_m: 0.042377
    bridge_spacing_m: [0.015046, 0.016751, 0.017]
    target_penetration_m: 0.0025
    logs: allegro, long-long-ago, paganini, twinkle
    residual_max_m: {waypoints: 0.00554, strokes: 0.00554, logs: 0.003511}
