# Section 5.2: balancing while lifting a 12.2 kg box (16 % of the robot's mass) from a
# table. Both hands are in the impedance task (20); their desired positions rise 0.10 m
# while their desired vertical wrenches F^d ramp from 0 to -62 N (the box's weight).
# The hands hold the box through weld constraints (scenes.py).
description: "lift a 12.2 kg box 0.10 m with both hands in the impedance task (paper 5.2, Fig. 9)"
duration: 7.0
scene:
  box: {enabled: true}
controller:
  type: balancer
  balancer:
    D_c: [270.0, 270.0, 380.0]  # see stand.yaml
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
