"""Sensors and the BaseStateEstimator (section 4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import run_scenario
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from toro_balance.analysis import estimator_errors
from toro_balance.config import EstimatorConfig
from toro_balance.core.estimation import estimate_base
from toro_balance.core.rotation import axis_angle_to_matrix
from toro_balance.diagram import TORO_END_EFFECTORS, add_toro
from toro_balance.systems.estimator import BaseStateEstimator

FRAMES = list(TORO_END_EFFECTORS.values())


def _toro() -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    return plant


def test_perfect_sensors_give_the_true_state(rng):
    """Feet fixed where they were captured, exact IMU and encoders: the estimate equals
    the true full state (1e-9)."""
    plant = _toro()
    ctx = plant.CreateDefaultContext()
    q = plant.GetDefaultPositions()
    quat = rng.normal(size=4)
    q[0:4] = quat / np.linalg.norm(quat) * np.sign(quat[0])
    q[4:7] = rng.normal(size=3)
    q[7:] += rng.uniform(-0.2, 0.2, size=q.size - 7)
    plant.SetPositions(ctx, q)
    # Velocities that keep both feet still: the null space of the feet's Jacobians.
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
    X_WE = [plant.GetFrameByName(f).CalcPoseInWorld(ctx) for f in FRAMES]
    est = BaseStateEstimator(plant, EstimatorConfig(), FRAMES, X_WE)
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
    assert np.allclose(imu.R_WB[:, 2], R_imu[:, 2], atol=1e-12)  # tilt of the IMU ...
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
