# TORO leans onto its right foot, and a kick from the side lifts its lightly loaded left
# foot past the contact supervision's loss distance: the balancer declares it lost, holds
# the CoM over the right foot, presses the returning foot onto the floor, and re-acquires
# it once its ankle F/T reads its load; then the CoM goes back to the middle.
# docs/results.md, "Making and breaking contacts".
description: "Lean on the right foot, the left foot kicked up and re-acquired, back to both feet"
duration: 12.0
controller:
  type: balancer
planner:
  desired_wrenches: static  # the lever rule: F^d follows the CoM onto the right foot
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 3.0, offset_W: [0.0, -0.09, 0.0]}
    - {time: 8.0, offset_W: [0.0, -0.09, 0.0]}
    - {time: 10.0, offset_W: [0.0, 0.0, 0.0]}
disturbances:
  pushes:
    # Up and outward at the left foot for 0.1 s (10 N s up, 5 N s to the left): it lifts
    # the foot 4.7 cm, past the contact supervision's loss distance (2 cm).
    - {body: l_foot, start_time: 4.0, duration: 0.1, force_W: [0.0, 50.0, 100.0]}
