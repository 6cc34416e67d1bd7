# The baseline: a joint-space PD holding the nominal posture (no balancing).
description: "baseline joint-space PD posture controller on flat ground"
duration: 5.0
controller:
  type: joint_pd
