"""Load a published robot model (URDF or SDFormat) into a MultibodyPlant for balancing.

Drake 1.51.1's SceneGraph refuses collision meshes it cannot make a convex hull of
(STL and COLLADA: "MakeConvexHull only applies to .obj, .vtk, and .gltf meshes"), and
many URDFs carry no transmissions, so their joints come without actuators.
:func:`load_robot` reads the model file, drops the collision geometry Drake cannot use,
gives every contact the geometry it declares (spheres at a sole rectangle's corners, or
one sphere at a point contact), adds a JointActuator with the model's effort limit to
every 1-DoF joint without one, and says in :attr:`LoadedRobot.notes` what it changed.
"""

from __future__ import annotations

import logging
import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import AddContactMaterial, ProximityProperties, Sphere
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, JointIndex, ModelInstanceIndex

from .config import ContactSite, validate_contact_sites
from .errors import ConfigError

# What Drake 1.51.1 can use as collision meshes (point contact: convex hulls).
USABLE_MESHES = (".obj", ".vtk", ".gltf")
# The contact spheres' radius [m] and their material (the ground's own is set by the
# scene; these match TORO's sole points).
CONTACT_RADIUS = 0.005
CONTACT_STIFFNESS = 1e6  # [N/m]
CONTACT_DISSIPATION = 5.0  # [s/m]


@dataclass
class LoadedRobot:
    """What :func:`load_robot` added: the model instance and a note per change."""

    instance: ModelInstanceIndex
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """The notes in one line."""
        return "; ".join(self.notes) if self.notes else "loaded as is"


_COLLISION = re.compile(r"<collision\b(?:[^>]*/>|.*?</collision\s*>)", re.DOTALL)
_MESH_URI = re.compile(r"""\bfilename\s*=\s*["']([^"']*)["']|<uri>\s*([^<]*?)\s*</uri>""")
_FILE_ATTR = re.compile(r"""(\bfilename\s*=\s*)(["'])([^"']*)\2""")
_URI_ELEM = re.compile(r"(<uri>\s*)([^<]*?)(\s*</uri>)")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
_FIXED_JOINT = re.compile(
    r"""<joint\b[^>]*\btype\s*=\s*["']fixed["'][^>]*>.*?</joint\s*>""", re.DOTALL
)
_MIMIC = re.compile(r"<mimic\b[^>]*/>|<mimic\b.*?</mimic\s*>", re.DOTALL)
LITERAL = "<literal-string>"  # how Drake names a model parsed from a string


def _blanked(text: str) -> str:
    """``text`` with every character but its newlines removed (line numbers kept)."""
    return "\n" * text.count("\n")


def _filtered_text(path: str) -> tuple[str, str, int, int, dict[str, float]]:
    """The model's text with the collision meshes Drake cannot use removed, the
    ``<mimic>`` of fixed joints removed (a fixed joint moves nothing; Drake refuses the
    pair: "Joint ... which has 0 DOF cannot mimic ..."), and relative file references
    (meshes, textures: URDF ``filename``, SDFormat ``<uri>``) made ``file://`` URIs, all
    edited in place so that every line keeps its number (Drake's messages then point
    into the user's file); (text, format, collision meshes dropped, mimics dropped, the
    URDF joints' ``<limit effort>`` by joint name)."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".urdf", ".sdf"):
        raise ConfigError(f"load_robot: '{path}' is neither a .urdf nor a .sdf file")
    try:
        with open(path, "rb") as f:
            raw = f.read()
        text = raw.decode("utf-8")
        root = ET.fromstring(raw)
    except OSError as e:
        raise ConfigError(f"load_robot: cannot read '{path}': {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"load_robot: '{path}' is not UTF-8 text (byte {e.start})") from None
    except ET.ParseError as e:
        line, col = e.position
        raise ConfigError(f"load_robot: '{path}':{line}:{col}: malformed XML") from None
    base = os.path.dirname(os.path.abspath(path))
    dropped = 0

    def drop_unusable(m: re.Match[str]) -> str:
        nonlocal dropped
        block = m.group(0)
        for uri_m in _MESH_URI.finditer(block):
            uri = (uri_m.group(1) or uri_m.group(2) or "").strip()
            if uri and "<mesh" in block and not uri.lower().endswith(USABLE_MESHES):
                dropped += 1
                return _blanked(block)
        return block

    def absolute(uri: str) -> str:
        if not uri or _SCHEME.match(uri):
            return uri
        full = uri if os.path.isabs(uri) else os.path.normpath(os.path.join(base, uri))
        return "file://" + full

    text = _COLLISION.sub(drop_unusable, text)
    mimics = 0

    def drop_mimic(m: re.Match[str]) -> str:
        nonlocal mimics
        block, n = _MIMIC.subn(lambda k: _blanked(k.group(0)), m.group(0))
        mimics += n
        return block

    if ext == ".urdf":
        text = _FIXED_JOINT.sub(drop_mimic, text)
    text = _FILE_ATTR.sub(
        lambda m: m.group(1) + m.group(2) + absolute(m.group(3)) + m.group(2), text
    )
    text = _URI_ELEM.sub(lambda m: m.group(1) + absolute(m.group(2)) + m.group(3), text)
    efforts = {}
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if joint.get("name") and limit is not None and limit.get("effort"):
            efforts[joint.get("name", "")] = float(limit.get("effort", "inf"))
    return text, ext[1:], dropped, mimics, efforts


class _NameTheFile(logging.Filter):
    """Drake's parser messages about a model parsed from a string name the user's file
    instead (the lines are the file's: :func:`_filtered_text` keeps them)."""

    def __init__(self, path: str, fmt: str) -> None:
        super().__init__()
        self._literal, self._path = f"{LITERAL}.{fmt}", path

    def rename(self, message: str) -> str:
        """``message`` with the string's name replaced by the user's file."""
        return message.replace(self._literal, self._path)

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if self._literal in message:
            record.msg, record.args = self.rename(message), ()
        return True


def _add_contact_geometry(
    plant: MultibodyPlant, instance: ModelInstanceIndex, contacts: list[ContactSite]
) -> list[str]:
    """Spheres at each contact's declared points on a body that has no collision
    geometry; the frames given geometry."""
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=CONTACT_DISSIPATION,
        point_stiffness=CONTACT_STIFFNESS,
        friction=CoulombFriction(1.0, 1.0),
        properties=props,
    )
    props.AddProperty("material", "relaxation_time", 0.002)
    r = CONTACT_RADIUS
    given = []
    for c in contacts:
        frame = plant.GetFrameByName(c.frame, instance)
        X_BF = frame.GetFixedPoseInBodyFrame()
        if plant.GetCollisionGeometriesForBody(frame.body()):
            continue  # (the model's own contact geometry stays)
        if c.contact == "point":
            points = [(0.0, 0.0)]
        else:
            points = [(x, y) for x in c.cop_x for y in c.cop_y]
        for k, (x, y) in enumerate(points):
            plant.RegisterCollisionGeometry(
                frame.body(),
                X_BF @ RigidTransform([x, y, r]),
                Sphere(r),
                f"{c.name}_contact_{k}",
                props,
            )
        given.append(c.frame)
    return given


def load_robot(
    plant: MultibodyPlant,
    path: str,
    contacts: list[ContactSite],
    *,
    packages: dict[str, str] | None = None,
    add_actuators: bool = True,
    name: str | None = None,
) -> LoadedRobot:
    """Parse the model file ``path`` into ``plant`` (not yet finalized) for balancing.

    Args:
        plant: the plant (before ``Finalize``).
        path: a .urdf or .sdf file.
        contacts: the contacts the balancer will use. A contact with ``body`` set gets
            its frame added. A contact whose body has no collision geometry left gets
            its declared geometry (the sole's corners or one point): spheres of
            ``CONTACT_RADIUS`` whose lowest points lie on the frame's x-y plane.
        packages: ``package://`` names -> their directories (added to the parser's
            package map).
        add_actuators: give every 1-DoF joint without an actuator one, with the joint's
            effort limit from the model (unlimited where the model has none).
        name: rename the model instance.

    Raises:
        ConfigError: a finalized plant, an unreadable file (not UTF-8, malformed XML,
            an error of Drake's parser: naming the file and line), an unknown package,
            an unknown contact frame.
    """
    if plant.is_finalized():
        raise ConfigError(
            "load_robot: the plant is finalized; load the robot before plant.Finalize()"
        )
    validate_contact_sites(contacts)
    text, fmt, dropped, mimics, efforts = _filtered_text(path)
    parser = Parser(plant)
    for pkg, where in (packages or {}).items():
        if not parser.package_map().Contains(pkg):
            parser.package_map().Add(pkg, where)
    named = _NameTheFile(path, fmt)
    drake_log = logging.getLogger("drake")
    drake_log.addFilter(named)
    try:
        (instance,) = parser.AddModelsFromString(text, fmt)
    except RuntimeError as e:
        first = named.rename(str(e).splitlines()[0])
        where = "" if path in first else f"'{path}': "
        raise ConfigError(f"load_robot: {where}{first}") from None
    finally:
        drake_log.removeFilter(named)
    if name:
        plant.RenameModelInstance(instance, name)
    result = LoadedRobot(instance)
    if dropped:
        result.notes.append(
            f"dropped {dropped} collision meshes Drake cannot use (only {', '.join(USABLE_MESHES)})"
        )
    if mimics:
        result.notes.append(f"dropped the <mimic> of {mimics} fixed joints")
    for i, c in enumerate(contacts):
        if c.body:
            if not plant.HasBodyNamed(c.body, instance):
                raise ConfigError(f"'contacts[{i}].body': the robot has no body '{c.body}'")
            if plant.HasFrameNamed(c.frame, instance):
                raise ConfigError(
                    f"'contacts[{i}].frame': the robot has a frame '{c.frame}' already"
                )
            plant.AddFrame(
                FixedOffsetFrame(
                    c.frame,
                    plant.GetBodyByName(c.body, instance).body_frame(),
                    RigidTransform(
                        RollPitchYaw(np.asarray(c.rpy, dtype=float)),
                        np.asarray(c.offset, dtype=float),
                    ),
                )
            )
        elif not plant.HasFrameNamed(c.frame, instance):
            raise ConfigError(f"'contacts[{i}].frame': the robot has no frame '{c.frame}'")
        elif any(c.offset) or any(c.rpy):
            raise ConfigError(
                f"'contacts[{i}]': offset and rpy place a frame load_robot adds (with body); "
                f"'{c.frame}' is the model's own"
            )
    given = _add_contact_geometry(plant, instance, contacts)
    if given:
        result.notes.append(f"added contact geometry at {', '.join(given)}")
    if add_actuators:
        # (Before Finalize the per-instance actuator query can miss actuators that came
        # from transmissions: the plant-wide list, filtered.)
        actuated = {
            int(plant.get_joint_actuator(a).joint().index())
            for a in plant.GetJointActuatorIndices()
            if plant.get_joint_actuator(a).model_instance() == instance
        }
        added = []
        for j in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(j))
            if joint.model_instance() != instance or joint.num_velocities() != 1:
                continue
            if j in actuated:
                continue
            effort = efforts.get(joint.name(), np.inf)
            effort = effort if np.isfinite(effort) and effort > 0 else np.inf
            plant.AddJointActuator(f"{joint.name()}_actuator", joint, effort)
            added.append(joint.name())
        if added:
            result.notes.append(f"added actuators to {len(added)} joints")
    return result


def set_default_angles(
    plant: MultibodyPlant, instance: ModelInstanceIndex, joints: dict[str, float]
) -> None:
    """The default angles of the named 1-DoF joints [rad].

    Raises:
        ConfigError: an unknown joint or an angle outside its limits, naming
            ``posture.joints.NAME``.
    """
    for name, angle in joints.items():
        if not plant.HasJointNamed(name, instance):
            raise ConfigError(f"'posture.joints.{name}': the robot has no joint '{name}'")
        joint = plant.GetJointByName(name, instance)
        if not hasattr(joint, "set_default_angle"):
            raise ConfigError(
                f"'posture.joints.{name}': '{name}' is a {joint.type_name()} joint; a "
                "posture sets revolute joints' angles [rad]"
            )
        if not math.isfinite(angle):
            raise ConfigError(f"'posture.joints.{name}': {angle} is not a finite angle")
        lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        if not lo <= angle <= hi:
            raise ConfigError(
                f"'posture.joints.{name}': {angle} rad is outside the joint's limits [{lo}, {hi}]"
            )
        joint.set_default_angle(angle)


def robot_instance(plant: MultibodyPlant, model_instance: ModelInstanceIndex | None, who: str):
    """``model_instance``, or the plant's only model instance with degrees of freedom.

    Raises:
        ConfigError: several candidates (``who`` names the caller).
    """
    if model_instance is not None:
        return model_instance
    candidates = [
        ModelInstanceIndex(i)
        for i in range(plant.num_model_instances())
        if plant.num_velocities(ModelInstanceIndex(i)) > 0
    ]
    if len(candidates) != 1:
        raise ConfigError(
            f"{who}: the plant has several model instances with degrees of freedom; "
            "pass model_instance="
        )
    return candidates[0]


# How far a ground contact frame's z axis may lean from the ground normal in the standing
# posture [deg]: the contact model's rows (30)-(32) take z as the normal, and a foot
# frame tilted by a lower leg's angle (Solo12's calves: 38 deg) points the friction
# pyramid and f_min sideways (the robot collapsed). 5 deg is the tilt a re-acquired
# contact may have (``contact_reacquire_tilt``).
MAX_CONTACT_TILT_DEG = 5.0


def stand_on_ground(
    plant: MultibodyPlant,
    instance: ModelInstanceIndex,
    base_body: str,
    joints: dict[str, float],
    contact_frames: list[str],
    upright_frames: list[str] | None = None,
) -> RigidTransform:
    """Set the finalized plant's default state: ``joints`` at their angles [rad] (the
    others at their defaults), the base upright and placed so that the lowest contact
    frame lies on z = 0 and the world origin below the contact frames' mean.

    The frames the robot stands on (``upright_frames``, default ``contact_frames``) must
    have their z axis within ``MAX_CONTACT_TILT_DEG`` of the ground normal in that
    posture; a frame that leans more is refused naming it, its tilt and the
    ``ContactSite.rpy`` that would align it (for a frame ``load_robot`` adds).

    Returns:
        The base body's pose X_WB.

    Raises:
        ConfigError: a plant not finalized, an unknown base body (or one that is not the
            floating base), no or unknown contact frames, an unknown joint, a joint that
            is not revolute, an angle that is not finite or outside the joint's limits.
    """
    if not plant.is_finalized():
        raise ConfigError("stand_on_ground: finalize the plant first")
    if not plant.HasBodyNamed(base_body, instance):
        raise ConfigError(f"stand_on_ground: the robot has no body '{base_body}'")
    if not plant.GetBodyByName(base_body, instance).is_floating_base_body():
        raise ConfigError(f"stand_on_ground: '{base_body}' is not the robot's floating base")
    if not contact_frames:
        raise ConfigError("stand_on_ground: no contact frames to stand on")
    for f in contact_frames:
        if not plant.HasFrameNamed(f, instance):
            raise ConfigError(f"stand_on_ground: the robot has no frame '{f}'")
    set_default_angles(plant, instance, joints)
    base = plant.GetBodyByName(base_body, instance)
    plant.SetDefaultFloatingBaseBodyPose(base, RigidTransform())
    ctx = plant.CreateDefaultContext()
    p = np.array(
        [
            plant.GetFrameByName(f, instance).CalcPoseInWorld(ctx).translation()
            for f in contact_frames
        ]
    )
    mid = p.mean(axis=0)
    X_WB = RigidTransform([-mid[0], -mid[1], -p[:, 2].min()])
    plant.SetDefaultFloatingBaseBodyPose(base, X_WB)
    for f in contact_frames if upright_frames is None else upright_frames:
        frame = plant.GetFrameByName(f, instance)
        R_WF = frame.CalcPoseInWorld(ctx).rotation().matrix()
        tilt = math.degrees(math.acos(min(1.0, max(-1.0, R_WF[2, 2]))))
        if tilt > MAX_CONTACT_TILT_DEG:
            # The same frame turned to have z up, keeping its heading, in its body.
            yaw = math.atan2(R_WF[1, 0], R_WF[0, 0])
            R_WBody = frame.body().body_frame().CalcPoseInWorld(ctx).rotation()
            R_BF = R_WBody.inverse() @ RotationMatrix.MakeZRotation(yaw)
            rpy = ", ".join(f"{v:.4g}" for v in RollPitchYaw(R_BF).vector())
            raise ConfigError(
                f"stand_on_ground: contact frame '{f}' leans {tilt:.1f} deg from the ground "
                f"normal in the standing posture (at most {MAX_CONTACT_TILT_DEG:g}); its z "
                f"axis must point up: rpy [{rpy}] on its ContactSite (with body "
                f"'{frame.body().name()}') aligns it"
            )
    return X_WB


def example_robot_data() -> str:
    """The share directory of the ``example-robot-data`` package (its ``robots/``
    folder holds the URDFs; ``package://example-robot-data/`` points here).

    Raises:
        ConfigError: the package is not installed.
    """
    import sys  # noqa: PLC0415

    for entry in sys.path:
        path = os.path.join(entry, "cmeel.prefix", "share", "example-robot-data")
        if os.path.isdir(os.path.join(path, "robots")):
            return path
    raise ConfigError(
        "example-robot-data is not installed (pip install example-robot-data, or the "
        "project's test extra)"
    )
