"""Sensors and the BaseStateEstimator (section 4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import run_scenario
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from toro_balance.analysis import estimator_errors
from toro_balance.config import EstimatorConfig, scenario_from_data
from toro_balance.core.estimation import estimate_base
from toro_balance.core.rotation import axis_angle_to_matrix
from toro_balance.diagram import add_toro
from toro_balance.systems.estimator import BaseStateEstimator

# TORO's end-effector frames, from its settings file (models/toro/settings.yaml).
FRAMES = [e.frame for e in scenario_from_data({}).controller.balancer.end_effectors]


def _toro() -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    return plant


def _feet_still_state(plant: MultibodyPlant, rng) -> tuple:
    """A context at a random base pose and joint angles, with velocities that keep both
    feet still (the null space of the feet's Jacobians); (context, v)."""
    ctx = plant.CreateDefaultContext()
    q = plant.GetDefaultPositions()
    quat = rng.normal(size=4)
    q[0:4] = quat / np.linalg.norm(quat) * np.sign(quat[0])
    q[4:7] = rng.normal(size=3)
    q[7:] += rng.uniform(-0.2, 0.2, size=q.size - 7)
    plant.SetPositions(ctx, q)
    W = plant.world_frame()
    Jf = np.vstack(
        [
            plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, plant.GetFrameByName(f), np.zeros(3), W, W
            )
            for f in ("r_sole", "l_sole")
        ]
    )
    _, _, Vt = np.linalg.svd(Jf)
    v = Vt[Jf.shape[0] :].T @ rng.normal(size=plant.num_velocities() - Jf.shape[0])
    plant.SetVelocities(ctx, v)
    return ctx, v


def test_perfect_sensors_give_the_true_state(rng):
    """Feet fixed where they were captured, exact IMU and encoders: the estimate equals
    the true full state (1e-9)."""
    plant = _toro()
    ctx, v = _feet_still_state(plant, rng)
    X_WE = [plant.GetFrameByName(f).CalcPoseInWorld(ctx) for f in FRAMES]
    est = BaseStateEstimator(plant, EstimatorConfig(), FRAMES, X_WE, "pelvis", "imu")
    ectx = est.CreateDefaultContext()
    model = est._model
    x = plant.GetPositionsAndVelocities(ctx)
    joint_state = np.concatenate((x[model.joint_q], x[model.nq + model.joint_v]))
    X_WI = plant.GetFrameByName("imu").CalcPoseInWorld(ctx)
    w_I = (
        X_WI.rotation().matrix().T
        @ plant.GetFrameByName("imu").CalcSpatialVelocityInWorld(ctx).rotational()
    )
    est.GetInputPort("joint_state").FixValue(ectx, joint_state)
    est.GetInputPort("imu").FixValue(
        ectx, np.concatenate((X_WI.rotation().ToQuaternion().wxyz(), w_I))
    )
    est.GetInputPort("contact_weights").FixValue(ectx, [0.5, 0.5, 0.0, 0.0])
    for alpha_imu in (1.0, 0.0, 0.5):
        est._cfg.alpha_imu = alpha_imu
        out = est.GetOutputPort("estimated_state").Eval(ectx)
        x_true = x.copy()
        if x_true[0] < 0:
            x_true[0:4] *= -1
        np.testing.assert_allclose(out, x_true, atol=1e-9)


def _standing_estimator(shift_left):
    """The estimator on TORO's default posture with exact sensors; the left sole's
    captured pose is moved by ``shift_left`` [m] (as if that foot had slid since)."""
    plant = _toro()
    ctx = plant.CreateDefaultContext()
    X_WE = [plant.GetFrameByName(f).CalcPoseInWorld(ctx) for f in FRAMES]
    il = FRAMES.index("l_sole")
    X_WE[il].set_translation(X_WE[il].translation() + shift_left)
    est = BaseStateEstimator(plant, EstimatorConfig(), FRAMES, X_WE, "pelvis", "imu")
    ectx = est.CreateDefaultContext()
    model = est._model
    x = plant.GetPositionsAndVelocities(ctx)
    est.GetInputPort("joint_state").FixValue(
        ectx, np.concatenate((x[model.joint_q], x[model.nq + model.joint_v]))
    )
    X_WI = plant.GetFrameByName("imu").CalcPoseInWorld(ctx)
    est.GetInputPort("imu").FixValue(
        ectx, np.concatenate((X_WI.rotation().ToQuaternion().wxyz(), np.zeros(3)))
    )
    est.GetInputPort("contact_weights").FixValue(ectx, [1.0, 1.0, 0.0, 0.0])
    p_true = x[4:7]
    return est, ectx, p_true


def test_lost_and_unloaded_contacts_leave_the_estimate():
    """Section 4.2: "if one end effector is not in contact with the environment, then
    the corresponding weight must be set to alpha_i = 0". The left foot's captured pose
    is 3 cm off (it moved). Both feet weighted: the base estimate is off by half of
    that. Declared lost by the balancer (``contact_lost``), or measured unloaded
    (``contact_loads`` below load_range[0] = 10 N): exact. At 35 N its weight is
    (35 - 10) / (60 - 10) = 0.5: one third of the error. Every load below 10 N (at the
    start, in flight): the unscaled weights, rather than none."""
    shift = np.array([0.0, 0.03, 0.0])

    def base_error(**inputs):
        est, ectx, p_true = _standing_estimator(shift)
        for name, value in inputs.items():
            est.GetInputPort(name).FixValue(ectx, value)
        out = est.GetOutputPort("estimated_state").Eval(ectx)
        return out[4:7] - p_true

    nan = float("nan")
    np.testing.assert_allclose(base_error(), shift / 2, atol=1e-9)
    np.testing.assert_allclose(base_error(contact_lost=[0, 1, 0, 0]), 0.0, atol=1e-9)
    np.testing.assert_allclose(base_error(contact_loads=[375, 5, nan, nan]), 0.0, atol=1e-9)
    np.testing.assert_allclose(base_error(contact_loads=[375, 35, nan, nan]), shift / 3, atol=1e-9)
    np.testing.assert_allclose(base_error(contact_loads=[375, 375, nan, nan]), shift / 2, atol=1e-9)
    np.testing.assert_allclose(base_error(contact_loads=[2, 5, nan, nan]), shift / 2, atol=1e-9)


def test_alpha_imu_selects_the_tilt_source():
    """alpha_IMU = 1 takes the horizontal rotation (tilt) from the IMU only, 0 from the
    kinematics only; the vertical rotation (yaw) always comes from the kinematics."""
    R_true = axis_angle_to_matrix(np.array([0.05, -0.03, 0.4]))
    p_BE = [np.array([0.0, -0.1, -1.1]), np.array([0.0, 0.1, -1.1])]
    R_BE = [np.eye(3), np.eye(3)]
    R_WE = [R_true @ R for R in R_BE]
    p_WE = [R_true @ p for p in p_BE]
    zero = [np.zeros(3), np.zeros(3)]
    tilt = axis_angle_to_matrix(np.array([0.02, 0.01, 0.0]))
    R_imu = axis_angle_to_matrix(np.array([0, 0, 1.0])) @ tilt @ R_true  # other yaw and tilt
    kin = estimate_base(
        np.array([1.0, 1.0]), 0.0, R_WE, p_WE, R_BE, p_BE, zero, zero, R_imu, np.zeros(3)
    )
    np.testing.assert_allclose(kin.R_WB, R_true, atol=1e-12)
    imu = estimate_base(
        np.array([1.0, 1.0]), 1.0, R_WE, p_WE, R_BE, p_BE, zero, zero, R_imu, np.zeros(3)
    )
    assert np.allclose(imu.R_WB[2, :], R_imu[2, :], atol=1e-12)  # tilt of the IMU ...
    yaw = lambda R: math.atan2(R[1, 0], R[0, 0])  # noqa: E731
    assert abs(yaw(imu.R_WB) - yaw(R_true)) < 0.05  # ... yaw (nearly) of the kinematics
    assert abs(yaw(R_imu) - yaw(R_true)) > 0.9


@pytest.mark.slow
def test_yaw_drift_of_the_imu_does_not_drift_the_estimate():
    result, s = run_scenario(
        "stand", "sensors.imu.yaw_drift_rate=0.017453", duration=5.0
    )  # 1 deg/s
    assert not s["fell"]
    t, pos, rot = estimator_errors(result)
    # After 5 s the IMU's yaw is off by 5 deg; the estimate stays within the paper's
    # 0.25 deg (its yaw comes from the feet).
    assert rot.max() < 0.25
    assert pos.max() < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("scenario, duration", [("stand", 6.0), ("tracking", 8.0)])
def test_closed_loop_with_nominal_noise(scenario, duration):
    """Paper section 5: estimation errors below 0.01 m and 0.25 deg against the tracker."""
    result, s = run_scenario(scenario, duration=duration)
    assert not s["fell"]
    assert s["estimator_position_error_max_m"] < 0.01
    assert s["estimator_orientation_error_max_deg"] < 0.25


def test_contact_loads_pick_each_sensors_normal_force():
    """ContactLoads: f_z (row 2) of the mapped sensor per end effector, NaN where there
    is none; in the stand diagram both feet read about half the weight (375 N)."""
    from pydrake.systems.analysis import Simulator

    from toro_balance.config import load_scenario
    from toro_balance.diagram import build_diagram
    from toro_balance.resources import scenario_path
    from toro_balance.systems.sensors import ContactLoads

    sys_ = ContactLoads(4, {0: 1, 1: 0}, 2)
    ctx = sys_.CreateDefaultContext()
    sys_.GetInputPort("wrenches").FixValue(ctx, np.arange(12.0))
    out = sys_.GetOutputPort("contact_loads").Eval(ctx)
    np.testing.assert_array_equal(out[:2], [8.0, 2.0])
    assert np.isnan(out[2:]).all()
    st = build_diagram(load_scenario(scenario_path("stand"), ["duration=0.3"]))
    sim = Simulator(st.diagram)
    sim.AdvanceTo(0.3)
    loads_sys = st.diagram.GetSubsystemByName("contact_loads")
    loads = loads_sys.GetOutputPort("contact_loads").Eval(
        loads_sys.GetMyContextFromRoot(sim.get_context())
    )
    # 76.4 kg on two feet, less the 0.3 kg sole plate below each sensor: the sum within
    # 2 % (0.3 s in, the contact still settles by ~1 %); the split even within 10 %
    # (the nominal CoM is not exactly midway).
    weight = (76.4 - 0.6) * 9.81
    assert loads[:2].sum() == pytest.approx(weight, rel=0.02)
    assert np.all(np.abs(loads[:2] / loads[:2].sum() - 0.5) < 0.05)
    assert np.isnan(loads[2:]).all()


def test_imu_reads_the_floating_base_state_like_the_kinematics(rng):
    """TORO's IMU frame is on the floating pelvis, so Imu reads its orientation and
    angular velocity off the state; without noise this equals the frame's kinematics
    (the general path, used for a frame on any other body) to 1e-12, also for an
    unnormalized quaternion in the state."""
    from toro_balance.config import ImuConfig
    from toro_balance.systems.sensors import Imu

    plant = _toro()
    cfg = ImuConfig(orientation_noise_deg=0.0, gyro_noise=0.0, gyro_bias_walk=0.0)
    imu = Imu(plant, "imu", cfg, 0, 0.001)
    assert imu._from_state
    ctx = imu.CreateDefaultContext()
    x = np.concatenate((plant.GetDefaultPositions(), rng.normal(size=plant.num_velocities())))
    quat = rng.normal(size=4)
    x[0:4] = 1.3 * quat / np.linalg.norm(quat)
    x[7 : plant.num_positions()] += rng.uniform(-0.3, 0.3, size=plant.num_positions() - 7)
    imu.GetInputPort("plant_state").FixValue(ctx, x)
    fast = imu.GetOutputPort("imu").Eval(ctx).copy()
    imu._from_state = False
    ctx2 = imu.CreateDefaultContext()
    imu.GetInputPort("plant_state").FixValue(ctx2, x)
    slow = imu.GetOutputPort("imu").Eval(ctx2)
    assert np.abs(fast[4:] - slow[4:]).max() < 1e-12
    assert min(np.abs(fast[:4] - slow[:4]).max(), np.abs(fast[:4] + slow[:4]).max()) < 1e-12


def test_imu_noise_and_bias_walk_equal_the_reference_formulas(rng):
    """The IMU's float quaternion arithmetic equals the rotation-matrix formulas of its
    model (R_meas = R_yaw(rate t) R_WI Rot(noise), w_I = R_WI^T w_W + noise + bias) to
    1e-12, and its bias walk, a pure function of time, equals the sum a stateful walk
    accumulates one sample at a time (one step per sample at t_0 .. t_{k-1}), whatever
    the order in which times are evaluated."""
    from toro_balance.config import ImuConfig
    from toro_balance.core.rotation import matrix_to_quat, quat_to_matrix
    from toro_balance.systems.sensors import _BIAS, _IMU, Imu, _normal

    plant = _toro()
    cfg = ImuConfig(orientation_noise_deg=2.0, gyro_noise=0.01, gyro_bias_walk=0.05)
    cfg.yaw_drift_rate = 0.03
    dt, seed = 0.001, 11
    imu = Imu(plant, "imu", cfg, seed, dt)
    ctx = imu.CreateDefaultContext()
    x = np.concatenate((plant.GetDefaultPositions(), rng.normal(size=plant.num_velocities())))
    quat = rng.normal(size=4)
    x[0:4] = quat / np.linalg.norm(quat)
    imu.GetInputPort("plant_state").FixValue(ctx, x)
    R_WI = quat_to_matrix(x[0:4])  # TORO's IMU frame is aligned with the pelvis
    w_W = x[plant.num_positions() : plant.num_positions() + 3]
    walk = cfg.gyro_bias_walk * math.sqrt(dt)
    bias, sums = np.zeros(3), {}
    for k in range(1300):  # across two of the generator's blocks (512 samples each)
        sums[k] = bias.copy()
        bias = bias + walk * _normal(seed, _BIAS, k, 3)
    for k in (1200, 3, 0, 511, 512, 1299, 700):  # out of order, and back in time
        t = k * dt
        ctx.SetTime(t)
        y = imu.GetOutputPort("imu").Eval(ctx)
        n = _normal(seed, _IMU, k, 6)
        R_yaw = axis_angle_to_matrix(np.array([0.0, 0.0, cfg.yaw_drift_rate * t]))
        noise = axis_angle_to_matrix(math.radians(cfg.orientation_noise_deg) * n[0:3])
        q_ref = matrix_to_quat(R_yaw @ R_WI @ noise)
        w_ref = R_WI.T @ w_W + cfg.gyro_noise * n[3:6] + sums[k]
        assert y[0] >= 0.0
        assert np.abs(y[0:4] - q_ref).max() < 1e-12, k
        assert np.abs(y[4:7] - w_ref).max() < 1e-12, k
    # Between samples the walk holds the step taken at the last sample.
    ctx.SetTime(700.4 * dt)
    n = _normal(seed, _IMU, 700, 6)
    w_ref = R_WI.T @ w_W + cfg.gyro_noise * n[3:6] + sums[701]
    assert np.abs(imu.GetOutputPort("imu").Eval(ctx)[4:7] - w_ref).max() < 1e-12


def test_estimate_is_invariant_to_the_imus_yaw_drift(rng):
    """Section 4.2: the IMU's drift about the world's vertical must not reach the
    estimate. The same inputs with the IMU's orientation turned by a yaw about the
    world's vertical (0, 45, 90, 180 deg) give the same estimated state."""
    from toro_balance.core.estimation import estimated_state
    from toro_balance.core.rotation import matrix_to_quat

    k = 2
    R_WE = np.array([axis_angle_to_matrix(rng.normal(size=3) * 0.05) for _ in range(k)])
    p_WE = rng.normal(size=(k, 3)) * 0.1
    X_BE = np.zeros((k, 3, 4))
    for i in range(k):
        X_BE[i, :, 0:3] = axis_angle_to_matrix(rng.normal(size=3) * 0.3)
        X_BE[i, :, 3] = rng.normal(size=3) * 0.5
    V_BE = rng.normal(size=(k, 6)) * 0.1
    R_BI = axis_angle_to_matrix(np.array([0.1, -0.2, 0.3]))
    R_WI = axis_angle_to_matrix(np.array([0.05, 0.08, 0.7]))  # tilted and turned
    w_I = np.array([0.3, -0.2, 0.1])
    x = np.zeros(7 + 6)
    x[0] = 1.0

    def estimate(yaw):
        turn = axis_angle_to_matrix(np.array([0.0, 0.0, yaw]))
        imu = np.concatenate((matrix_to_quat(turn @ R_WI), w_I))
        return estimated_state(
            x, 0, 7, np.array([1.0, 1.0]), 1.0, R_WE, p_WE, X_BE, V_BE, imu, R_BI, np.zeros(3)
        )

    ref = estimate(0.0)
    for deg in (45.0, 90.0, 180.0):
        out = estimate(np.radians(deg))
        q0, q1 = ref[0:4], out[0:4]
        assert min(np.abs(q0 - q1).max(), np.abs(q0 + q1).max()) < 1e-12, deg
        np.testing.assert_allclose(out[4:], ref[4:], atol=1e-12, err_msg=f"{deg} deg")


def _rate_error(result, since: float) -> np.ndarray:
    """Mean of (estimated - true) base angular velocity [rad/s] after ``since``."""
    te, xe = result.logs["estimated_state"]
    ts, xs = result.logs["state"]
    n = min(len(te), len(ts))
    plant = result.station.robot_plant
    vs = plant.num_positions() + plant.GetBodyByName("pelvis").floating_velocities_start_in_v()
    keep = te[:n] > since
    return (xe[:n, vs : vs + 3] - xs[:n, vs : vs + 3])[keep].mean(axis=0)


@pytest.mark.slow
def test_a_constant_gyro_bias_is_estimated_and_removed():
    """A constant gyro bias of (0.01, -0.01, 0.005) rad/s. With Table 2 as written
    (alpha_IMU = 1, no bias estimate) the base's angular velocity estimate carries it
    whole; the bias filter (estimator.gyro_bias_time_constant, 5 s) removes it against
    the feet's kinematic rate: after 3 time constants e^-3 = 5 % of it is left."""
    bias = "sensors.imu.gyro_bias=[0.01, -0.01, 0.005]"
    raw, s_raw = run_scenario("stand", bias, "estimator.gyro_bias_time_constant=0", duration=4.0)
    err = _rate_error(raw, 2.0)
    np.testing.assert_allclose(err, [0.01, -0.01, 0.005], atol=0.002)  # the bias, whole
    filtered, s = run_scenario("stand", bias, duration=15.0)
    assert np.abs(_rate_error(filtered, 13.0)).max() < 0.0015
    assert not s["fell"] and s["com_error_final_m"] < 0.001


def test_a_shared_model_must_be_the_estimators_robot():
    """BaseStateEstimator(model=...) takes the balancer's RobotModel (one kinematics pass
    for both); a model of other frames or another base is refused naming what it has."""
    from toro_balance.robot import RobotModel

    plant = _toro()
    ctx = plant.CreateDefaultContext()
    X_WE = [plant.GetFrameByName(f).CalcPoseInWorld(ctx) for f in FRAMES]
    shared = RobotModel(plant, FRAMES, "pelvis")
    est = BaseStateEstimator(plant, EstimatorConfig(), FRAMES, X_WE, "pelvis", "imu", model=shared)
    assert est._model is shared
    other = RobotModel(plant, FRAMES[:2], "pelvis")
    with pytest.raises(ValueError, match="model: a RobotModel of another plant"):
        BaseStateEstimator(plant, EstimatorConfig(), FRAMES, X_WE, "pelvis", "imu", model=other)


def test_an_imu_behind_joints_gives_the_true_state(rng):
    """The IMU on TORO's torso, behind the waist joint: its orientation and angular
    velocity relative to the base come from the joint kinematics each tick, so with
    perfect sensors (feet where they were captured) the estimate is the true full state,
    as with the IMU on the pelvis (1e-9), at random waist angles and rates. The control:
    with the torso's orientation taken once from the default posture (as for an IMU on
    the base), the same state is misestimated by the waist's rotation."""
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.tree import FixedOffsetFrame

    from toro_balance.core.estimation import estimated_state as est_fn

    plant = MultibodyPlant(0.0)
    add_toro(plant)
    torso = plant.GetBodyByName("torso")
    X_TI = RigidTransform(RotationMatrix.MakeXRotation(0.3), [0.05, 0.0, 0.2])
    plant.AddFrame(FixedOffsetFrame("imu_on_torso", torso.body_frame(), X_TI))
    plant.Finalize()
    ctx, v = _feet_still_state(plant, rng)
    waist = plant.GetJointByName("waist_yaw")
    assert abs(v[waist.velocity_start()]) > 1e-3  # (the torso turns on the pelvis)
    X_WE = [plant.GetFrameByName(f).CalcPoseInWorld(ctx) for f in FRAMES]
    est = BaseStateEstimator(plant, EstimatorConfig(), FRAMES, X_WE, "pelvis", "imu_on_torso")
    assert est._imu_tracked is not None
    ectx = est.CreateDefaultContext()
    model = est._model
    x = plant.GetPositionsAndVelocities(ctx)
    est.GetInputPort("joint_state").FixValue(
        ectx, np.concatenate((x[model.joint_q], x[model.nq + model.joint_v]))
    )
    imu_frame = plant.GetFrameByName("imu_on_torso")
    X_WI = imu_frame.CalcPoseInWorld(ctx)
    w_WI = imu_frame.CalcSpatialVelocityInWorld(ctx).rotational()
    imu = np.concatenate((X_WI.rotation().ToQuaternion().wxyz(), X_WI.rotation().matrix().T @ w_WI))
    est.GetInputPort("imu").FixValue(ectx, imu)
    est.GetInputPort("contact_weights").FixValue(ectx, [0.5, 0.5, 0.0, 0.0])
    xe = est.GetOutputPort("estimated_state").Eval(ectx)
    q_err = min(np.abs(xe[0:4] - x[0:4]).max(), np.abs(xe[0:4] + x[0:4]).max())
    assert q_err < 1e-9 and np.abs(xe[4:] - x[4:]).max() < 1e-9
    # The control: the IMU's mounting fixed at its default posture.
    x_rel, X_BE, V_BE, _, _ = est._relative_entry.Eval(ectx)
    R_WE = np.array([X.rotation().matrix() for X in X_WE])
    p_WE = np.array([X.translation() for X in X_WE])
    wrong = est_fn(
        x_rel, 0, plant.num_positions(), np.array([0.5, 0.5, 0.0, 0.0]), 1.0, R_WE, p_WE,
        X_BE, V_BE, imu, est._R_BI, np.zeros(3),
    )  # fmt: skip
    assert (
        np.abs(
            wrong[plant.num_positions() : plant.num_positions() + 3]
            - x[plant.num_positions() : plant.num_positions() + 3]
        ).max()
        > 1e-3
    )
