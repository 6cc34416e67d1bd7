"""robot.py: Drake's orderings and Jacobians mapped to the paper's CoM coordinates
(identities of shared/notes/drake-mapping.md, on random states)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from toro_balance.config import scenario_from_data
from toro_balance.core.spatial import grasp_block
from toro_balance.diagram import add_toro
from toro_balance.robot import RobotModel


@pytest.fixture(scope="module")
def toro():
    plant = MultibodyPlant(0.0)
    add_toro(plant)
    plant.Finalize()
    frames = [e.frame for e in scenario_from_data({}).controller.balancer.end_effectors]
    return plant, RobotModel(plant, frames, "pelvis")


def _random_state(plant, rng):
    x = np.zeros(plant.num_positions() + plant.num_velocities())
    q = rng.normal(size=4)
    x[0:4] = q / np.linalg.norm(q)
    x[4:7] = rng.normal(size=3)
    x[7 : plant.num_positions()] = rng.uniform(-0.6, 0.6, size=plant.num_positions() - 7)
    x[plant.num_positions() :] = rng.normal(size=plant.num_velocities())
    return x


def test_com_jacobian_is_first_block_row_of_Tbar(toro, rng):
    plant, model = toro
    for _ in range(5):
        x = _random_state(plant, rng)
        k = model.update(x)
        Jc = plant.CalcJacobianCenterOfMassTranslationalVelocity(
            model.ctx, JacobianWrtVariable.kV, plant.world_frame(), plant.world_frame()
        )[:, model.perm]
        np.testing.assert_allclose(Jc[:, 0:3], np.eye(3), atol=1e-12)
        # Tbar Tbar^-1 = I with Tbar = [[J_com P^T], [0, I, 0], [0, 0, I]]
        Tbar = np.eye(6 + model.n)
        Tbar[0:3] = Jc
        np.testing.assert_allclose(Tbar @ k.Tbar_inv, np.eye(6 + model.n), atol=1e-12)
        # update() reads J_com off the mass matrix (momentum conjugate to v_WB = m v_com)
        np.testing.assert_allclose(k.J_com[:, model.perm], Jc, atol=1e-12)


def test_end_effector_velocities_in_com_coordinates(toro, rng):
    """(12): v_i = G~_i^T v_c + J_i qdot against Drake's spatial velocities."""
    plant, model = toro
    for _ in range(5):
        x = _random_state(plant, rng)
        k = model.update(x)
        v_c = np.concatenate((k.v_WC, k.w_WB))
        for i, frame in enumerate(model.frames):
            V = frame.CalcSpatialVelocityInWorld(model.ctx)
            expected = np.concatenate((V.translational(), V.rotational()))
            Gi = grasp_block(k.p_WE[i] - k.p_WC)
            np.testing.assert_allclose(
                Gi.T @ v_c + k.J[6 * i : 6 * i + 6] @ k.v_joints, expected, atol=1e-10
            )
            np.testing.assert_allclose(k.G[:, 6 * i : 6 * i + 6], Gi)


def test_inertia_in_com_coordinates_has_the_block_structure_of_11(toro, rng):
    plant, model = toro
    for _ in range(5):
        x = _random_state(plant, rng)
        M = model.mass_matrix_com_coordinates(x)
        m = plant.CalcTotalMass(model.ctx)
        np.testing.assert_allclose(M[0:3, 0:3], m * np.eye(3), atol=1e-10)
        np.testing.assert_allclose(M[0:3, 3:], 0.0, atol=1e-10)
        np.testing.assert_allclose(M, M.T, atol=1e-10)
        g = model.gravity_com_coordinates(x)
        np.testing.assert_allclose(g[0:3], [0, 0, m * 9.81], atol=1e-9)
        np.testing.assert_allclose(g[3:], 0.0, atol=1e-9)


def test_feedforward_polarization_vs_bias_at_desired(toro, rng):
    """Both Coriolis evaluations agree at rest (v = 0) and differ when moving."""
    plant, model = toro
    x = _random_state(plant, rng)
    x_rest = x.copy()
    x_rest[plant.num_positions() :] = 0.0
    n_task = 6 + 6 * model.num_ee
    v_d = rng.normal(size=n_task) * 0.1
    a_d = rng.normal(size=n_task) * 0.1
    ff_p = model.feedforward(x_rest, v_d, a_d, 1e-3, "polarization")
    ff_b = model.feedforward(x_rest, v_d, a_d, 1e-3, "bias_at_desired")
    # At v = 0: polarization gives C(q, 0) v_d = 0, the approximation C(q, v_d) v_d != 0.
    diff = np.concatenate(ff_p) - np.concatenate(ff_b)
    assert np.linalg.norm(diff) > 1e-6
    x_d = x_rest.copy()
    ff_p_at_d = model.feedforward(x_d, v_d, a_d, 1e-3, "polarization")
    np.testing.assert_allclose(np.concatenate(ff_p_at_d), np.concatenate(ff_p))
    # Linear in the desired acceleration when the desired velocity is zero.
    z = np.zeros(n_task)
    f1 = np.concatenate(model.feedforward(x, z, a_d, 1e-3))
    f2 = np.concatenate(model.feedforward(x, z, 2 * a_d, 1e-3))
    np.testing.assert_allclose(f2, 2 * f1, rtol=1e-9, atol=1e-9)


def test_actuation_order_round_trip(toro):
    plant, model = toro
    tau = np.arange(model.n, dtype=float)
    u = model.actuation_from_joint_torques(tau)
    for k, idx in enumerate(plant.GetJointActuatorIndices()):
        joint = plant.get_joint_actuator(idx).joint()
        assert u[k] == tau[model.joint_index(joint.name())]


def test_feedforward_equals_inverse_dynamics_on_a_square_robot(rng):
    """On a robot whose task Jacobian is square (4 six-joint legs: 30 task DoFs, 30
    velocities), Lambda vdot + mu v for the task motion of (vdot_D, v_D) mapped back
    through calT^T equals M vdot_D + C v_D (Drake's inverse dynamics without gravity)."""
    from pydrake.multibody.tree import MultibodyForces

    from toro_balance.testing.synthetic import add_legged_robot, nominal_posture

    plant = MultibodyPlant(0.0)
    plant.mutable_gravity_field().set_gravity_vector([0, 0, 0])
    inst = add_legged_robot(plant, 4)
    plant.Finalize()
    nominal_posture(plant, inst, 4)
    model = RobotModel(plant, [f"foot{k}_sole" for k in range(4)], "body")
    x = np.concatenate((plant.GetDefaultPositions(), rng.normal(size=plant.num_velocities()) * 0.5))
    model.set_state(x)
    vdot = rng.normal(size=plant.num_velocities())
    calT = model.task_jacobian()
    assert calT.shape == (30, 30)
    v = x[plant.num_positions() :]
    v_task = calT @ v
    a_task = calT @ vdot + model.task_bias(v)
    model.set_state(x)
    ff1, ff2 = model.feedforward(x, v_task, a_task, rho=0.0, coriolis="polarization")
    h = np.concatenate((ff1, ff2))
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, x)
    tau_id = plant.CalcInverseDynamics(ctx, vdot, MultibodyForces(plant))
    np.testing.assert_allclose(calT.T @ h, tau_id, rtol=1e-6, atol=1e-6)


def test_task_bias_com_rows_equal_drakes_com_bias(toro, rng):
    """m Jdot_com v is the base translation's rows of the bias term (robot.task_bias)."""
    plant, model = toro
    ctx = plant.CreateDefaultContext()
    for _ in range(3):
        x = _random_state(plant, rng)
        model.set_state(x)
        v = rng.normal(size=plant.num_velocities())
        bias = model.task_bias(v)
        plant.SetPositionsAndVelocities(ctx, x)
        plant.SetVelocities(ctx, v)
        W = plant.world_frame()
        ref = plant.CalcBiasCenterOfMassTranslationalAcceleration(ctx, JacobianWrtVariable.kV, W, W)
        np.testing.assert_allclose(bias[0:3], ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(bias[3:6], 0.0)


def test_feedforward_applies_the_damped_pseudo_inverse_of_36(toro, rng):
    """feedforward's implicit calT^+ equals core.torque.damped_pinv (wide calT: TORO)."""
    from toro_balance.core.torque import damped_pinv

    plant, model = toro
    x = _random_state(plant, rng)
    model.set_state(x)
    calT = model.task_jacobian()
    v_task = rng.normal(size=calT.shape[0])
    a_task = rng.normal(size=calT.shape[0])
    ff1, ff2 = model.feedforward(x, v_task, a_task, rho=0.05, coriolis="bias_at_desired")
    # The same steps with the explicit pseudo-inverse.
    Tp = damped_pinv(calT, 0.05)
    vD = Tp @ v_task
    model.set_state(x)
    vdD = Tp @ (a_task - model.task_bias(vD))
    ctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(ctx, x)
    M = plant.CalcMassMatrix(ctx)
    plant.SetVelocities(ctx, vD)
    h = Tp.T @ (M @ vdD + plant.CalcBiasTerm(ctx))
    np.testing.assert_allclose(np.concatenate((ff1, ff2)), h, rtol=1e-8, atol=1e-8)


def test_a_table_welded_to_the_world_is_not_part_of_the_robot():
    """A user's plant may hold bodies welded to the world (AddBalancingController accepts
    it without a controller plant: no extra DoFs). Their mass is not the robot's: the
    model's mass and CoM (read off the mass matrix) are TORO's alone, not the plant's
    total (126.4 kg with a 50 kg table)."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import SpatialInertia

    plant = MultibodyPlant(0.001)
    robot = add_toro(plant)
    furniture = plant.AddModelInstance("furniture")
    table = plant.AddRigidBody(
        "table", furniture, SpatialInertia.SolidBoxWithMass(50.0, 1.0, 1.0, 0.1)
    )
    plant.WeldFrames(plant.world_frame(), table.body_frame(), RigidTransform([2.0, 0.0, 0.5]))
    plant.Finalize()
    m = RobotModel(plant, ["r_sole", "l_sole"], "pelvis")
    ctx = plant.CreateDefaultContext()
    assert plant.CalcTotalMass(ctx) == pytest.approx(126.4)
    assert m.mass == pytest.approx(plant.CalcTotalMass(ctx, [robot]), rel=1e-12)
    x = plant.GetPositionsAndVelocities(ctx)
    expected = plant.CalcCenterOfMassPositionInWorld(ctx, [robot])
    np.testing.assert_allclose(m.update(x).p_WC, expected, atol=1e-12)


def test_one_kinematics_pass_rotated_to_the_base_pose_is_drakes(toro, rng):
    """query(x) (the base-frame pass of the joint positions, rotated to x's base pose by
    core.balance.base_to_world) equals Drake's mass matrix, frame Jacobians and poses
    computed at x itself, on random base poses and joint positions."""
    plant, model = toro
    ctx = plant.CreateDefaultContext()
    W = plant.world_frame()
    for _ in range(10):
        x = _random_state(plant, rng)
        M_D, J_D, p_WB, R_WB, p_WE, R_WE = model.query(x)
        plant.SetPositionsAndVelocities(ctx, x)
        M = plant.CalcMassMatrix(ctx)
        np.testing.assert_allclose(M_D, M, atol=1e-12 * np.abs(M).max())
        X_WB = model.base.EvalPoseInWorld(ctx)
        np.testing.assert_allclose(p_WB, X_WB.translation(), atol=1e-12)
        np.testing.assert_allclose(R_WB, X_WB.rotation().matrix(), atol=1e-12)
        for i, frame in enumerate(model.frames):
            J = plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, frame, np.zeros(3), W, W
            )
            np.testing.assert_allclose(J_D[6 * i : 6 * i + 6], J, atol=1e-12)
            X = frame.CalcPoseInWorld(ctx)
            np.testing.assert_allclose(p_WE[i], X.translation(), atol=1e-12)
            np.testing.assert_allclose(R_WE[i], X.rotation().matrix(), atol=1e-12)


def test_the_kinematics_pass_runs_once_per_joint_positions(toro, rng, monkeypatch):
    """Two queries at states with the same joint positions (another base pose and other
    velocities) ask Drake once; new joint positions ask again."""
    plant, model = toro
    calls = []
    real = plant.CalcMassMatrix
    monkeypatch.setattr(plant, "CalcMassMatrix", lambda c: calls.append(c) or real(c))
    x = _random_state(plant, rng)
    model.query(x)
    y = _random_state(plant, rng)
    y[model.joint_q] = x[model.joint_q]
    model.query(y)
    assert len(calls) == 1
    y[model.joint_q[0]] += 1e-9
    model.query(y)
    assert len(calls) == 2
