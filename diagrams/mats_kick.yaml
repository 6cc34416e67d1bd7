# Section 5.4: balancing on compliant support (three layers of gym mats, modelled as a
# compliant floor) and a kick from the left at the pelvis.
description: "on gym mats (compliant floor), kicked from the left at the pelvis (paper 5.4, Fig. 11)"
duration: 5.0
scene:
  ground: mats
controller:
  type: balancer
disturbances:
  pushes:
    - {body: pelvis, start_time: 1.0, duration: 0.1, force_W: [0.0, -150.0, 0.0]}
