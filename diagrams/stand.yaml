# TORO standing on flat ground: the balancer's regulation case.
description: "TORO stands on flat ground, balancer on, no disturbance"
duration: 10.0
controller:
  type: balancer
  balancer:
    # Table 1 has D_c = diag(169, 102, 0) N s/m: TORO's joint friction adds the rest of
    # its damping (paper, section 5: "no need for damping along the vertical axis ...
    # joint friction"). The simulated robot has no joint friction, so the CoM damping
    # is raised to a damping ratio of ~0.4 with m = 76.4 kg:
    # horizontal 2 * 0.4 * sqrt(1500 * 76.4) = 270, vertical 2 * 0.4 * sqrt(3000 * 76.4) = 380 N s/m.
    D_c: [270.0, 270.0, 380.0]
