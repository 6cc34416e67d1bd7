# Section 5.1, redundancy in the wrench distribution: the feet and the local z force of
# the right hand (on a fixed vertical bar to the robot's right, arm stretched sideways)
# balance; the left hand is in the impedance task. The CoM moves 0.10 m along y in 3 s
# (minimum jerk) and holds.
#
# The hip reference is held (the paper's); the bar then measures 15.4 N against the 20 N
# commanded, the hip impedance resisting the posture the closed chain needs. The variant
# with the hip reference turned along the shift to that posture (docs/results.md):
#   toro-balance run redundancy_left \
#     --set 'planner.hip_waypoints=[{time: 1.0, rotation_W: [0, 0, 0]}, {time: 4.0, rotation_W: [-0.009, 0.092, 0.0071]}]'
description: "CoM 0.10 m left; feet and the right hand's local z balance (paper 5.1, Fig. 8a)"
duration: 8.0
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
    # right arm stretched sideways to the bar, pad normal horizontal (+y), ~1.42 m high
    r_shoulder_2: 1.4
    r_elbow: 1.35  # bent: room to reach 0.10 m further left
    r_forearm_roll: 1.4
    r_wrist: 1.35
controller:
  type: balancer
planner:
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 4.0, offset_W: [0.0, 0.10, 0.0]}
  end_effectors:
    - name: r_hand
      assignment:
        - {time: 0.2, balance: [0, 0, 1, 0, 0, 0], duration: 0.5}
    - name: l_hand
      # The free hand (impedance task) moves with the body (see redundancy_right.yaml).
      waypoints:
        - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
        - {time: 4.0, offset_W: [0.0, 0.10, 0.0]}
