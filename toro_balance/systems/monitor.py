"""ContactMonitor: measured end-effector wrenches and fall detection from contact results."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import BasicVector, Context, ValueProducer

from ..core.contact import closest_point_in_polygon, convex_hull_2d
from ..core.spatial import cross
from .leaf import Leaf


def environment_contacts(
    results: ContactResults, robot: set[int]
) -> Iterator[tuple[int, float, float, float, float, float, float]]:
    """Each point contact between a robot body (``robot``: body indices as ints) and
    anything else: (the robot's body, the force on it fx, fy, fz [N] in world, the
    contact point px, py, pz [m] in world). In floats: a handful of contact points costs
    less than numpy's per-call overhead."""
    for k in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(k)
        a, b = int(info.bodyA_index()), int(info.bodyB_index())
        a_robot, b_robot = a in robot, b in robot
        if a_robot == b_robot:
            continue  # the robot on itself, or the environment on itself
        fx, fy, fz = info.contact_force().tolist()
        if a_robot:  # the force is on B: on A it is the opposite
            fx, fy, fz = -fx, -fy, -fz
        px, py, pz = info.contact_point().tolist()
        yield (a if a_robot else b), fx, fy, fz, px, py, pz


class ContactMonitor(Leaf):
    """Measures what the environment applies to the robot.

    Output ``contact_wrenches``: per end effector the measured wrench (f, tau) [N, N m]
    that the environment applies, expressed in and taken about the end effector's
    contact frame (the paper's local frames). Output ``illegal_contact``: 1 when a robot
    body other than the sole plates and hands touches anything outside the robot.
    Output ``support`` (what the fall criteria of ``analysis.fall_reason`` read): the
    vertical force [N] the environment's contacts apply to the robot in all (its weight
    when standing still, ~0 in flight); how far [m] the robot's CoM, projected on the
    ground, lies outside the support polygon (the horizontal convex hull of the contact
    points carrying more than 1 N; negative inside, NaN with no such point); and the
    base body's speed [m/s].

    End effectors listed in ``grasped`` hold an object through a constraint (the box's
    weld), which contact results do not report. Their wrench is read as a wrist
    force/torque sensor would: from the reaction of the joint that welds the end
    effector's body to the arm (input ``reaction_forces``, declared only then), minus
    the body's own weight, quasi-statically (the body's inertia is neglected).

    .. pydrake_system::

        name: ContactMonitor
        input_ports:
        - plant_state
        - contact_results
        - reaction_forces (only with grasped end effectors)
        output_ports:
        - contact_wrenches
        - illegal_contact
        - support
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        robot: ModelInstanceIndex,
        ee_frames: list[str],
        allowed_bodies: list[str],
        grasped: list[int] | None = None,
        base_body: str = "",
    ) -> None:
        super().__init__()
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._frames = [plant.GetFrameByName(f, robot) for f in ee_frames]
        # Body indices as ints (comparing and hashing pydrake's BodyIndex costs more);
        # body -> the end effectors on it (two frames may share a body).
        self._ee_of: dict[int, list[int]] = {}
        for i, f in enumerate(self._frames):
            self._ee_of.setdefault(int(f.body().index()), []).append(i)
        self._robot_bodies = {int(b) for b in plant.GetBodyIndices(robot)}
        self._allowed = {int(plant.GetBodyByName(b, robot).index()) for b in allowed_bodies}
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        # Grasped end effectors: (index, the joint whose child is the end effector's body,
        # that body's weight [N] and COM in its frame; constant).
        self._grasps = []
        g = plant.gravity_field().gravity_vector()
        for i in grasped or []:
            body = self._frames[i].body()
            joints = [
                plant.get_joint(j)
                for j in plant.GetJointIndices(robot)
                if plant.get_joint(j).child_body().index() == body.index()
            ]
            if len(joints) != 1:
                raise ValueError(f"ContactMonitor: no joint carries '{body.name()}'")
            M = body.CalcSpatialInertiaInBodyFrame(self._ctx)
            self._grasps.append((i, joints[0], body, M.get_mass() * g, M.get_com()))
        if self._grasps:
            self._reactions = self.DeclareAbstractInputPort(
                "reaction_forces", AbstractValue.Make([SpatialForce()])
            )
        self._contacts_entry = self.DeclareCacheEntry(
            "contact sums",
            ValueProducer(allocate=AbstractValue.Make(({}, False)).Clone, calc=self._calc_contacts),
            {self.input_port_ticket(self._contacts.get_index())},
        )
        n = len(self._frames)
        self.DeclareVectorOutputPort("contact_wrenches", 6 * n, self._calc_wrenches)
        self.DeclareVectorOutputPort("illegal_contact", 1, self._calc_illegal)
        self._instance = robot
        self._last_x: np.ndarray | None = None
        self._base = plant.GetBodyByName(base_body, robot) if base_body else None
        self.DeclareVectorOutputPort("support", 3, self._calc_support)

    @property
    def grasped(self) -> list[int]:
        """Indices of the end effectors measured through their weld's reaction."""
        return [grasp[0] for grasp in self._grasps]

    def _calc_contacts(self, context: Context, value: AbstractValue) -> None:
        """The contact results read once for both outputs: per end effector touched, the
        environment's forces on its body summed in world (f) with their moments about
        the world origin (p x f), and whether a robot body other than the allowed ones
        touches the environment. In floats: a handful of contact points costs less than
        numpy's per-call overhead."""
        results: ContactResults = self._contacts.Eval(context)
        sums: dict[int, list[float]] = {}
        allowed, ee_of = self._allowed, self._ee_of
        bad = False
        for mine, fx, fy, fz, px, py, pz in environment_contacts(results, self._robot_bodies):
            if mine not in allowed:
                bad = True
            for i in ee_of.get(mine, ()):
                acc = sums.setdefault(i, [0.0] * 6)
                acc[0] += fx
                acc[1] += fy
                acc[2] += fz
                acc[3] += py * fz - pz * fy
                acc[4] += pz * fx - px * fz
                acc[5] += px * fy - py * fx
        value.set_value((sums, bad))

    def _calc_wrenches(self, context: Context, output: BasicVector) -> None:
        self._sync(context)
        n = len(self._frames)
        # The sums are taken to the contact frame once per end effector, in floats (a
        # 3x3 rotation and a shift cost less than numpy's per-call overhead):
        # f_E = R_EW f_W, tau_E = R_EW (tau_O - p_WE x f_W).
        sums = self._contacts_entry.Eval(context)[0]
        poses = {i: self._frames[i].CalcPoseInWorld(self._ctx) for i in sums}
        out = [0.0] * (6 * n)
        for i, (fx, fy, fz, mx, my, mz) in sums.items():
            (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = (
                poses[i].GetAsMatrix34().tolist()
            )
            mx -= py * fz - pz * fy
            my -= pz * fx - px * fz
            mz -= px * fy - py * fx
            out[6 * i : 6 * i + 6] = (
                r00 * fx + r10 * fy + r20 * fz,
                r01 * fx + r11 * fy + r21 * fz,
                r02 * fx + r12 * fy + r22 * fz,
                r00 * mx + r10 * my + r20 * mz,
                r01 * mx + r11 * my + r21 * mz,
                r02 * mx + r12 * my + r22 * mz,
            )
        if not self._grasps:
            output.SetFromVector(out)
            return
        F = np.array(out).reshape(n, 6)
        reactions = self._reactions.Eval(context)
        for i, joint, body, f_g, p_BCm in self._grasps:
            # On the body: the arm's reaction (at and in the joint's child frame Jc)
            # and gravity; the grasp supplies the rest of a static balance.
            X_WJ = joint.frame_on_child().CalcPoseInWorld(self._ctx)
            R_WJ = X_WJ.rotation().matrix()
            Fj = reactions[int(joint.index())]
            f_arm = R_WJ @ Fj.translational()
            p_cm = body.EvalPoseInWorld(self._ctx) @ p_BCm
            X = poses[i] if i in poses else self._frames[i].CalcPoseInWorld(self._ctx)
            p_E = X.translation()
            f = -(f_arm + f_g)
            tau = -(
                R_WJ @ Fj.rotational()
                + cross(X_WJ.translation() - p_E, f_arm)
                + cross(p_cm - p_E, f_g)
            )
            R_EW = X.rotation().matrix().T
            F[i, 0:3] += R_EW @ f
            F[i, 3:6] += R_EW @ tau
        output.SetFromVector(F.reshape(-1))

    def _sync(self, context: Context) -> None:
        """The monitor's plant context at the input state (set only when it changed: a
        set invalidates every cached kinematic result)."""
        x = self._state.Eval(context)
        if self._last_x is None or not np.array_equal(x, self._last_x):
            self._plant.SetPositionsAndVelocities(self._ctx, x)
            self._last_x = np.array(x)

    def _calc_support(self, context: Context, output: BasicVector) -> None:
        plant, ctx = self._plant, self._ctx
        self._sync(context)
        results: ContactResults = self._contacts.Eval(context)
        fz_total = 0.0
        points = []
        for _, fx, fy, fz, px, py, _ in environment_contacts(results, self._robot_bodies):
            fz_total += fz
            if fx * fx + fy * fy + fz * fz > 1.0:
                points.append((px, py))
        com = plant.CalcCenterOfMassPositionInWorld(ctx, [self._instance])[:2]
        outside = float("nan")
        if points:
            hull = convex_hull_2d(np.array(points))
            inside = None
            if len(hull) >= 3:  # the distances to the edges' lines (> 0 inside, ccw)
                e = np.roll(hull, -1, axis=0) - hull
                rel = com - hull
                gap = (e[:, 0] * rel[:, 1] - e[:, 1] * rel[:, 0]) / np.maximum(
                    np.hypot(e[:, 0], e[:, 1]), 1e-12
                )
                if (gap >= 0.0).all():
                    inside = -float(gap.min())
            if inside is not None:
                outside = inside
            else:
                outside = float(np.hypot(*(com - closest_point_in_polygon(com, hull))))
        speed = 0.0
        if self._base is not None:
            v = self._base.EvalSpatialVelocityInWorld(ctx).translational()
            speed = float(np.linalg.norm(v))
        output.SetFromVector([fz_total, outside, speed])

    def _calc_illegal(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([1.0 if self._contacts_entry.Eval(context)[1] else 0.0])
