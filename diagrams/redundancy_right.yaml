# Section 5.1, redundancy in the wrench distribution: the feet and the local z force of
# the right hand (on a fixed vertical bar to the robot's right, arm stretched sideways)
# balance; the left hand is in the impedance task. The CoM moves -0.17 m along y in 3 s
# (minimum jerk) and holds.
description: "CoM 0.17 m right, beyond the right foot; the hand on the bar carries the moment (paper 5.1, Fig. 8b)"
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
    r_shoulder_2: 1.465
    r_elbow: 0.9  # room to fold 0.17 m toward the bar (wrist stays off its limit)
    r_forearm_roll: 1.5
    r_wrist: 0.9
controller:
  type: balancer
  balancer:
    D_c: [270.0, 270.0, 380.0]  # see stand.yaml
planner:
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 4.0, offset_W: [0.0, -0.17, 0.0]}
  end_effectors:
    - name: r_hand
      assignment:
        - {time: 0.2, balance: [0, 0, 1, 0, 0, 0], duration: 0.5}
