# TORO shifts onto its right foot, lifts the left 5 cm for 3 s and puts it back down:
# a release (the left foot's load moves onto the right through F^d and the blended
# assignment), a minimum-jerk swing, and a touch-down completed by the measured ankle
# load (not at a scheduled time). docs/results.md, "Making and breaking contacts".
description: "Single support: the CoM over the right foot, the left foot lifted 5 cm for 3 s and put back down"
duration: 16.0
controller:
  type: balancer
planner:
  desired_wrenches: static  # the lever rule: F^d follows the CoM onto the stance foot
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 3.0, offset_W: [0.0, -0.111, 0.0]}  # over the right sole's frame
    - {time: 13.0, offset_W: [0.0, -0.111, 0.0]}
    - {time: 15.0, offset_W: [0.0, 0.0, 0.0]}
  end_effectors:
    - name: l_foot
      # Release: from balancing to interaction over 1 s, the CoM already over the right foot.
      assignment:
        - {time: 3.0, balance: [0, 0, 0, 0, 0, 0], duration: 1.0}
      # Swing: up 5 cm, hold 3 s, down to 5 mm above the floor.
      waypoints:
        - {time: 4.0, offset_W: [0.0, 0.0, 0.0]}
        - {time: 5.0, offset_W: [0.0, 0.0, 0.05]}
        - {time: 8.0, offset_W: [0.0, 0.0, 0.05]}
        - {time: 9.0, offset_W: [0.0, 0.0, 0.005]}
      # Touch-down: down at 2 cm/s until the ankle F/T has read over 15 N for 20 ms, then
      # back to balancing over 1 s (the CoM returns once the foot is loaded).
      touchdowns:
        - {time: 9.0, speed: 0.02, force: 15.0, hold_time: 0.02, max_distance: 0.06, duration: 1.0}
