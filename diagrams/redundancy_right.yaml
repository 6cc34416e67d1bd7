# Section 5.1, redundancy in the wrench distribution: the feet and the local z force of
# the right hand (on a fixed vertical bar to the robot's right, arm stretched sideways)
# balance; the left hand is in the impedance task. The CoM moves in 3 s (minimum jerk) to
# y = -0.17 m in the world frame W (midway between the feet, as in the paper), beyond
# the right foot's outer edge at y = -0.158 m, and holds. With the right arm stretched
# to the bar the initial CoM is already at y = -0.0296 m, so the offset is -0.1404 m.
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
    - {time: 4.0, offset_W: [0.0, -0.1404, 0.0]}
  end_effectors:
    - name: r_hand
      assignment:
        - {time: 0.2, balance: [0, 0, 1, 0, 0, 0], duration: 0.5}
      # The planner's desired distribution F^d_bal (27) for the target pose: the static
      # equilibrium in which the bar's push carries the CoM's moment about W's x axis,
      # m g 0.17 m / 1.421 m (the pad's height) = 76.4 * 9.81 * 0.17 / 1.421 = 89.7 N
      # along +y (the bar pushes the hand toward
      # the robot's left), ramped with the CoM shift; the feet keep their even share of
      # m g and take the reaction in friction, -44.9 N each. With F^d_bal = 0 for the hand
      # instead, Table 1's weights (hand 1/40, feet 1e-3) settle at ~72 N and feet
      # ~510 / 240 N (README, "Redundancy").
      wrenches:
        - {time: 1.0, F_W: [0, 0, 0, 0, 0, 0]}
        - {time: 4.0, F_W: [0, 89.7, 0, 0, 0, 0]}
    - name: r_foot
      wrenches:
        - {time: 1.0, F_W: [0, 0, 0, 0, 0, 0]}
        - {time: 4.0, F_W: [0, -44.85, 0, 0, 0, 0]}
    - name: l_foot
      wrenches:
        - {time: 1.0, F_W: [0, 0, 0, 0, 0, 0]}
        - {time: 4.0, F_W: [0, -44.85, 0, 0, 0, 0]}
    - name: l_hand
      # The free hand (impedance task) moves with the body: a hand held at its initial
      # world position would be pulled 0.14 m out of reach and its impedance force,
      # which no contact can supply, would bias the CoM balance (25).
      waypoints:
        - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
        - {time: 4.0, offset_W: [0.0, -0.1404, 0.0]}
