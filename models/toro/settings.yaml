# TORO's controller, estimator and sensor settings: what a scenario starts from before its
# own keys (the scenario's `robot.settings`, this file by default). Any robot's settings
# file has this form; the generic defaults (toro_balance/config.py) carry no robot's
# names. Gains not named here are Table 1's defaults (feet column for end effectors);
# the hands list their Table 1 column in full.
controller:
  balancer:
    base_body: pelvis
    # Table 1 has D_c = diag(169, 102, 0) N s/m: TORO's joint friction adds the rest of
    # its damping (paper, section 5: "no need for damping along the vertical axis ...
    # joint friction"). The simulated robot has no joint friction, so the CoM damping
    # is raised to a damping ratio of ~0.4 with m = 76.4 kg:
    # horizontal 2 * 0.4 * sqrt(1500 * 76.4) = 270, vertical 2 * 0.4 * sqrt(3000 * 76.4) = 380 N s/m.
    D_c: [270.0, 270.0, 380.0]
    # TORO's neck is held by the plant's position servos; the balancer leaves it at zero torque.
    servo_joints: [neck_yaw, neck_pitch]
    end_effectors:
      - {name: r_foot, frame: r_sole}
      - {name: l_foot, frame: l_sole}
      - name: r_hand
        frame: r_hand_contact
        K: [600.0, 600.0, 600.0]
        D: [10.0, 10.0, 10.0]
        L: [10.0, 10.0, 10.0]
        B: [0.1, 0.1, 0.1]
        Q_bal: [0.025, 0.025, 0.025, 1.0, 1.0, 1.0]
        f_min: 20.0
        cop_x: [-0.03, 0.03]
        cop_y: [-0.03, 0.03]
        balance: [0, 0, 0, 0, 0, 0]
        free: true
      - name: l_hand
        frame: l_hand_contact
        K: [600.0, 600.0, 600.0]
        D: [10.0, 10.0, 10.0]
        L: [10.0, 10.0, 10.0]
        B: [0.1, 0.1, 0.1]
        Q_bal: [0.025, 0.025, 0.025, 1.0, 1.0, 1.0]
        f_min: 20.0
        cop_x: [-0.03, 0.03]
        cop_y: [-0.03, 0.03]
        balance: [0, 0, 0, 0, 0, 0]
        free: true
# The nominal standing posture (section 5): knees bent, arms slightly out; others 0.
posture:
  joints:
    r_hip_pitch: -0.3
    l_hip_pitch: -0.3
    r_knee: 0.6
    l_knee: 0.6
    r_ankle_pitch: -0.3
    l_ankle_pitch: -0.3
    r_shoulder_2: 0.15
    l_shoulder_2: 0.15
    r_elbow: 0.4
    l_elbow: 0.4
