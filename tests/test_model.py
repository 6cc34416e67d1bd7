"""The TORO model against models/toro/parameters.json and the paper's totals."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS, ROOT
from pydrake.geometry import Sphere
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from toro_balance import modelgen
from toro_balance.diagram import add_toro
from toro_balance.resources import models_dir, register_package


def _plant() -> tuple[MultibodyPlant, object]:
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
    add_toro(plant)
    plant.Finalize()
    return plant, builder, sg


def test_generated_model_is_up_to_date():
    committed = (ROOT / "models" / "toro" / "toro.sdf").read_text()
    assert modelgen.generate(PARAMS) == committed, "run `python -m toro_balance.modelgen`"


def test_total_mass_and_joint_count():
    plant, _, _ = _plant()
    ctx = plant.CreateDefaultContext()
    # Paper section 5: 76.4 kg, 27 DoF (25 torque-controlled + 2 neck servos).
    assert plant.CalcTotalMass(ctx) == pytest.approx(76.4, abs=0.05)
    assert plant.num_actuators() == 27
    assert plant.num_velocities() == 27 + 6


def test_joints_axes_limits_and_efforts_match_parameters():
    plant, _, _ = _plant()
    for j in PARAMS["joints"]:
        joint = plant.GetJointByName(j["name"])
        assert joint.parent_body().name() == j["parent"]
        assert joint.child_body().name() == j["child"]
        np.testing.assert_allclose(
            joint.revolute_axis(), np.array(j["axis"]) / np.linalg.norm(j["axis"]), atol=1e-6
        )
        lower = 0.0 if j["name"].endswith("_knee") else j["lower"]  # knees only flex
        assert joint.position_lower_limits()[0] == pytest.approx(lower)
        assert joint.position_upper_limits()[0] == pytest.approx(j["upper"])
        assert joint.velocity_upper_limits()[0] == pytest.approx(j["velocity"])
        act = plant.GetJointActuatorByName(j["name"])
        assert act.effort_limit() == pytest.approx(j["effort"])
        X = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        np.testing.assert_allclose(X.translation(), j["origin_xyz"], atol=1e-9)


def _mass_com_inertia(M6: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, COM and inertia about the COM from a 6x6 spatial inertia [I_Bo, m c^; -m c^, m I]."""
    m = M6[3, 3]
    mcx = M6[0:3, 3:6]  # = m skew(c)
    c = np.array([mcx[2, 1], mcx[0, 2], mcx[1, 0]]) / m
    cx = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    return m, c, M6[0:3, 0:3] + m * cx @ cx


def test_link_inertias_match_and_are_physically_valid():
    plant, _, _ = _plant()
    ctx = plant.CreateDefaultContext()
    for body in (
        plant.get_body(i) for i in plant.GetBodyIndices(plant.GetModelInstanceByName("toro"))
    ):
        assert body.CalcSpatialInertiaInBodyFrame(ctx).IsPhysicallyValid(), body.name()
    for link in PARAMS["links"]:
        body = plant.GetBodyByName(link["name"])
        M6 = body.CalcSpatialInertiaInBodyFrame(ctx).CopyToFullMatrix6()
        if link["name"].endswith("_foot"):
            # The foot is split at the ankle sensor; upper foot + sole plate = the link.
            plate = plant.GetBodyByName(link["name"].replace("foot", "sole_plate"))
            X_FP = plate.body_frame().CalcPose(ctx, body.body_frame())
            M_P = plate.CalcSpatialInertiaInBodyFrame(ctx).ReExpress(X_FP.rotation())
            M6 = M6 + M_P.Shift(-X_FP.translation()).CopyToFullMatrix6()
        m, c, I = _mass_com_inertia(M6)
        assert m == pytest.approx(link["mass"], rel=1e-9)
        np.testing.assert_allclose(c, link["com"], atol=1e-9)
        i = link["inertia"]
        expected = np.array(
            [
                [i["ixx"], i["ixy"], i["ixz"]],
                [i["ixy"], i["iyy"], i["iyz"]],
                [i["ixz"], i["iyz"], i["izz"]],
            ]
        )
        np.testing.assert_allclose(I, expected, atol=1e-8)


def test_named_frames_and_heights():
    plant, builder, sg = _plant()
    ctx = plant.CreateDefaultContext()
    for name in (
        "r_sole",
        "l_sole",
        "r_hand_contact",
        "l_hand_contact",
        "imu",
        "r_ankle_ft",
        "l_ankle_ft",
    ):
        assert plant.HasFrameNamed(name)
    sole_z = plant.GetFrameByName("r_sole").CalcPoseInWorld(ctx).translation()[2]
    pelvis_z = 0.0
    # parameters.json totals: pelvis 1.1643 m and CoM 0.984 m above the soles at q = 0.
    assert pelvis_z - sole_z == pytest.approx(
        PARAMS["totals"]["pelvis_origin_above_soles_at_q0_m"], abs=1e-3
    )
    com_z = plant.CalcCenterOfMassPositionInWorld(ctx)[2]
    assert com_z - sole_z == pytest.approx(PARAMS["totals"]["com_above_soles_at_q0_m"], abs=2e-3)
    # Top of the head: 1.74-1.76 m above the soles (paper: 1.74 m tall).
    inspector = sg.model_inspector()
    head = plant.GetBodyByName("head")
    X_WH = head.body_frame().CalcPoseInWorld(ctx)
    tops = []
    for gid in plant.GetCollisionGeometriesForBody(head):
        shape = inspector.GetShape(gid)
        assert isinstance(shape, Sphere)
        p = (X_WH @ inspector.GetPoseInFrame(gid)).translation()
        tops.append(p[2] + shape.radius())
    assert 1.74 <= max(tops) - sole_z <= 1.76


@pytest.mark.parametrize(
    "path", sorted(str(p.relative_to(ROOT)) for p in (ROOT / "models").rglob("*.sdf"))
)
def test_every_model_file_parses_finalizes_and_simulates(path):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.001, discrete_contact_approximation="sap"), builder
    )
    parser = Parser(plant)
    register_package(parser.package_map())
    url = "package://toro_balance/" + str((ROOT / path).relative_to(models_dir()))
    parser.AddModelsFromUrl(url)
    plant.Finalize()
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.1)
    x = plant.GetPositions(plant.GetMyContextFromRoot(sim.get_context()))
    assert np.all(np.isfinite(x))


def _hand_jacobian_smallest_singular_value(plant, ctx, side: str) -> float:
    """Smallest singular value of the hand contact frame's 6-D spatial velocity Jacobian
    with respect to that arm's six joints (world frame, rows [w; v])."""
    from pydrake.multibody.tree import JacobianWrtVariable

    arm = ["shoulder_1", "shoulder_2", "shoulder_3", "elbow", "forearm_roll", "wrist"]
    frame = plant.GetFrameByName(f"{side}_hand_contact")
    W = plant.world_frame()
    J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, frame, [0, 0, 0], W, W)
    cols = [plant.GetJointByName(f"{side}_{j}").velocity_start() for j in arm]
    return float(np.linalg.svd(J[:, cols], compute_uv=False)[-1])


def test_box_lift_posture_keeps_the_arms_away_from_their_singularity():
    """The six-joint arm's hand Jacobian is nearly singular with the nominal posture's
    hanging arms (the one-axis wrist cannot pitch the hand), which made the box lift's
    CoM drift 14 mm; box_lift.yaml's posture (forearms forward, rolled a quarter turn)
    is well conditioned. Thresholds: an order of magnitude either side of what the
    docs/results.md reports (5e-4 and 0.08)."""
    from toro_balance.config import load_scenario
    from toro_balance.diagram import set_standing_posture
    from toro_balance.resources import scenario_path

    for name, check in (("stand", lambda s: s < 5e-3), ("box_lift", lambda s: s > 0.03)):
        plant = MultibodyPlant(0.0)
        robot = add_toro(plant)
        plant.Finalize()
        set_standing_posture(plant, robot, load_scenario(scenario_path(name)).posture)
        ctx = plant.CreateDefaultContext()
        for side in ("r", "l"):
            s = _hand_jacobian_smallest_singular_value(plant, ctx, side)
            assert check(s), f"{name} {side} arm: smallest singular value {s:.4g}"
