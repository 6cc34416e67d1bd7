# TORO standing still on flat ground (the balancer's regulation case).
description: "TORO stands on flat ground, balancer on, no disturbance"
duration: 10.0
controller:
  type: balancer
