# Section 5.2: balancing while lifting a 12.2 kg box (16 % of the robot's mass) from a
# table. Both hands are in the impedance task (20); their desired positions rise 0.10 m
# while their desired vertical wrenches F^d ramp from 0 to -62 N (the box's weight).
# The hands hold the box through weld constraints (scenes.py).
description: "lift a 12.2 kg box 0.10 m with both hands in the impedance task (paper 5.2, Fig. 9)"
duration: 7.0
scene:
  box: {enabled: true}
# The nominal posture's hanging arms (elbow 0.4 rad, forearm roll 0) put each 6-joint
# arm next to a singularity of its 6-D hand Jacobian: the one-axis wrist cannot pitch the
# hand, so raising it at a fixed orientation takes ~1900 rad/s of joint speed per m/s
# (smallest singular value 5e-4). The hands' commanded vertical force then hardly
# reaches the joints and the CoM drifts 14 mm during the lift. Holding the box with the
# forearms forward (elbow 1.0 rad) and rolled a quarter turn (the wrist becomes a pitch
# axis) brings that to ~11 rad/s per m/s (singular value 0.08).
posture:
  joints:
    r_hip_pitch: -0.3
    l_hip_pitch: -0.3
    r_knee: 0.6
    l_knee: 0.6
    r_ankle_pitch: -0.3
    l_ankle_pitch: -0.3
    r_shoulder_2: 0.15
    l_shoulder_2: 0.15
    r_elbow: 1.0
    l_elbow: 1.0
    r_forearm_roll: 1.57
    l_forearm_roll: 1.57
    # ... and the wrists, now pitch axes, turn the pads' normal back up (local z within
    # 9 deg of vertical), so the hands' local z force is the box's weight (F^d: -62 N each).
    r_wrist: 1.0
    l_wrist: 1.0
controller:
  type: balancer
planner:
  end_effectors:
    - name: r_hand
      waypoints:
        - {time: 1.5, offset_W: [0.0, 0.0, 0.0]}
        - {time: 4.5, offset_W: [0.0, 0.0, 0.10]}
      wrenches:
        - {time: 1.0, F_W: [0, 0, 0, 0, 0, 0]}
        - {time: 2.5, F_W: [0, 0, -62.0, 0, 0, 0]}
    - name: l_hand
      waypoints:
        - {time: 1.5, offset_W: [0.0, 0.0, 0.0]}
        - {time: 4.5, offset_W: [0.0, 0.0, 0.10]}
      wrenches:
        - {time: 1.0, F_W: [0, 0, 0, 0, 0, 0]}
        - {time: 2.5, F_W: [0, 0, -62.0, 0, 0, 0]}
