# TORO standing on flat ground: the balancer's regulation case.
description: "TORO stands on flat ground, balancer on, no disturbance"
duration: 10.0
controller:
  type: balancer
  balancer:
    # Q_c (29): Table 1 weighs all six CoM wrench rows 1e6. Here the moment rows weigh
    # 1e7, so when a push saturates the feet's CoP (32) the QP gives up CoM force before
    # CoM moment: the robot recovers on its ankles (the inverted pendulum's CoP) instead
    # of rolling its upper body, which lifts the unloaded foot. No difference while the
    # QP is feasible (every demo scenario's summary is unchanged). Push sweep, 8
    # directions x 6 bisection steps: ratio_min 0.82, and no fall in a scan of 0.5-0.8 of
    # the bound; with Table 1's weights ratio_min is 0.84 by bisection, but a 0.8 push
    # at 90 deg falls (survival is not monotonic in the impulse). docs/robustness.md, "Pushes".
    Q_c: [1.0e+6, 1.0e+6, 1.0e+6, 1.0e+7, 1.0e+7, 1.0e+7]
