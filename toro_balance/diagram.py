"""Build Drake Diagrams from a Scenario; compose the balancer into your own diagram."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml
from pydrake.geometry import AddContactMaterial, Box, Meshcat, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import PackageMap, Parser
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, ModelInstanceIndex, PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LogVectorOutput,
    TrajectorySource,
    VectorLogSink,
)
from pydrake.trajectories import PiecewisePolynomial

from .config import ConfigError, PostureConfig, Scenario, SceneConfig, StepConfig
from .resources import TORO_URL, register_package
from .scenes import add_scene_objects, finalize_scene
from .systems.disturbances import PushSchedule
from .systems.monitor import ContactMonitor
from .systems.planner import BalancePlanner, InitialPose, initial_pose_of
from .systems.sampling import TickSampler

# Friction coefficient of the robot's own collision geometry (model file). Drake
# combines two coefficients as 2 m1 m2 / (m1 + m2); the ground gets what makes the
# combination equal to the scenario's ground_friction.
ROBOT_FRICTION = 1.0
TORO_CONTACT_BODIES = ["r_sole_plate", "l_sole_plate", "r_hand", "l_hand"]
# The ankle force/torque sensors (weld joints) by end effector, in the sensors' order.
TORO_ANKLE_FT = {"r_foot": "r_ankle_ft_weld", "l_foot": "l_ankle_ft_weld"}


def add_toro(plant: MultibodyPlant, name: str = "toro") -> ModelInstanceIndex:
    """Parse the TORO model into ``plant`` (before Finalize)."""
    parser = Parser(plant)
    register_package(parser.package_map())
    parser.SetAutoRenaming(True)
    (robot,) = parser.AddModelsFromUrl(TORO_URL)
    if name != "toro":
        plant.RenameModelInstance(robot, name)
    return robot


def _combined_partner(mu: float) -> float:
    if not 0 < mu < 2 * ROBOT_FRICTION:
        raise ConfigError(f"'scene.ground_friction': must be in (0, {2 * ROBOT_FRICTION})")
    return mu * ROBOT_FRICTION / (2 * ROBOT_FRICTION - mu)


def add_ground(
    plant: MultibodyPlant, scene: SceneConfig, soles: dict[str, RigidTransform] | None = None
) -> None:
    """The floor's top face is z = 0: a rigid floor, or gym mats (a compliant floor);
    with ``scene.step`` enabled, a block of the floor's material under that sole
    (``soles``: the nominal sole poses), its top face at ``scene.step.height``."""
    mu = _combined_partner(scene.ground_friction)
    props = ProximityProperties()
    mats = scene.ground == "mats"
    # Series springs: k_robot k_ground / (k_robot + k_ground); the soles' own stiffness
    # is 1e6 N/m, so a ground stiffness far below it sets the combined value.
    AddContactMaterial(
        dissipation=scene.mats_dissipation if mats else 5.0,
        point_stiffness=scene.mats_stiffness if mats else scene.ground_stiffness,
        friction=CoulombFriction(mu, mu),
        properties=props,
    )
    props.AddProperty("material", "relaxation_time", 0.02 if mats else 0.002)
    # A thick box rather than a HalfSpace: Drake's deformable pipeline warns on half spaces.
    X = RigidTransform([0.0, 0.0, -0.25])
    plant.RegisterCollisionGeometry(plant.world_body(), X, Box(20.0, 20.0, 0.5), "ground", props)
    color = np.array([0.2, 0.35, 0.6, 1.0]) if mats else np.array([0.55, 0.55, 0.5, 1.0])
    size = (2.0, 2.0, 0.24) if mats else (6.0, 6.0, 0.01)
    plant.RegisterVisualGeometry(
        plant.world_body(), RigidTransform([0, 0, -size[2] / 2]), Box(*size), "ground_visual", color
    )
    if scene.step.enabled and soles is not None:
        h = scene.step.height
        p = soles[scene.step.foot].translation()
        # 40 x 24 cm: the sole (20 x 9 cm, its centre 3 cm ahead of the frame) with margin.
        X_step = RigidTransform([p[0] + 0.03, p[1], 0.5 * h])
        step = Box(0.40, 0.24, h)
        plant.RegisterCollisionGeometry(plant.world_body(), X_step, step, "step", props)
        plant.RegisterVisualGeometry(
            plant.world_body(), X_step, step, "step_visual", np.array([0.45, 0.4, 0.35, 1.0])
        )


def nominal_kinematics(
    posture: PostureConfig, step: StepConfig | None = None
) -> tuple[RigidTransform, dict[str, RigidTransform]]:
    """Pelvis pose and frame poses of TORO standing in ``posture`` (a scratch plant)."""
    scratch = MultibodyPlant(time_step=0.0)
    robot = add_toro(scratch)
    scratch.Finalize()
    X_WP = set_standing_posture(scratch, robot, posture, step)
    ctx = scratch.CreateDefaultContext()
    names = ["r_hand_contact", "l_hand_contact", "r_hand", "l_hand", "r_sole", "l_sole"]
    return X_WP, {n: scratch.GetFrameByName(n).CalcPoseInWorld(ctx) for n in names}


def _sole_heights(plant: MultibodyPlant, robot: ModelInstanceIndex) -> dict[str, np.ndarray]:
    ctx = plant.CreateDefaultContext()
    return {
        f: plant.GetFrameByName(f, robot).CalcPoseInWorld(ctx).translation()
        for f in ("r_sole", "l_sole")
    }


def _raise_sole(plant: MultibodyPlant, robot: ModelInstanceIndex, sole: str, height: float) -> None:
    """Bend the leg of ``sole`` (hip pitch -d/2, knee +d, ankle pitch -d/2: the sole keeps
    its orientation) until that sole is ``height`` above the other one (bisection)."""
    side = sole[0]
    other = "r_sole" if sole == "l_sole" else "l_sole"
    joints = [
        plant.GetJointByName(f"{side}_{j}", robot) for j in ("hip_pitch", "knee", "ankle_pitch")
    ]
    base = [j.get_default_angle() for j in joints]

    def rise(d: float) -> float:
        for j, a, w in zip(joints, base, (-0.5, 1.0, -0.5), strict=True):
            j.set_default_angle(a + w * d)
        z = _sole_heights(plant, robot)
        return float(z[sole][2] - z[other][2])

    lo, hi = 0.0, 0.8
    if rise(hi) < height:
        raise ConfigError(f"'scene.step.height': {height} m is more than the leg can bend for")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if rise(mid) < height:
            lo = mid
        else:
            hi = mid
    rise(hi)


def set_standing_posture(
    plant: MultibodyPlant,
    robot: ModelInstanceIndex,
    posture: PostureConfig,
    step: StepConfig | None = None,
) -> RigidTransform:
    """Set the plant's default state to ``posture`` with both soles on z = 0, or, with an
    enabled ``step``, one sole ``step.height`` higher (on the step) by bending its leg.

    The pelvis is placed upright, its height chosen so the lower sole touches the
    ground, and horizontally so the world origin lies midway between the soles.

    Returns:
        X_WP, the pelvis pose.
    """
    from .loading import set_default_angles  # noqa: PLC0415

    set_default_angles(plant, robot, posture.joints)
    if step is not None and step.enabled:
        _raise_sole(plant, robot, step.foot, step.height)
    pelvis = plant.GetBodyByName("pelvis", robot)
    soles = list(_sole_heights(plant, robot).values())
    mid = 0.5 * (soles[0] + soles[1])
    X_WP = RigidTransform([-mid[0], -mid[1], -min(s[2] for s in soles)])
    plant.SetDefaultFloatingBaseBodyPose(pelvis, X_WP)
    return X_WP


def make_toro_controller_plant(plant: MultibodyPlant, robot: ModelInstanceIndex) -> MultibodyPlant:
    """The controller's own model of TORO: a plant holding only the robot, with the same
    default state as ``robot`` in the simulated ``plant``."""
    ctrl = MultibodyPlant(time_step=0.0)
    add_toro(ctrl)
    ctrl.Finalize()
    ctrl.SetDefaultPositions(plant.GetDefaultPositions(robot))
    return ctrl


def _add_controller_stack(builder, plant, robot, scenario: Scenario, planner, init):
    """Sensors -> BaseStateEstimator -> MultiContactBalancer -> plant, for TORO."""
    from .systems.balancer import AddBalancingController
    from .systems.estimator import BaseStateEstimator
    from .systems.sensors import (
        AnkleForceTorque,
        ContactLoads,
        ContactLoadSensor,
        Imu,
        JointEncoders,
    )

    cfg = scenario.controller.balancer
    ctrl_plant = make_toro_controller_plant(plant, robot)
    use_estimator = scenario.estimator.enabled
    ports = AddBalancingController(
        builder,
        plant,
        cfg,
        model_instance=robot,
        controller_plant=ctrl_plant,
        planner=planner,
        connect_state=not use_estimator,
    )
    se = scenario.sensors
    ft = builder.AddNamedSystem(
        "ankle_ft",
        AnkleForceTorque(plant, list(TORO_ANKLE_FT.values()), se.ft, se.seed, se.period),
    )
    builder.Connect(plant.get_reaction_forces_output_port(), ft.GetInputPort("reaction_forces"))
    sensor_ports = {"ft": ft.GetOutputPort("wrenches")}
    estimator = None
    if use_estimator:
        imu = builder.AddNamedSystem("imu", Imu(plant, "imu", se.imu, se.seed, se.period))
        joints = ports.balancer.model.joint_names()
        enc = builder.AddNamedSystem(
            "encoders", JointEncoders(plant, joints, se.encoders, se.seed, se.period, robot)
        )
        builder.Connect(plant.get_state_output_port(), imu.GetInputPort("plant_state"))
        builder.Connect(plant.get_state_output_port(), enc.GetInputPort("plant_state"))
        estimator = builder.AddNamedSystem(
            "estimator",
            BaseStateEstimator(
                ctrl_plant,
                scenario.estimator,
                [e.frame for e in cfg.end_effectors],
                init.X_WE,
                cfg.base_body,
                "imu",
                se.period,
                model=ports.balancer.model,
            ),
        )
        builder.Connect(enc.GetOutputPort("joint_state"), estimator.GetInputPort("joint_state"))
        builder.Connect(imu.GetOutputPort("imu"), estimator.GetInputPort("imu"))
        builder.Connect(
            planner.GetOutputPort("contact_weights"), estimator.GetInputPort("contact_weights")
        )
        builder.Connect(estimator.GetOutputPort("estimated_state"), ports.estimated_state)
        builder.Connect(
            ports.balancer.GetOutputPort("contact_lost"), estimator.GetInputPort("contact_lost")
        )
        sensor_ports.update(
            imu=imu.GetOutputPort("imu"), joint_state=enc.GetOutputPort("joint_state")
        )
    # The ankle F/T's normal load per contact: for the estimator's load weighting, the
    # planner's touch-downs and the balancer's re-acquisition.
    names = [e.name for e in cfg.end_effectors]
    for k, name in enumerate(se.tactile):
        if name not in names:
            raise ConfigError(
                f"'sensors.tactile[{k}]': unknown end effector '{name}' ({', '.join(names)})"
            )
    for k, sched in enumerate(scenario.planner.end_effectors):
        if sched.touchdowns and sched.name not in TORO_ANKLE_FT and sched.name not in se.tactile:
            raise ConfigError(
                f"'planner.end_effectors[{k}].touchdowns': no F/T sensor measures "
                f"{sched.name}'s load on TORO (the ankles' do: {', '.join(TORO_ANKLE_FT)}; "
                "a simulated tactile pad can: sensors.tactile)"
            )
    sensor_of = {names.index(f): j for j, f in enumerate(TORO_ANKLE_FT) if f in names}
    tactile = [names.index(f) for f in se.tactile if names.index(f) not in sensor_of]
    loads = builder.AddNamedSystem(
        "contact_loads", ContactLoads(len(names), sensor_of, len(TORO_ANKLE_FT), tactile)
    )
    builder.Connect(ft.GetOutputPort("wrenches"), loads.GetInputPort("wrenches"))
    if tactile:
        pads = builder.AddNamedSystem(
            "tactile",
            ContactLoadSensor(
                plant, robot, [e.frame for e in cfg.end_effectors], se.ft, se.seed + 1, se.period
            ),
        )
        builder.Connect(plant.get_state_output_port(), pads.GetInputPort("plant_state"))
        builder.Connect(
            plant.get_contact_results_output_port(), pads.GetInputPort("contact_results")
        )
        builder.Connect(pads.GetOutputPort("contact_loads"), loads.GetInputPort("tactile_loads"))
    if estimator is not None:
        builder.Connect(
            loads.GetOutputPort("contact_loads"), estimator.GetInputPort("contact_loads")
        )
    sensor_ports["contact_loads"] = loads.GetOutputPort("contact_loads")
    return ports.balancer, estimator, sensor_ports


@dataclass
class Station:
    """A built scenario: the Diagram and named handles into it."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: Any
    robot: ModelInstanceIndex
    planner: BalancePlanner
    balancer: Any | None
    monitor: ContactMonitor
    estimator: Any | None = None
    robot_plant: MultibodyPlant | None = None  # TORO alone: the logs' "state" is its state
    scene: Any | None = None
    loggers: dict[str, VectorLogSink] = field(default_factory=dict)
    ee_names: list[str] = field(default_factory=list)
    ee_frames: list[str] = field(default_factory=list)
    initial: InitialPose | None = None
    X_WP0: RigidTransform | None = None
    scenario: Scenario | None = None
    meshcat: Meshcat | None = None
    base_body: str = ""  # the floating base (falls are judged by its height)
    notes: list[str] = field(default_factory=list)  # what loading the model changed


def _servo_joints(scenario: Scenario) -> list[str]:
    c = scenario.controller
    return list(c.balancer.servo_joints) if c.type == "balancer" else []


@dataclass
class _Robot:
    """What a robot's part of the station hands the shared rest (:func:`_finish`)."""

    builder: DiagramBuilder
    plant: MultibodyPlant
    scene_graph: Any
    robot: ModelInstanceIndex
    robot_plant: MultibodyPlant  # the robot alone: the logs' "state" is its state
    planner: BalancePlanner
    balancer: Any | None
    estimator: Any | None
    ft: Any | None  # the F/T or contact-load output the estimator reads (logged) ...
    ft_log: str  # ... under this name
    ee_cfg: list  # the balancer's end effectors (empty under the joint PD)
    ee_names: list[str]
    ee_frames: list[str]
    init: InitialPose
    X_WB0: RigidTransform
    base_body: str
    contact_bodies: list[str]  # the bodies allowed to touch the world
    grasped: list[int] = field(default_factory=list)
    scene: Any | None = None
    notes: list[str] = field(default_factory=list)
    loads: Any | None = None  # the measured normal load per end effector (touch-downs)


def MakeStation(
    scenario: Scenario, meshcat: Meshcat | None = None, interactive: bool = False
) -> Station:
    """Build the Diagram of ``scenario``: plant + scene graph, the robot in its posture on
    the ground, planner, controller (balancer or the joint-PD baseline), pushes,
    contact monitor and loggers.

    The robot is TORO (:func:`_toro`) unless the scenario's ``robot.model`` names
    another (:func:`_described`): its model loaded for balancing, its balancer from its
    settings or derived from the plant, the generic sensors and the estimator.

    With ``meshcat``: the robot and measured contact forces (Drake's default
    visualization) and the balancer's layers (``systems/visualization.py``). With
    ``interactive`` as well: CoM offset sliders and a push button on the page.

    Raises:
        ConfigError: for scenario values that only the model can check (joint names...).
    """
    interactive = interactive and meshcat is not None
    bal = scenario.controller.balancer
    if not scenario.robot.model and not (bal.base_body and bal.end_effectors):
        raise ConfigError(
            "MakeStation: the scenario names no robot (no robot.model, and no balancer "
            "base body or end effectors): build it with load_scenario(FILE) or "
            "scenario_from_data({...}), which add TORO's settings, or name robot.model"
        )
    try:
        parts = (_described if scenario.robot.model else _toro)(scenario, interactive)
        return _finish(parts, scenario, meshcat, interactive)
    except ConfigError as e:
        msg = str(e)
        if msg.startswith("balancer: '"):  # (the balancer's own key, in the scenario)
            msg = "'controller.balancer." + msg[len("balancer: '") :]
        blame = getattr(scenario, "blame", None)  # (where the key came from: load_scenario)
        if blame is not None and msg.startswith("'"):
            raise blame(ConfigError(msg)) from None
        raise ConfigError(msg) from None


build_diagram = MakeStation


def _plant_pd(
    builder: DiagramBuilder, plant: MultibodyPlant, robot: Any, joint_pd: bool, servos: bool
) -> None:
    """The plant's PD actuators hold the default posture (desired state: the default
    positions, zero velocity) for the joint-PD baseline (whose feed-forward torque is
    then zero) or the servo joints; nothing otherwise."""
    if not (joint_pd or servos):
        return
    q0 = plant.GetDefaultPositions()
    act = [plant.get_joint_actuator(i).joint() for i in plant.GetJointActuatorIndices(robot)]
    xd = np.array([q0[j.position_start()] for j in act] + [0.0] * len(act))
    src = builder.AddNamedSystem("posture", ConstantVectorSource(xd))
    builder.Connect(src.get_output_port(), plant.get_desired_state_input_port(robot))
    if joint_pd:
        zero = builder.AddNamedSystem("zero_torque", ConstantVectorSource(np.zeros(len(act))))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port(robot))


def _joint_pd_gains(plant: MultibodyPlant, robot: Any, gains: PdControllerGains, only=None):
    """PD gains on the robot's actuators (all, or those of the joints named in ``only``)
    before Finalize (indices by instance need Finalize)."""
    for idx in range(plant.num_actuators()):
        actuator = plant.get_mutable_joint_actuator(JointActuatorIndex(idx))
        if actuator.model_instance() == robot and (only is None or actuator.joint().name() in only):
            actuator.set_controller_gains(gains)


def _toro(scenario: Scenario, interactive: bool) -> _Robot:
    """TORO (models/toro) with its scenes, ankle F/T sensors and controller stack."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant, builder)
    robot = add_toro(plant)
    _, frames0 = nominal_kinematics(scenario.posture, scenario.scene.step)
    add_ground(plant, scenario.scene, frames0)
    scene = add_scene_objects(
        plant,
        scenario.scene,
        {k: v for k, v in frames0.items() if k.endswith("_contact")},
        {k: frames0[k] for k in ("r_hand", "l_hand")},
    )
    ctrl = scenario.controller
    if ctrl.type == "joint_pd":
        _joint_pd_gains(plant, robot, PdControllerGains(p=ctrl.joint_pd.kp, d=ctrl.joint_pd.kd))
    else:
        for name in ctrl.balancer.servo_joints:
            if not plant.HasJointActuatorNamed(name, robot):
                raise ConfigError(f"'controller.balancer.servo_joints': no actuator '{name}'")
            plant.get_mutable_joint_actuator(
                plant.GetJointActuatorByName(name, robot).index()
            ).set_controller_gains(
                PdControllerGains(p=ctrl.balancer.servo_kp, d=ctrl.balancer.servo_kd)
            )
    plant.Finalize()
    X_WP0 = set_standing_posture(plant, robot, scenario.posture, scenario.scene.step)
    finalize_scene(plant, scene_graph, robot, scene)
    robot_plant = make_toro_controller_plant(plant, robot)

    ee_cfg = ctrl.balancer.end_effectors
    ee_names = [e.name for e in ee_cfg]
    ee_frames = [e.frame for e in ee_cfg]
    for i, f in enumerate(ee_frames):
        if not plant.HasFrameNamed(f, robot):
            raise ConfigError(f"'controller.balancer.end_effectors[{i}].frame': no frame '{f}'")
    init = initial_pose_of(plant, robot, ee_frames, ctrl.balancer.base_body)
    planner = builder.AddNamedSystem(
        "planner",
        BalancePlanner(
            scenario.planner,
            init,
            [e.balance for e in ee_cfg],
            ee_names,
            com_offset_input=interactive,
            period=ctrl.balancer.control_period,
        ),
    )
    _plant_pd(builder, plant, robot, ctrl.type == "joint_pd", bool(_servo_joints(scenario)))
    balancer = estimator = None
    sensor_ports: dict = {}
    if ctrl.type != "joint_pd":
        balancer, estimator, sensor_ports = _add_controller_stack(
            builder, plant, robot, scenario, planner, init
        )

    bar_cfg = scenario.scene.support_bar
    if scene.bar is not None and bar_cfg.release_time >= 0:
        # The support gives way: the bar's slide is driven away from the hand.
        t0, d = bar_cfg.release_time, bar_cfg.release_distance
        t1 = t0 + d / bar_cfg.release_speed
        traj = PiecewisePolynomial.FirstOrderHold(  # (position, velocity 0: PD damping)
            [0.0, max(t0, 1e-6), t1, t1 + 1.0], np.array([[0.0, 0.0, d, d], [0.0] * 4])
        )
        release = builder.AddNamedSystem("bar_release", TrajectorySource(traj))
        builder.Connect(release.get_output_port(), plant.get_desired_state_input_port(scene.bar))
    # The box is held by weld constraints: the hands' wrenches come from their welds.
    grasped = []
    if scene.box is not None:  # the welds hold the bodies r_hand and l_hand
        grasped = [
            i
            for i, f in enumerate(ee_frames)
            if plant.GetFrameByName(f, robot).body().name() in ("r_hand", "l_hand")
        ]
    return _Robot(
        builder=builder,
        plant=plant,
        scene_graph=scene_graph,
        robot=robot,
        robot_plant=robot_plant,
        planner=planner,
        balancer=balancer,
        estimator=estimator,
        ft=sensor_ports.get("ft"),
        ft_log="ankle_ft",
        loads=sensor_ports.get("contact_loads"),
        ee_cfg=ee_cfg,
        ee_names=ee_names,
        ee_frames=ee_frames,
        init=init,
        X_WB0=X_WP0,
        base_body=ctrl.balancer.base_body,
        contact_bodies=TORO_CONTACT_BODIES,
        grasped=grasped,
        scene=scene,
    )


def _described(scenario: Scenario, interactive: bool) -> _Robot:
    """A robot described by the scenario's ``robot`` section (``load_robot``)."""
    from .loading import load_robot, stand_on_ground  # noqa: PLC0415
    from .systems.balancer import AddBalancingController  # noqa: PLC0415
    from .systems.estimator import AddBaseStateEstimator  # noqa: PLC0415
    from .systems.sensors import AddSensors  # noqa: PLC0415

    r = scenario.robot
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant, builder)
    model, packages = _model_file(scenario)
    loaded = load_robot(plant, model, r.contacts, packages=packages)
    robot = loaded.instance
    add_ground(plant, scenario.scene)
    ctrl = scenario.controller
    # The servo joints: the settings file's, or for a derived balancer the robot's.
    servo: list[str] = []
    if ctrl.type == "balancer":
        servo = ctrl.balancer.servo_joints if r.settings else r.servo_joints
    if ctrl.type == "joint_pd":
        _joint_pd_gains(plant, robot, PdControllerGains(p=ctrl.joint_pd.kp, d=ctrl.joint_pd.kd))
    elif servo:
        gains = PdControllerGains(p=ctrl.balancer.servo_kp, d=ctrl.balancer.servo_kd)
        _joint_pd_gains(plant, robot, gains, set(servo))
    plant.Finalize()
    frames = [c.frame for c in r.contacts]
    if not plant.HasBodyNamed(r.base_body, robot):
        raise ConfigError(f"'robot.base_body': the model has no body '{r.base_body}'")
    if not plant.HasFrameNamed(r.imu_frame, robot):
        raise ConfigError(f"'robot.imu_frame': the model has no frame '{r.imu_frame}'")
    X_WB0 = stand_on_ground(
        plant, robot, r.base_body, scenario.posture.joints, frames,
        [c.frame for c in r.contacts if c.balancing],
    )  # fmt: skip
    cfg = _described_balancer(scenario, plant, robot) if ctrl.type == "balancer" else None
    ee_cfg = [] if cfg is None else cfg.end_effectors
    ee_names = [c.name for c in r.contacts] if cfg is None else [e.name for e in ee_cfg]
    ee_frames = frames if cfg is None else [e.frame for e in ee_cfg]
    init = initial_pose_of(plant, robot, ee_frames, r.base_body)
    balance = [[1.0] * 6 if c.balancing else [0.0] * 6 for c in r.contacts]
    planner = builder.AddNamedSystem(
        "planner",
        BalancePlanner(
            scenario.planner,
            init,
            balance if cfg is None else [e.balance for e in ee_cfg],
            ee_names,
            com_offset_input=interactive,
            period=cfg.control_period if cfg is not None else 0.001,
        ),
    )
    _plant_pd(builder, plant, robot, ctrl.type == "joint_pd", bool(servo))
    balancer = estimator = loads = None
    if ctrl.type != "joint_pd":
        use_estimator = scenario.estimator.enabled
        ports = AddBalancingController(
            builder, plant, cfg, model_instance=robot, planner=planner,
            connect_state=not use_estimator,
        )  # fmt: skip
        balancer = ports.balancer
        if use_estimator:
            sensors = AddSensors(
                builder, plant, robot, balancer.model.joint_names(), r.imu_frame,
                scenario.sensors, contact_frames=ee_frames,
            )  # fmt: skip
            estimator = AddBaseStateEstimator(builder, ports, sensors, scenario.estimator)
            loads = sensors.contact_loads_output
    return _Robot(
        builder=builder,
        plant=plant,
        scene_graph=scene_graph,
        robot=robot,
        robot_plant=plant,
        planner=planner,
        balancer=balancer,
        estimator=estimator,
        ft=loads,
        ft_log="contact_loads",
        loads=loads,
        ee_cfg=ee_cfg,
        ee_names=ee_names,
        ee_frames=ee_frames,
        init=init,
        X_WB0=X_WB0,
        base_body=r.base_body,
        contact_bodies=sorted({plant.GetFrameByName(f, robot).body().name() for f in ee_frames}),
        notes=loaded.notes,
    )


def _finish(p: _Robot, scenario: Scenario, meshcat: Meshcat | None, interactive: bool) -> Station:
    """What every station has: pushes (and the page's commands), the contact monitor,
    the loggers and the visualization."""
    builder, plant, robot, planner = p.builder, p.plant, p.robot, p.planner
    if planner.has_touchdowns:
        names = [e.name for e in scenario.planner.end_effectors if e.touchdowns]
        if p.loads is None:
            raise ConfigError(
                f"'planner.end_effectors': the touch-downs of {', '.join(names)} need measured "
                "contact loads (the balancer with its F/T sensors; with a described robot, "
                "the estimator's sensors)"
            )
        builder.Connect(p.loads, planner.GetInputPort("contact_loads"))
    if p.balancer is not None and p.loads is not None:  # (re-acquisition of lost contacts)
        loads_in = p.balancer.GetInputPort("contact_loads")
        if not builder.IsConnectedOrExported(loads_in):
            builder.Connect(p.loads, loads_in)
    # Without pushes (and not interactive) there is no push system: the plant's
    # applied-force input stays unconnected (no force), and no output is evaluated per step.
    if interactive or scenario.disturbances.pushes:
        at_base = [
            dataclasses.replace(push, body=push.body or p.base_body)
            for push in scenario.disturbances.pushes
        ]
        pushes = builder.AddNamedSystem("pushes", PushSchedule(plant, at_base))
    if interactive:
        from pydrake.multibody.plant import ExternallyAppliedSpatialForceMultiplexer

        from .systems.visualization import MeshcatCommands

        commands = builder.AddNamedSystem(
            "meshcat_commands",
            MeshcatCommands(meshcat, plant.GetBodyByName(p.base_body, robot).index()),
        )
        mux = builder.AddNamedSystem("push_mux", ExternallyAppliedSpatialForceMultiplexer(2))
        builder.Connect(pushes.get_output_port(), mux.get_input_port(0))
        builder.Connect(commands.GetOutputPort("applied_spatial_force"), mux.get_input_port(1))
        builder.Connect(mux.get_output_port(), plant.get_applied_spatial_force_input_port())
        builder.Connect(commands.GetOutputPort("com_offset"), planner.GetInputPort("com_offset"))
    elif scenario.disturbances.pushes:
        builder.Connect(pushes.get_output_port(), plant.get_applied_spatial_force_input_port())

    monitor = builder.AddNamedSystem(
        "contact_monitor",
        ContactMonitor(
            plant, robot, p.ee_frames, p.contact_bodies, grasped=p.grasped, base_body=p.base_body
        ),
    )
    builder.Connect(plant.get_state_output_port(), monitor.GetInputPort("plant_state"))
    if p.grasped:
        builder.Connect(
            plant.get_reaction_forces_output_port(), monitor.GetInputPort("reaction_forces")
        )
    builder.Connect(
        plant.get_contact_results_output_port(), monitor.GetInputPort("contact_results")
    )

    dt = scenario.analysis.log_period
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(robot), builder, dt),
        "actuation": LogVectorOutput(plant.get_net_actuation_output_port(robot), builder, dt),
        "reference": LogVectorOutput(planner.GetOutputPort("reference"), builder, dt),
        "contact_wrenches": LogVectorOutput(monitor.GetOutputPort("contact_wrenches"), builder, dt),
        "illegal_contact": LogVectorOutput(monitor.GetOutputPort("illegal_contact"), builder, dt),
        # (the fall criteria's signals: at 50 Hz at most, enough for their 0.2 s holds)
        "support": LogVectorOutput(monitor.GetOutputPort("support"), builder, max(dt, 0.02)),
    }
    # The estimate and the F/T readings are what the controller's tick evaluates; where
    # the plant steps with the tick and the log period is a whole number of ticks they
    # are logged as the tick computed them (TickSampler), not evaluated again.
    tick = scenario.controller.balancer.control_period
    steps = dt / tick
    sampled = abs(scenario.plant.time_step - tick) < 1e-12 and abs(steps - round(steps)) < 1e-9

    def log_tick_signal(port):
        if not sampled:
            return LogVectorOutput(port, builder, dt)
        hold = builder.AddSystem(TickSampler(port.size(), dt, tick))
        builder.Connect(port, hold.get_input_port())
        return LogVectorOutput(hold.get_output_port(), builder, dt)

    if p.estimator is not None:
        loggers["estimated_state"] = log_tick_signal(p.estimator.GetOutputPort("estimated_state"))
    if p.ft is not None:
        loggers["ankle_ft" if not scenario.robot.model else "contact_loads"] = log_tick_signal(p.ft)
    if p.balancer is not None:
        loggers["wrench_command"] = LogVectorOutput(
            p.balancer.GetOutputPort("contact_wrench_command"), builder, dt
        )
        loggers["diagnostics"] = LogVectorOutput(
            p.balancer.GetOutputPort("diagnostics"), builder, dt
        )
        loggers["contact_lost"] = LogVectorOutput(
            p.balancer.GetOutputPort("contact_lost"), builder, dt
        )

    if meshcat is not None:
        from .systems.visualization import BalanceVisualizer, add_robot_visualization

        add_robot_visualization(builder, plant, meshcat, p.base_body)
        if p.balancer is not None:
            vis = builder.AddNamedSystem(
                "balance_visualizer", BalanceVisualizer(meshcat, p.robot_plant, p.ee_cfg)
            )
            builder.Connect(plant.get_state_output_port(robot), vis.GetInputPort("robot_state"))
            builder.Connect(planner.GetOutputPort("reference"), vis.GetInputPort("reference"))
            builder.Connect(
                p.balancer.GetOutputPort("contact_wrench_command"),
                vis.GetInputPort("contact_wrench_command"),
            )
            builder.Connect(
                planner.GetOutputPort("task_assignment"), vis.GetInputPort("task_assignment")
            )

    diagram = builder.Build()
    diagram.set_name(f"toro_balance[{scenario.description or 'scenario'}]")
    return Station(
        diagram=diagram,
        plant=plant,
        scene_graph=p.scene_graph,
        robot=robot,
        planner=planner,
        balancer=p.balancer,
        monitor=monitor,
        estimator=p.estimator,
        robot_plant=p.robot_plant,
        scene=p.scene,
        loggers=loggers,
        ee_names=p.ee_names,
        ee_frames=p.ee_frames,
        initial=p.init,
        X_WP0=p.X_WB0,
        scenario=scenario,
        meshcat=meshcat,
        base_body=p.base_body,
        notes=p.notes,
    )


# ----------------------------------------------------------------------------- any robot
def _model_file(scenario: Scenario) -> tuple[str, dict[str, str]]:
    """The described robot's model file and its package map entries."""
    from .loading import example_robot_data  # noqa: PLC0415

    r = scenario.robot
    base = getattr(scenario, "source_dir", ".")
    packages = {
        name: where if os.path.isabs(where) else os.path.join(base, where)
        for name, where in r.packages.items()
    }
    if "example-robot-data" not in packages:
        try:
            packages["example-robot-data"] = example_robot_data()
        except ConfigError:
            pass
    model = r.model
    if model.startswith("package://"):
        pm = PackageMap()
        for name, where in packages.items():
            pm.Add(name, where)
        try:
            model = pm.ResolveUrl(model)
        except RuntimeError as e:
            raise ConfigError(f"'robot.model': {str(e).splitlines()[0]}") from None
    elif not os.path.isabs(model):
        model = os.path.join(base, model)
    return model, packages


def _described_balancer(scenario: Scenario, plant: MultibodyPlant, robot: ModelInstanceIndex):
    """The balancer config of a described robot: the settings' (already merged into the
    scenario), or without a settings file the derived one with the scenario's own
    ``controller.balancer`` keys on top."""
    from pydrake.common.yaml import yaml_load_typed  # noqa: PLC0415

    from .config import BalancerConfig, _merged, validate_balancer  # noqa: PLC0415
    from .gains import derive_balancer_config  # noqa: PLC0415

    r = scenario.robot
    if r.settings:
        cfg = scenario.controller.balancer
    else:
        derived = derive_balancer_config(
            plant, r.base_body, r.contacts, model_instance=robot, servo_joints=r.servo_joints
        )
        raw = (getattr(scenario, "source_data", {}) or {}).get("controller", {}) or {}
        over = raw.get("balancer", {}) or {}
        data = _merged(dataclasses.asdict(derived), over, BalancerConfig)
        cfg = yaml_load_typed(schema=BalancerConfig, data=yaml.safe_dump(data))
        if scenario.controller.feedforward is not None:
            cfg.feedforward = scenario.controller.feedforward
        scenario.controller.balancer = cfg
    validate_balancer(cfg, "controller.balancer")
    return cfg
