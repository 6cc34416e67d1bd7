# Robustness (issue: "one foot on a 2 cm step"): the left sole stands on a 2 cm block,
# the left leg bent further to reach it, both soles flat. The controller's contact
# frames are the soles wherever they are (the estimator captures their world poses at
# start), so nothing in it assumes one ground plane. The CoM moves 0.06 m over the
# stepped foot, holds, and comes back.
description: "left foot on a 2 cm step; the CoM shifts 0.06 m over it and back"
duration: 8.0
scene:
  step: {enabled: true, foot: l_sole, height: 0.02}
controller:
  type: balancer
planner:
  com_waypoints:
    - {time: 1.0, offset_W: [0.0, 0.0, 0.0]}
    - {time: 3.0, offset_W: [0.0, 0.06, 0.0]}
    - {time: 5.0, offset_W: [0.0, 0.06, 0.0]}
    - {time: 7.0, offset_W: [0.0, 0.0, 0.0]}
