# The right hand starts 5 cm short of the bar (redundancy_right's bar), reaches
# it along its pad's normal, touches down once its load has been read (a simulated
# tactile pad: TORO's hands have no force sensor), then balances in its local z force
# while the CoM shifts 0.10 m toward the bar. docs/results.md, "Making and breaking
# contacts".
description: "The right hand reaches the bar 5 cm away, touches down, and leans on it as the CoM shifts 0.10 m toward it"
duration: 12.0
scene:
  support_bar: {enabled: true, hand: r_hand, gap: 0.05}
sensors:
  tactile: [r_hand]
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
    # The right arm folded so that its pad lies 5 cm short of where redundancy_right's
    # arm puts it, along the pad's normal, with the same orientation (the six arm joints
    # solved for that pose; tests/test_contact_changes.py checks it): the reach ends in
    # redundancy_right's arm (elbow 0.9 rad). Reaching from redundancy_right's arm
    # instead stretches the elbow to 0.49 rad, near the straight arm's singularity,
    # where the torso yaws 14 deg (docs/results.md, "Making and breaking contacts").
    r_shoulder_1: -0.241
    r_shoulder_2: 1.491
    r_shoulder_3: 0.165
    r_elbow: 1.278
    r_forearm_roll: 1.548
    r_wrist: 1.141
controller:
  type: balancer
planner:
  com_waypoints:
    - {time: 5.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 8.0, offset_W: [0.0, -0.10, 0.0]}
  end_effectors:
    - name: r_hand
      # Toward the bar along the pad's normal at 5 cm/s until the pad has read over 15 N
      # for 20 ms, then its local z force balances, blended over 1 s.
      touchdowns:
        - {time: 1.0, speed: 0.05, force: 15.0, hold_time: 0.02, max_distance: 0.1, duration: 1.0, balance: [0, 0, 1, 0, 0, 0]}
    - name: l_hand
      # The free hand moves with the body (as in redundancy_right).
      waypoints:
        - {time: 5.0, offset_W: [0.0, 0.0, 0.0]}
        - {time: 8.0, offset_W: [0.0, -0.10, 0.0]}
