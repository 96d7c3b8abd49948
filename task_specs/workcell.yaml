# The one workcell shared by every task: two Aubo i5 arms facing each other across a table
# (contralateral, as the YOTO paper), each with a parallel-jaw gripper of 80 mm opening, and a
# fixed third-person binocular camera behind the teacher. World frame: origin at the table-top
# centre, z up, +x away from the camera, +y to the teacher's left. SI units; angles in degrees
# unless a field says radians (the URDF-style origin_rpy).
name: yoto_bimanual_workcell

robot:
  name: aubo_i5
  source: >-
    Aubo i5 kinematic table from AUBO Robotics' aubo_description package (aubo_i5.urdf, joints
    shoulder_joint .. wrist3_joint: origins and rpy copied verbatim); joint ranges and speeds from
    the AUBO i5 datasheet (+-175 deg, 150 deg/s shoulder..elbow, 180 deg/s wrist); reach 886.5 mm.
    Link masses from the same URDF, rounded; collision capsules fitted to the link outlines.
  base_geoms:
    - {type: cylinder, pos: [0, 0, 0.05], size: [0.075, 0.05], rgba: [0.25, 0.25, 0.28, 1]}
  joints:
    - name: shoulder
      origin_xyz: [0, 0, 0.122]
      origin_rpy: [0, 0, 3.141592653589793]
      limit_deg: [-175, 175]
      max_velocity_deg_s: 150
      max_acceleration_deg_s2: 300
      max_jerk_deg_s3: 1500
      effort_nm: 150
      link: {mass_kg: 5.05, com: [0, 0.0035, -0.0084], diag_inertia: [0.0148, 0.0143, 0.0095]}
      geoms:  # yaw housing down to the base column, and the housing of the shoulder-pitch motor
        - {type: cylinder, fromto: [0, 0, -0.075, 0, 0, 0.03], size: [0.066]}
        - {type: capsule, fromto: [0, 0, 0, 0, 0.075, 0], size: [0.06]}
    - name: upper_arm
      origin_xyz: [0, 0.1215, 0]
      origin_rpy: [-1.5707963267948966, -1.5707963267948966, 0]
      limit_deg: [-175, 175]
      max_velocity_deg_s: 150
      max_acceleration_deg_s2: 300
      max_jerk_deg_s3: 1500
      effort_nm: 150
      link: {mass_kg: 11.0, com: [0.204, 0, 0.0165], diag_inertia: [0.0287, 0.4129, 0.4058]}
      geoms:  # pitch housing (along the joint axis) and the upper-arm tube to the elbow
        - {type: cylinder, fromto: [0, 0, -0.065, 0, 0, 0.065], size: [0.066]}
        - {type: capsule, fromto: [0, 0, 0, 0.408, 0, 0], size: [0.052]}
    - name: forearm
      origin_xyz: [0.408, 0, 0]
      origin_rpy: [-3.141592653589793, 0, 0]
      limit_deg: [-175, 175]
      max_velocity_deg_s: 150
      max_acceleration_deg_s2: 300
      max_jerk_deg_s3: 1500
      effort_nm: 150
      link: {mass_kg: 3.1, com: [0.1886, 0, 0.0985], diag_inertia: [0.0049, 0.0847, 0.0836]}
      geoms:  # elbow housing and the forearm tube to wrist 1
        - {type: cylinder, fromto: [0, 0, -0.06, 0, 0, 0.06], size: [0.058]}
        - {type: capsule, fromto: [0.05, 0, 0, 0.376, 0, 0], size: [0.042]}
    - name: wrist1
      origin_xyz: [0.376, 0, 0]
      origin_rpy: [3.141592653589793, 0, 1.5707963267948966]
      limit_deg: [-175, 175]
      max_velocity_deg_s: 180
      max_acceleration_deg_s2: 360
      max_jerk_deg_s3: 1800
      effort_nm: 30
      link: {mass_kg: 1.6, com: [0, 0.0107, 0.0022], diag_inertia: [0.0022, 0.0014, 0.0021]}
      geoms:
        - {type: cylinder, fromto: [0, 0, -0.05, 0, 0, 0.05], size: [0.045]}
        - {type: capsule, fromto: [0, 0, 0, 0, 0.1025, 0], size: [0.042]}
    - name: wrist2
      origin_xyz: [0, 0.1025, 0]
      origin_rpy: [-1.5707963267948966, 0, 0]
      limit_deg: [-175, 175]
      max_velocity_deg_s: 180
      max_acceleration_deg_s2: 360
      max_jerk_deg_s3: 1800
      effort_nm: 30
      link: {mass_kg: 1.6, com: [0, -0.0107, 0.0022], diag_inertia: [0.0022, 0.0014, 0.0021]}
      geoms:
        - {type: cylinder, fromto: [0, 0, -0.05, 0, 0, 0.05], size: [0.045]}
        - {type: capsule, fromto: [0, 0, 0, 0, -0.094, 0], size: [0.042]}
    - name: wrist3
      origin_xyz: [0, -0.094, 0]
      origin_rpy: [1.5707963267948966, 0, 0]
      limit_deg: [-175, 175]
      max_velocity_deg_s: 180
      max_acceleration_deg_s2: 360
      max_jerk_deg_s3: 1800
      effort_nm: 30
      link: {mass_kg: 0.38, com: [0, 0.0002, -0.0192], diag_inertia: [0.0002, 0.0002, 0.0003]}
      geoms:  # wrist-3 housing behind the flange (the link frame is the flange)
        - {type: cylinder, fromto: [0, 0, -0.045, 0, 0, 0], size: [0.045]}
  gripper:
    max_opening_m: 0.08
    body_length_m: 0.10
    finger_length_m: 0.06
    finger_width_m: 0.022
    finger_thickness_m: 0.012
    tcp_depth_m: 0.02
    mass_kg: 0.5
    finger_mass_kg: 0.05
    squeeze_force_n: 30
    close_time_s: 0.6

# Home: each arm folded low beside its own table edge, gripper pointing straight down, every link
# farther than 0.45 m from the centre line y = 0, so that no link stands between the camera and
# the table centre. L's TCP rests at (-0.20, 0.55, 0.14), R's (the same joint angles, the arm
# turned 180 deg) at (0.20, -0.55, 0.14); the highest link point is 0.45 m above the table, every
# link is at least 1.5 cm from the table and from its own arm (tests/test_robot_fk.py checks it).
arms:
  L:
    base_xyz: [0.0, 0.55, 0.0]
    base_yaw_deg: -90
    home_deg: [-52.6, 51.6, 141.8, 0.2, 90.0, 37.4]
  R:
    base_xyz: [0.0, -0.55, 0.0]
    base_yaw_deg: 90
    home_deg: [-52.6, 51.6, 141.8, 0.2, 90.0, 37.4]

table:
  size_m: [0.9, 1.3]
  thickness_m: 0.04
  friction: 0.8

camera:
  width: 640
  height: 480
  fovy_deg: 58
  baseline_m: 0.06
  position: [-0.78, 0.0, 0.62]
  look_at: [0.08, 0.0, 0.0]
  up: [0, 0, 1]
  fps: 20

physics:
  timestep_s: 0.002
  integrator: implicitfast
  cone: elliptic
  impratio: 10
  solver: Newton
  iterations: 50
  sleep: true             # settled objects leave the pipeline until touched (MuJoCo sleeping islands)
  contact_friction: [1.0, 0.05, 0.001]
  contact_solref: [0.01, 1]
  contact_solimp: [0.95, 0.99, 0.001]

motion:
  velocity_scale: 0.5
  acceleration_scale: 0.5
  jerk_scale: 0.5
  settle_s: 0.3
  ik_position_tol_m: 0.0001
  ik_rotation_tol_deg: 0.1
  ik_seeds: 8
