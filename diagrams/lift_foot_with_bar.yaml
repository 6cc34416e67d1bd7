# The right hand on the bar (as in redundancy_right), the CoM over the right foot, the
# left foot lifted 5 cm for 3 s and put down 10 cm further forward: a release, a swing
# and a touch-down completed by the measured ankle load. docs/results.md, "Making and
# breaking contacts".
description: "The hand on the bar, the left foot lifted 5 cm for 3 s and put down 10 cm forward"
duration: 16.0
scene:
  support_bar: {enabled: true, hand: r_hand}
posture:
  joints:
    r_hip_pitch: -0.3
    l_hip_pitch: -0.3
    r_knee: 0.6
    l_knee: 0.6
    r_ankle_pitch: -0.3
    l_ankle_pitch: -0.3
    l_shoulder_2: 0.15
    l_elbow: 0.4
    r_shoulder_2: 1.465
    r_elbow: 0.9
    r_forearm_roll: 1.5
    r_wrist: 0.9
controller:
  type: balancer
planner:
  desired_wrenches: static  # the lever rule: F^d follows the CoM onto the stance foot
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 3.0, offset_W: [0.0, -0.111, 0.0]}  # over the right sole's frame
    - {time: 13.0, offset_W: [0.0, -0.111, 0.0]}
    - {time: 15.0, offset_W: [0.05, 0.0, 0.0]}  # midway between the feet, as placed
  end_effectors:
    - name: r_hand
      assignment:
        - {time: 0.2, balance: [0, 0, 1, 0, 0, 0], duration: 0.5}
    - name: l_foot
      assignment:
        - {time: 3.0, balance: [0, 0, 0, 0, 0, 0], duration: 1.0}
      waypoints:
        - {time: 4.0, offset_W: [0.0, 0.0, 0.0]}
        - {time: 5.0, offset_W: [0.0, 0.0, 0.05]}
        - {time: 8.0, offset_W: [0.0, 0.0, 0.05]}
        - {time: 9.0, offset_W: [0.10, 0.0, 0.005]}
      touchdowns:
        - {time: 9.0, speed: 0.02, force: 15.0, hold_time: 0.02, max_distance: 0.06, duration: 1.0}
