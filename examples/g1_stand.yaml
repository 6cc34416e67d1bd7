# A robot described in the scenario: the Unitree G1 from the PyPI package
# example-robot-data (pip install example-robot-data). No settings file: the balancer is
# derived from the plant (toro_balance.gains.derive_balancer_config); keys under
# controller.balancer override the derived values.
#   toro-balance run examples/g1_stand.yaml --summary g1.json
description: "Unitree G1 (example-robot-data) stands, then shifts its CoM 3 cm left"
duration: 5.0
robot:
  model: package://example-robot-data/robots/g1_description/urdf/g1_29dof_rev_1_0.urdf
  base_body: pelvis
  imu_frame: imu_in_pelvis
  contacts:
    # The URDF's four sole spheres per foot (r 5 mm at z -0.03 in the ankle roll link).
    - {name: left_foot, frame: left_sole, body: left_ankle_roll_link, offset: [0, 0, -0.035],
       cop_x: [-0.05, 0.12], cop_y: [-0.025, 0.025]}
    - {name: right_foot, frame: right_sole, body: right_ankle_roll_link, offset: [0, 0, -0.035],
       cop_x: [-0.05, 0.12], cop_y: [-0.025, 0.025]}
posture:
  joints:
    left_hip_pitch_joint: -0.3
    right_hip_pitch_joint: -0.3
    left_knee_joint: 0.6
    right_knee_joint: 0.6
    left_ankle_pitch_joint: -0.3
    right_ankle_pitch_joint: -0.3
    left_elbow_joint: 0.8
    right_elbow_joint: 0.8
planner:
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 3.0, offset_W: [0.0, 0.03, 0.0]}
