# Section 5.3: the CoM follows a sinusoid along y at 1/3 Hz; the amplitude ramps up in
# 5 s, holds 10 s and ramps down in 5 s (minimum-jerk envelope). Feet balance, arms in
# the impedance task. Override planner.com_sine.amplitude (0.06 / 0.08 m) and
# controller.balancer.feedforward (true / false) to reproduce Fig. 10b/c.
description: "CoM sinusoid along y, 1/3 Hz, 0.06 m (paper 5.3, Fig. 10)"
duration: 21.0
controller:
  type: balancer
planner:
  com_sine:
    amplitude: 0.06
    frequency: 0.3333333333333333
    axis: [0.0, 1.0, 0.0]
    start_time: 0.5
    ramp_up: 5.0
    hold: 10.0
    ramp_down: 5.0
