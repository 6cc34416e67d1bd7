# Section 5.1, redundancy in the wrench distribution: the feet and the local z force of
# the right hand (on a fixed vertical bar to the robot's right, arm stretched sideways)
# balance; the left hand is in the impedance task. The CoM moves in 3 s (minimum jerk) to
# y = -0.17 m in the world frame W (midway between the feet, as in the paper), beyond
# the right foot's outer edge at y = -0.158 m, and holds. With the right arm stretched
# to the bar the initial CoM is already at y = -0.0296 m, so the offset is -0.1404 m.
#
# The planner's desired distribution F^d_bal (27) is the one it gives every scenario: the
# weight split evenly over the fully balancing end effectors (the feet), 0 for the hand
# (it balances in one DoF only). How much the bar carries, the feet's split and the CoPs
# are the QP's own choice under Table 1's weights (docs/results.md).
# The variant with the static equilibrium as F^d (the bar carrying the CoM's whole
# moment, m g 0.17 m / 1.421 m = 89.7 N, the feet taking its reaction in friction):
#   toro-balance run redundancy_right \
#     --set 'planner.end_effectors[r_hand].wrenches=[{time: 1, F_W: [0, 0, 0, 0, 0, 0]}, {time: 4, F_W: [0, 89.7, 0, 0, 0, 0]}]' \
#     --set 'planner.end_effectors[r_foot].wrenches=[{time: 1, F_W: [0, 0, 0, 0, 0, 0]}, {time: 4, F_W: [0, -44.85, 0, 0, 0, 0]}]' \
#     --set 'planner.end_effectors[l_foot].wrenches=[{time: 1, F_W: [0, 0, 0, 0, 0, 0]}, {time: 4, F_W: [0, -44.85, 0, 0, 0, 0]}]'
description: "CoM 0.17 m right, beyond the right foot; feet and the hand on the bar share the moment (paper 5.1, Fig. 8b)"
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
planner:
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 4.0, offset_W: [0.0, -0.1404, 0.0]}
  end_effectors:
    - name: r_hand
      assignment:
        - {time: 0.2, balance: [0, 0, 1, 0, 0, 0], duration: 0.5}
    - name: l_hand
      # The free hand (impedance task) moves with the body: a hand held at its initial
      # world position would be pulled 0.14 m out of reach and its impedance force,
      # which no contact can supply, would bias the CoM balance (25).
      waypoints:
        - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
        - {time: 4.0, offset_W: [0.0, -0.1404, 0.0]}
