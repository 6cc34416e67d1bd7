"""Scene objects of the paper's experiments, placed around TORO's nominal posture.

* ``support_bar`` (section 5.1): a fixed vertical bar to the robot's right whose left
  face touches the right hand's contact pad; the hand can push it, not pull it.
* ``box`` (section 5.2): a table and a 12.2 kg box, a free rigid body resting on the
  table, grasped by the two hands through SAP weld constraints between each hand and
  the box, active from the start (the hands hold the box's handles: the constraint is
  a rigid grip, the box's weight reaches the robot only through it).
* gym mats (section 5.4) are a compliant floor: ``diagram.add_ground`` with the mats'
  point-contact stiffness.

The geometry comes from ``models/scenes/*.sdf`` (parsed through ``package://``); the
placement is computed from the robot's nominal posture so contacts start closed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    ModelInstanceIndex,
    PdControllerGains,
    PrismaticJoint,
)

from .config import ConfigError, SceneConfig
from .resources import register_package

BAR_URL = "package://toro_balance/scenes/support_bar.sdf"
BOX_URL = "package://toro_balance/scenes/table_and_box.sdf"
BAR_HALF_THICKNESS = 0.03  # [m] half of the bar's 6 cm square section
BOX_SIZE = (0.30, 0.44, 0.25)  # [m] x, y, z
TABLE_TOP_THICKNESS = 0.04  # [m]


@dataclass
class SceneHandles:
    bar: ModelInstanceIndex | None = None
    bar_contact_height: float | None = None
    box: ModelInstanceIndex | None = None
    box_body_name: str = "box"
    weld_ids: list | None = None
    box_pose: RigidTransform | None = None


def _parse(plant: MultibodyPlant, url: str, name: str) -> ModelInstanceIndex:
    parser = Parser(plant, name)
    register_package(parser.package_map())
    (inst,) = parser.AddModelsFromUrl(url)
    return inst


def add_scene_objects(
    plant: MultibodyPlant,
    scene: SceneConfig,
    X_W_hand_contact: dict[str, RigidTransform],
    X_W_hand_body: dict[str, RigidTransform],
) -> SceneHandles:
    """Add the bar and the box/table (before Finalize), placed from the nominal posture.

    Args:
        X_W_hand_contact: world poses of ``r_hand_contact`` / ``l_hand_contact`` frames.
        X_W_hand_body: world poses of the ``r_hand`` / ``l_hand`` bodies.
    """
    out = SceneHandles()
    if scene.support_bar.enabled:
        hand = scene.support_bar.hand
        if f"{hand}_contact" not in X_W_hand_contact:
            raise ConfigError(f"'scene.support_bar.hand': unknown hand '{hand}' (r_hand, l_hand)")
        X = X_W_hand_contact[f"{hand}_contact"]
        n = X.rotation().matrix()[:, 2]  # points into the hand, away from the bar
        if abs(n[2]) > 0.3:
            raise ConfigError(
                "'scene.support_bar': the hand's contact normal is not horizontal; check the posture"
            )
        n = np.array([n[0], n[1], 0.0]) / np.linalg.norm(n[0:2])
        # The bar's face touches the pad (or lies ``gap`` beyond it): its axis lies
        # BAR_HALF_THICKNESS behind the face.
        p = X.translation() - (BAR_HALF_THICKNESS + scene.support_bar.gap) * n
        yaw = np.arctan2(n[1], n[0])
        from pydrake.math import RollPitchYaw

        X_WBar = RigidTransform(RollPitchYaw(0, 0, yaw), [p[0], p[1], 0.0])
        out.bar = _parse(plant, BAR_URL, "support_bar")
        bar_frame = plant.GetFrameByName("bar", out.bar)
        if scene.support_bar.release_time < 0:
            plant.WeldFrames(plant.world_frame(), bar_frame, X_WBar)
        else:
            # A slide along the bar's normal, held by a stiff implicit PD (1e5 N/m: the
            # hand's ~90 N push moves it < 1 mm); diagram.py feeds its desired state.
            mount = plant.AddFrame(FixedOffsetFrame("bar_mount", plant.world_frame(), X_WBar))
            slide = plant.AddJoint(
                PrismaticJoint(
                    "bar_slide",
                    mount,
                    bar_frame,
                    [-1.0, 0.0, 0.0],
                    0.0,
                    scene.support_bar.release_distance + 0.02,
                )
            )
            act = plant.AddJointActuator("bar_slide", slide)
            act.set_controller_gains(PdControllerGains(p=1e5, d=2e3))
        out.bar_contact_height = float(X.translation()[2])
    if scene.box.enabled:
        pr = X_W_hand_contact["r_hand_contact"].translation()
        pl = X_W_hand_contact["l_hand_contact"].translation()
        mid = 0.5 * (pr + pl)
        # The box hangs between the hands: its top face at the pads' height.
        box_center = np.array([mid[0], mid[1], mid[2] - 0.5 * BOX_SIZE[2]])
        table_top = box_center[2] - 0.5 * BOX_SIZE[2]
        out.box = _parse(plant, BOX_URL, "table_and_box")
        box = plant.GetBodyByName("box", out.box)
        plant.WeldFrames(
            plant.world_frame(),
            plant.GetFrameByName("table", out.box),
            # The table (0.4 m deep) starts 5 cm behind the box's centre: clear of the knees.
            RigidTransform(
                [box_center[0] + 0.15, box_center[1], table_top - 0.5 * TABLE_TOP_THICKNESS]
            ),
        )
        X_WBox = RigidTransform(box_center)
        out.box_pose = X_WBox
        out.weld_ids = []
        for hand in ("r_hand", "l_hand"):
            X_BoxH = X_WBox.inverse() @ X_W_hand_body[hand]
            hb = plant.GetBodyByName(hand)
            out.weld_ids.append(plant.AddWeldConstraint(hb, RigidTransform(), box, X_BoxH))
    return out


def finalize_scene(
    plant: MultibodyPlant, scene_graph, robot: ModelInstanceIndex, handles: SceneHandles
) -> None:
    """After Finalize: the box's default pose, and no box-robot collisions (the grip is
    the weld constraint; the forearms brushing the box would otherwise count as a fall)."""
    if handles.box is None or handles.box_pose is None:
        return
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName("box", handles.box), handles.box_pose)
    box_geoms = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("box", handles.box))
    robot_geoms = []
    for b in plant.GetBodyIndices(robot):
        robot_geoms += plant.GetCollisionGeometriesForBody(plant.get_body(b))
    decl = CollisionFilterDeclaration().ExcludeBetween(
        GeometrySet(box_geoms), GeometrySet(robot_geoms)
    )
    scene_graph.collision_filter_manager().Apply(decl)
