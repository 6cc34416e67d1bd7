"""Typed configuration: every system's config and the Scenario, loaded with Drake's YAML.

Defaults are the paper's (Henze, Roa, Ott 2016): Table 1 for the balancer and Table 2
for the estimator. A scenario file in ``diagrams/`` overrides only what it names;
unknown keys, wrong types and out-of-range values are rejected with a
:class:`ConfigError` naming the dotted key (see :func:`load_scenario`).
"""

import dataclasses as dc
import math
import re
import types
import typing
from pathlib import Path
from typing import Any

import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.multibody.plant import MultibodyPlantConfig

from .errors import ConfigError

CONTACT_TYPES = ("rectangle", "point")


def _vec(*x: float) -> Any:
    return dc.field(default_factory=lambda: list(x))


# ----------------------------------------------------------------------------- balancer
@dc.dataclass
class EndEffectorConfig:
    """One end effector: its contact frame, impedance (20), QP weights and contact model.

    Vectors are per Cartesian DoF in the local contact frame (x, y, z) or the local
    wrench (fx, fy, fz, tx, ty, tz). Defaults: Table 1, feet column.
    """

    name: str = ""
    frame: str = ""
    K: list[float] = _vec(600.0, 600.0, 600.0)  # [N/m] translational stiffness K_i
    D: list[float] = _vec(30.0, 30.0, 30.0)  # [N s/m] D_i
    L: list[float] = _vec(15.0, 15.0, 15.0)  # [N m/rad] rotational stiffness Sigma_i
    B: list[float] = _vec(0.5, 0.5, 0.5)  # [N m s/rad] B_i
    Q_bal: list[float] = _vec(1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0)  # wrench distribution task
    Q_int: list[float] = _vec(1e3, 1e3, 1e3, 1e3, 1e3, 1e3)  # impedance task
    f_min: float = 50.0  # [N] (30)
    mu: float = 0.4  # pyramid coefficient of (31)
    # "rectangle": the CoP rectangle S_i of (32) (cop_x, cop_y) with its yaw rows;
    # "point": a point contact (a foot without a sole, a fingertip, a quadruped's foot):
    # (30) and (31) only, no moment (the rectangle shrunk to the frame origin;
    # cop_x, cop_y and cop_margin do not apply).
    contact: str = "rectangle"
    cop_x: list[float] = _vec(-0.07, 0.13)  # [m] rectangle S_i of (32)
    cop_y: list[float] = _vec(-0.045, 0.045)  # [m]
    torsional_friction: bool = True  # |tz| <= mu r fz rows (an extension, core/contact.py)
    # Default task assignment per local wrench DoF: 1 = balancing, 0 = interaction.
    balance: list[float] = _vec(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    # True: in the impedance task the end effector pushes on nothing fixed (a hand in the
    # air, or holding a free object): the wrench the QP gives it beyond its impedance
    # F_int^ctrl could only accelerate the limb, so (28) holds exactly while it is wholly
    # in the impedance task (weighted BalancerConfig.free_weight while it is blended
    # towards balancing) and is not relaxed for the CoM wrench (29). (Table 1's Q_c = 1e6
    # against Q_int = 1e3 would relax it first: the paper's "choosing the ratio between
    # Q_c and Q_int", section 3.3.) False for one touching a wall or a table.
    free: bool = False


def _hand_defaults() -> EndEffectorConfig:
    """Table 1's hand column: an end effector in the air (interaction, ``free``)."""
    return EndEffectorConfig(
        K=[600.0, 600.0, 600.0],
        D=[10.0, 10.0, 10.0],
        L=[10.0, 10.0, 10.0],
        B=[0.1, 0.1, 0.1],
        Q_bal=[1 / 40, 1 / 40, 1 / 40, 1.0, 1.0, 1.0],
        Q_int=[1e3] * 6,
        f_min=20.0,
        mu=0.4,
        cop_x=[-0.03, 0.03],
        cop_y=[-0.03, 0.03],
        balance=[0.0] * 6,
        free=True,
    )


@dc.dataclass
class BalancerConfig:
    """MultiContactBalancer parameters; defaults are Table 1 of the paper."""

    control_period: float = 0.001  # [s]
    base_body: str = ""  # the floating base body (the paper's hip frame B); required
    K_c: list[float] = _vec(1500.0, 1500.0, 3000.0)  # [N/m]
    D_c: list[float] = _vec(169.0, 102.0, 0.0)  # [N s/m]
    L_c: list[float] = _vec(200.0, 100.0, 100.0)  # [N m/rad] hip rotational stiffness
    B_c: list[float] = _vec(15.0, 17.0, 10.0)  # [N m s/rad]
    Q_c: list[float] = _vec(1e6, 1e6, 1e6, 1e6, 1e6, 1e6)
    # The end effectors, in the order of the balancer's ports (required).
    end_effectors: list[EndEffectorConfig] = dc.field(default_factory=list)
    feedforward: bool = True
    # How C(q, v) v_d is evaluated for mu v_d: "polarization" (exact bilinear form from
    # two bias evaluations) or "bias_at_desired" (C(q, v_d) v_d, one evaluation).
    coriolis_feedforward: str = "polarization"
    qp_solver: str = "daqp"  # "daqp" | "osqp" | "clarabel"
    pinv_damping: float = 0.01  # rho of (36)
    # rho^2 I added to Lambda^-1 in (38); 0 is (38) exactly. The damping keeps the
    # projector well conditioned near a singular arm (with the nominal posture's hanging
    # arms, box_lift's hip error was 0.9 deg with 0.01 and 2.3 deg with 0 - 0.003; in
    # box_lift's own posture both give 0.26 deg).
    null_space_damping: float = 0.01
    # Contact supervision (an extension): a balancing end effector whose estimated
    # position leaves its reference by more than this [m] is declared lost: its
    # assignment blends to interaction within contact_loss_blend_time [s], its desired
    # wrench F^d is dropped, and the CoM reference holds at the CoM's position, moved
    # into the remaining feet's support polygon. 0 disables it.
    contact_loss_distance: float = 0.02
    contact_loss_blend_time: float = 0.05
    contact_loss_polygon_margin: float = 0.03  # [m] inside the (margin-shrunk) rectangles
    # Q_int of (28) for the end effectors marked ``free`` and for contacts declared lost
    # while their assignment blends towards balancing (wholly in the impedance task
    # their wrench is held exactly at F_int^ctrl): far above Q_c, so the QP does not
    # relax (28) to meet (29) (see EndEffectorConfig.free).
    free_weight: float = 1e8
    K_null: float = 20.0  # [N m/rad] (39), on every joint not in K_null_joints
    D_null: float = 2.0  # [N m s/rad], on every joint not in D_null_joints
    # Per-joint null-space gains by joint name (they replace K_null / D_null there).
    # Every joint's pair must be stable at control_period (gains.py): a gain beyond
    # that joint's discrete-time limit is refused with the joint, the value and the limit.
    K_null_joints: dict[str, float] = dc.field(default_factory=dict)
    D_null_joints: dict[str, float] = dc.field(default_factory=dict)
    # Joints driven by position servos in the plant (TORO's neck): the balancer leaves
    # them at zero torque; the plant's PD holds them.
    servo_joints: list[str] = dc.field(default_factory=list)
    servo_kp: float = 20.0  # [N m/rad]
    servo_kd: float = 0.5  # [N m s/rad]
    torque_limit_scale: float = 1.0  # tau_max of (33) = scale * actuator effort limit
    assignment_blend_time: float = 0.5  # [s] a 0 -> 1 change of a task weight takes this long
    max_failed_solves: int = 20  # QP failures reusing the last solution before safe mode
    # Safety margin [m] by which the QP shrinks every contact rectangle of Table 1 on
    # each side (0 = the paper's rectangles). A CoP commanded exactly on the sole's edge
    # leaves no room for the model errors of Remark 5: in simulation a lightly loaded
    # foot then rolls over that edge under a lateral push.
    cop_margin: float = 0.01
    # Model error of the controller's own plant (fault studies): every link mass and
    # inertia scaled by model_mass_scale, the base body's COM moved by model_com_offset
    # [m] (in its frame). 1.0 / zero = the simulated robot's model.
    model_mass_scale: float = 1.0
    model_com_offset: list[float] = _vec(0.0, 0.0, 0.0)
    safe_mode_decay: float = 0.2  # [s] safe mode: last valid torques decay with this time constant
    safe_mode_damping: float = 2.0  # [N m s/rad] ... plus joint damping
    relax_force: float = 2000.0  # [N] bound slack of (30)/(31) rows when not balancing
    relax_torque: float = 500.0  # [N m] bound slack of (32) rows when not balancing


@dc.dataclass
class ContactSite:
    """Where a robot touches the world, for :func:`toro_balance.gains.derive_balancer_config`
    (and a scenario's ``robot.contacts``).

    ``frame``: the contact frame (z along the surface normal into the robot, x and y
    along the sole's axes); ``contact``: "rectangle" (a sole of extent ``cop_x`` x
    ``cop_y`` [m] in that frame) or "point"; ``balancing``: a support (True: a foot) or
    an end effector in the air (False: a hand). With ``body`` set, the model has no such
    frame yet: :func:`toro_balance.loading.load_robot` adds it on that body at
    ``offset`` [m] (in the body frame, axes parallel to the body's)."""

    name: str = ""
    frame: str = ""
    body: str = ""
    offset: list[float] = _vec(0.0, 0.0, 0.0)
    contact: str = "rectangle"
    cop_x: list[float] = _vec(-0.05, 0.05)
    cop_y: list[float] = _vec(-0.03, 0.03)
    balancing: bool = True


# ----------------------------------------------------------------------------- sensors
@dc.dataclass
class ImuConfig:
    """IMU on the pelvis frame ``imu``: white noise, gyro bias random walk, yaw drift."""

    orientation_noise_deg: float = 0.05  # [deg] std. dev. per sample, each axis
    gyro_noise: float = 0.002  # [rad/s] std. dev. per sample
    gyro_bias_walk: float = 1e-4  # [rad/s/sqrt(s)]
    gyro_bias: list[float] = _vec(0.0, 0.0, 0.0)  # [rad/s] constant, in the IMU frame
    yaw_drift_rate: float = 0.0  # [rad/s] about the world's vertical


@dc.dataclass
class EncoderConfig:
    position_noise: float = 2e-5  # [rad] std. dev. per sample
    velocity_noise: float = 2e-3  # [rad/s]


@dc.dataclass
class FtConfig:
    force_noise: float = 0.5  # [N]
    torque_noise: float = 0.05  # [N m]


@dc.dataclass
class SensorsConfig:
    """Sensor models (``sensors.*``); ``seed`` makes the noise reproducible."""

    seed: int = 0
    period: float = 0.001  # [s] sample period
    imu: ImuConfig = dc.field(default_factory=ImuConfig)
    encoders: EncoderConfig = dc.field(default_factory=EncoderConfig)
    ft: FtConfig = dc.field(default_factory=FtConfig)


@dc.dataclass
class EstimatorConfig:
    """BaseStateEstimator (section 4.2), Table 2 defaults. The contact weights alpha_i
    come from the planner (feet 1 when balancing, hands 0). With ``enabled: false`` the
    balancer gets the simulator's true state."""

    enabled: bool = True
    alpha_imu: float = 1.0
    # Load weighting (an extension within Table 2's alpha_i in [0, 1]): each alpha_i is
    # scaled by the measured normal load f of its contact (``contact_loads`` input, the
    # ankle F/T), linearly from 0 at load_range[0] to 1 at load_range[1] [N]. A foot that
    # unloads and starts to lift or tip stops moving the base estimate, and is captured
    # again (section 4.2's repositioning) when it carries load again. Unmeasured
    # contacts (NaN) keep their alpha_i.
    load_weighting: bool = True
    load_range: list[float] = _vec(10.0, 60.0)
    # Gyro bias estimate (an extension of Table 2's alpha_IMU = 1, which takes the base's
    # angular velocity from the gyro alone, bias included): while contacts hold, the
    # gyro's reading minus the kinematic angular velocity of the standing feet (which
    # has no bias) is low-pass filtered with this time constant [s] and subtracted from
    # the gyro. 0 disables it (Table 2 as written).
    gyro_bias_time_constant: float = 5.0


# ----------------------------------------------------------------------------- planner
@dc.dataclass
class Waypoint:
    """A position offset [m] (world frame, from the initial CoM or end-effector position)
    reached at ``time`` [s]: the planner's CoM and end-effector waypoints."""

    time: float = 0.0
    offset_W: list[float] = _vec(0.0, 0.0, 0.0)


@dc.dataclass
class ComSine:
    """CoM sinusoid y(t) = env(t) A sin(2 pi f (t - start)) along ``axis`` (section 5.3).

    ``env`` ramps 0 -> 1 in ``ramp_up`` s, holds ``hold`` s, ramps 1 -> 0 in ``ramp_down``
    s; ramps are minimum-jerk (smooth) so the reference acceleration has no spikes.
    """

    amplitude: float = 0.0  # [m]
    frequency: float = 1.0 / 3.0  # [Hz]
    axis: list[float] = _vec(0.0, 1.0, 0.0)
    start_time: float = 0.0
    ramp_up: float = 5.0
    hold: float = 10.0
    ramp_down: float = 5.0


@dc.dataclass
class WrenchWaypoint:
    """Desired wrench F^d (f, tau) [N, N m] in world reached at ``time`` (ramped
    minimum-jerk from the previous waypoint), added to the default distribution."""

    time: float = 0.0
    F_W: list[float] = _vec(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dc.dataclass
class AssignmentChange:
    """From ``time`` on, blend the task assignment to ``balance`` over ``duration`` s."""

    time: float = 0.0
    balance: list[float] = _vec(1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    duration: float = 0.5


@dc.dataclass
class EeSchedule:
    """Planner schedule of one end effector (by name, e.g. ``r_hand``)."""

    name: str = ""
    waypoints: list[Waypoint] = dc.field(default_factory=list)
    wrenches: list[WrenchWaypoint] = dc.field(default_factory=list)
    assignment: list[AssignmentChange] = dc.field(default_factory=list)


@dc.dataclass
class PlannerConfig:
    """BalancePlanner schedule."""

    # "minimum_jerk" (zero velocity and acceleration at each waypoint) or "step"
    # (a raw setpoint jump at each waypoint time).
    com_interpolation: str = "minimum_jerk"
    com_waypoints: list[Waypoint] = dc.field(default_factory=list)
    com_sine: ComSine = dc.field(default_factory=ComSine)
    end_effectors: list[EeSchedule] = dc.field(default_factory=list)


# ----------------------------------------------------------------------------- scenario
@dc.dataclass
class Push:
    """A scheduled force at a body: force_W [N] in world, applied at offset_B [m]. An
    empty ``body`` in a scenario is the robot's base body."""

    body: str = ""
    start_time: float = 1.0
    duration: float = 0.1
    force_W: list[float] = _vec(0.0, 0.0, 0.0)
    offset_B: list[float] = _vec(0.0, 0.0, 0.0)


@dc.dataclass
class DisturbancesConfig:
    pushes: list[Push] = dc.field(default_factory=list)


@dc.dataclass
class BarConfig:
    """Section 5.1: a fixed vertical bar touching ``hand``'s contact pad."""

    enabled: bool = False
    hand: str = "r_hand"
    # The support gives way at release_time [s] (< 0: never): the bar, on a stiff
    # PD-held slide, is pulled release_distance [m] away from the hand at release_speed
    # [m/s], out of the arm's reach.
    release_time: float = -1.0
    release_distance: float = 0.5
    release_speed: float = 2.0


@dc.dataclass
class BoxConfig:
    """Section 5.2: a table and a 12.2 kg box held by both hands (weld constraints)."""

    enabled: bool = False


@dc.dataclass
class StepConfig:
    """A flat block of ``height`` [m] under one sole (issue "one foot on a 2 cm step"):
    the robot starts with that leg bent more, both soles flat on their surfaces."""

    enabled: bool = False
    foot: str = "l_sole"  # the sole frame standing on the step: "l_sole" or "r_sole"
    height: float = 0.02


@dc.dataclass
class SceneConfig:
    """The environment. ``ground``: "flat" (a rigid floor) or "mats" (three layers of
    gym mats, section 5.4: a compliant floor of ``mats_stiffness`` per contact point)."""

    ground: str = "flat"
    ground_friction: float = 0.8  # Coulomb coefficient between soles and floor
    ground_stiffness: float = 1e6  # [N/m] point-contact stiffness per contact point
    mats_stiffness: float = 1e4  # [N/m] per contact point (8 sole corners: ~1 cm sink)
    mats_dissipation: float = 20.0  # [s/m] Hunt-Crossley; relaxation time 0.02 s for SAP
    support_bar: BarConfig = dc.field(default_factory=BarConfig)
    box: BoxConfig = dc.field(default_factory=BoxConfig)
    step: StepConfig = dc.field(default_factory=StepConfig)


@dc.dataclass
class PostureConfig:
    """Initial joint angles [rad] (others 0); the robot is placed with its soles flat
    on the ground and the world origin midway between the soles (section 5)."""

    joints: dict[str, float] = dc.field(default_factory=dict)


@dc.dataclass
class JointPdConfig:
    """Baseline joint-space PD posture controller (plant PD actuators, implicit in SAP)."""

    kp: float = 2000.0  # [N m/rad]
    kd: float = 40.0  # [N m s/rad]


@dc.dataclass
class ControllerConfig:
    """``type``: "balancer" (the paper's controller) or "joint_pd" (baseline)."""

    type: str = "balancer"
    # Shorthand for balancer.feedforward (section 5.3: the feed-forward of (25) and (35)
    # on or off); when set it wins.
    feedforward: bool | None = None
    balancer: BalancerConfig = dc.field(default_factory=BalancerConfig)
    joint_pd: JointPdConfig = dc.field(default_factory=JointPdConfig)


@dc.dataclass
class AnalysisConfig:
    settle_time: float = 0.5  # [s] skipped by the error metrics
    fall_height_ratio: float = 0.7  # fell = pelvis below this fraction of its start height
    log_period: float = 0.005  # [s]


def _plant_default() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(
        time_step=0.001, discrete_contact_approximation="sap", contact_model="point"
    )


@dc.dataclass
class RobotConfig:
    """The robot a scenario runs: TORO unless ``model`` names another.

    ``settings``: a YAML file of the robot's controller, estimator, sensor and posture
    settings, which the scenario's own keys override (relative paths from the scenario
    file). Empty: TORO's (``models/toro/settings.yaml``) for TORO; for another ``model``,
    nothing: its balancer is derived from the plant
    (:func:`toro_balance.gains.derive_balancer_config`) and the scenario's
    ``controller.balancer`` keys override the derived values.

    ``model``: a .urdf or .sdf file (relative to the scenario file) or a
    ``package://NAME/...`` URL; ``packages``: package name -> directory (the installed
    ``example-robot-data`` is known without it). ``base_body``: the floating base;
    ``imu_frame``: where the IMU sits; ``contacts``: the end effectors with their frames
    and shapes (:class:`ContactSite`, in the balancer's order); ``servo_joints``: joints
    the plant's PD holds. ``posture.joints`` gives the standing posture.
    """

    settings: str = ""
    model: str = ""
    packages: dict[str, str] = dc.field(default_factory=dict)
    base_body: str = ""
    imu_frame: str = ""
    contacts: list[ContactSite] = dc.field(default_factory=list)
    servo_joints: list[str] = dc.field(default_factory=list)


@dc.dataclass
class Scenario:
    """One runnable diagram (a file in ``diagrams/``)."""

    description: str = ""
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    duration: float = 5.0
    plant: MultibodyPlantConfig = dc.field(default_factory=_plant_default)
    scene: SceneConfig = dc.field(default_factory=SceneConfig)
    posture: PostureConfig = dc.field(default_factory=PostureConfig)
    controller: ControllerConfig = dc.field(default_factory=ControllerConfig)
    sensors: SensorsConfig = dc.field(default_factory=SensorsConfig)
    estimator: EstimatorConfig = dc.field(default_factory=EstimatorConfig)
    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    disturbances: DisturbancesConfig = dc.field(default_factory=DisturbancesConfig)
    analysis: AnalysisConfig = dc.field(default_factory=AnalysisConfig)


# ----------------------------------------------------------------------------- loading
def _type_name(t: Any) -> str:
    return getattr(t, "__name__", str(t))


def _check(schema: Any, data: Any, key: str) -> None:
    """Check raw YAML ``data`` against ``schema``; raise ConfigError naming ``key``."""
    where = key or "<root>"
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return
        inner = [a for a in args if a is not type(None)]
        return _check(inner[0], data, key)
    if dc.is_dataclass(schema) or hasattr(schema, "__fields__"):
        if not isinstance(data, dict):
            raise ConfigError(f"'{where}': expected a mapping, got {data!r}")
        if dc.is_dataclass(schema):
            hints = typing.get_type_hints(schema)
            fields = {f.name: hints[f.name] for f in dc.fields(schema)}
        else:
            fields = {f.name: f.type for f in schema.__fields__}
        for k, v in data.items():
            sub = f"{key}.{k}" if key else str(k)
            if k not in fields:
                known = ", ".join(sorted(fields))
                raise ConfigError(f"unknown key '{sub}' (known keys here: {known})")
            _check(fields[k], v, sub)
        return
    if origin is list:
        if not isinstance(data, list):
            raise ConfigError(f"'{where}': expected a list, got {data!r}")
        for i, v in enumerate(data):
            _check(args[0], v, f"{key}[{i}]")
        return
    if origin is dict:
        if not isinstance(data, dict):
            raise ConfigError(f"'{where}': expected a mapping, got {data!r}")
        for k, v in data.items():
            _check(args[1], v, f"{key}.{k}")
        return
    if schema is float:
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            raise ConfigError(f"'{where}': expected a number, got {data!r}")
        if not math.isfinite(float(data)):
            raise ConfigError(f"'{where}': must be finite, got {data!r}")
        return
    if schema is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise ConfigError(f"'{where}': expected an integer, got {data!r}")
        return
    if schema is bool:
        if not isinstance(data, bool):
            raise ConfigError(f"'{where}': expected true or false, got {data!r}")
        return
    if schema is str:
        if not isinstance(data, str):
            raise ConfigError(f"'{where}': expected a string, got {data!r}")
        return
    raise ConfigError(f"'{where}': unsupported schema type {_type_name(schema)}")


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, with YAML 1.2 floats (``6e-5`` is a number, not a string),
    and a key given twice in one mapping refused (YAML forbids it; PyYAML keeps the
    last silently)."""

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key '{key}' given twice", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _parse_yaml(text: str, source: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        if mark is not None:
            raise ConfigError(
                f"{source}:{mark.line + 1}:{mark.column + 1}: malformed YAML: {problem}"
            ) from None
        raise ConfigError(f"{source}: malformed YAML: {problem}") from None


_ITEM = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[([^\[\]]+)\])?$")


def apply_override(data: dict, assignment: str) -> None:
    """Apply one ``dotted.key=YAML`` override to raw scenario data in place.

    A part ``key[NAME]`` selects the item of the list ``key`` whose ``name`` is NAME (a
    new item ``{name: NAME}`` is appended when there is none), ``key[N]`` the item at
    index N: ``planner.end_effectors[r_hand].wrenches=[...]``,
    ``controller.balancer.end_effectors[l_hand].K=[300, 300, 300]``.
    """
    if "=" not in assignment:
        raise ConfigError(f"--set expects dotted.key=VALUE, got '{assignment}'")
    dotted, _, text = assignment.partition("=")
    dotted = dotted.strip()
    parts = dotted.split(".")
    if not dotted or any(_ITEM.match(p) is None for p in parts):
        raise ConfigError(f"--set: bad key '{dotted}'")
    value = _parse_yaml(text, f"--set {dotted}")
    schema: Any = Scenario
    node = data
    for i, part in enumerate(parts):
        key, sel = _ITEM.match(part).groups()  # type: ignore[union-attr]
        here = ".".join(parts[: i + 1])
        if typing.get_origin(schema) is dict:  # free-form mapping (e.g. posture.joints)
            hints = {key: typing.get_args(schema)[1]}
        elif dc.is_dataclass(schema):
            hints = typing.get_type_hints(schema)
        else:  # Drake's own config structs (MultibodyPlantConfig) list their __fields__
            hints = {f.name: f.type for f in getattr(schema, "__fields__", ())}
        if key not in hints:
            known = ", ".join(sorted(hints)) if hints else "(none)"
            where = ".".join([*parts[:i], key])
            raise ConfigError(f"--set: unknown key '{where}' (known: {known})")
        schema = hints[key]
        if sel is not None:
            item_schema = typing.get_args(schema)[0] if typing.get_origin(schema) is list else None
            if item_schema is None or not dc.is_dataclass(item_schema):
                raise ConfigError(f"--set: '{here}': '{key}' is not a list of sections")
            items = node.get(key)
            if items is None:
                items = node[key] = []
            if not isinstance(items, list):
                raise ConfigError(f"--set: '{here}': '{key}' is not a list")
            node, schema = _list_item(items, sel, here), item_schema
            if i == len(parts) - 1:
                if not isinstance(value, dict):
                    raise ConfigError(f"--set: '{here}' expects a mapping, got {value!r}")
                node.update(value)
                return
            continue
        if i == len(parts) - 1:
            node[key] = value
            return
        child = node.get(key)
        if not isinstance(child, dict):
            child = {}
            node[key] = child
        node = child


def _list_item(items: list, sel: str, here: str) -> dict:
    """The item of ``items`` that ``[sel]`` selects (by index or by ``name``)."""
    if sel.lstrip("-").isdigit():
        k = int(sel)
        if not -len(items) <= k < len(items) or not isinstance(items[k], dict):
            raise ConfigError(f"--set: '{here}': no item {k} (the list has {len(items)})")
        return items[k]
    for item in items:
        if isinstance(item, dict) and item.get("name") == sel:
            return item
    item = {"name": sel}
    items.append(item)
    return item


def validate_scenario(s: Scenario) -> None:
    """Range and consistency checks that the type check cannot do."""

    def need(ok: bool, key: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"'{key}': {msg}")

    need(s.duration > 0, "duration", f"must be > 0, got {s.duration}")
    need(s.plant.time_step > 0, "plant.time_step", "must be > 0 (a discrete plant)")
    # (Drake aborts the process on these two instead of raising.)
    need(s.plant.sap_near_rigid_threshold >= 0, "plant.sap_near_rigid_threshold", "must be >= 0")
    need(s.plant.stiction_tolerance > 0, "plant.stiction_tolerance", "must be > 0")
    need(s.plant.penetration_allowance > 0, "plant.penetration_allowance", "must be > 0")
    need(
        s.scene.ground in ("flat", "mats"),
        "scene.ground",
        f"unknown ground '{s.scene.ground}' (flat, mats)",
    )
    need(s.scene.mats_stiffness > 0, "scene.mats_stiffness", "must be > 0")
    need(s.scene.mats_dissipation >= 0, "scene.mats_dissipation", "must be >= 0")
    need(s.scene.ground_friction > 0, "scene.ground_friction", "must be > 0")
    need(s.scene.ground_stiffness > 0, "scene.ground_stiffness", "must be > 0")
    st = s.scene.step
    need(
        st.foot in ("l_sole", "r_sole"),
        "scene.step.foot",
        f"unknown sole '{st.foot}' (l_sole, r_sole)",
    )
    need(0.0 < st.height <= 0.05, "scene.step.height", "must be in (0, 0.05] m")
    bar = s.scene.support_bar
    need(bar.release_distance > 0, "scene.support_bar.release_distance", "must be > 0")
    need(bar.release_speed > 0, "scene.support_bar.release_speed", "must be > 0")
    c = s.controller
    need(c.type in ("balancer", "joint_pd"), "controller.type", "must be balancer or joint_pd")
    need(c.joint_pd.kp >= 0 and c.joint_pd.kd >= 0, "controller.joint_pd", "gains must be >= 0")
    r = s.robot
    if r.model:
        need(bool(r.base_body), "robot.base_body", "set the floating base body of the model")
        need(bool(r.imu_frame), "robot.imu_frame", "set the frame the IMU sits on")
        validate_contact_sites(r.contacts, "robot.contacts")
        need(
            not (s.scene.box.enabled or s.scene.support_bar.enabled or s.scene.step.enabled),
            "scene",
            "the box, the support bar and the step are TORO's scenes (robot.model is set)",
        )
    if not (r.model and not r.settings):  # (a derived balancer is checked when derived)
        validate_balancer(c.balancer, "controller.balancer")
    validate_estimator(s.estimator, "estimator")
    se = s.sensors
    need(se.period > 0, "sensors.period", "must be > 0")
    step = s.plant.time_step
    for key, period in (
        ("controller.balancer.control_period", c.balancer.control_period),
        ("sensors.period", se.period),
        ("analysis.log_period", s.analysis.log_period),
    ):
        # A period below the plant's step would tick many times per step (or, at 1e-7
        # s, never finish); one above the run's duration would tick once.
        need(
            period >= step * (1 - 1e-9),
            key,
            f"must be >= plant.time_step ({step} s), got {period}",
        )
        if key != "analysis.log_period":  # (a run shorter than it logs its start only)
            need(period <= s.duration, key, f"must be <= duration ({s.duration} s), got {period}")
    need(len(se.imu.gyro_bias) == 3, "sensors.imu.gyro_bias", "needs 3 numbers [rad/s]")
    for key, value in (
        ("imu.orientation_noise_deg", se.imu.orientation_noise_deg),
        ("imu.gyro_noise", se.imu.gyro_noise),
        ("imu.gyro_bias_walk", se.imu.gyro_bias_walk),
        ("encoders.position_noise", se.encoders.position_noise),
        ("encoders.velocity_noise", se.encoders.velocity_noise),
        ("ft.force_noise", se.ft.force_noise),
        ("ft.torque_noise", se.ft.torque_noise),
    ):
        need(value >= 0, f"sensors.{key}", f"must be >= 0, got {value}")
    need(s.analysis.settle_time >= 0, "analysis.settle_time", "must be >= 0")
    need(0 < s.analysis.fall_height_ratio < 1, "analysis.fall_height_ratio", "must be in (0, 1)")
    need(s.analysis.log_period > 0, "analysis.log_period", "must be > 0")
    need(
        s.planner.com_interpolation in ("minimum_jerk", "step"),
        "planner.com_interpolation",
        "must be minimum_jerk or step",
    )
    for i, w in enumerate(s.planner.com_waypoints):
        need(len(w.offset_W) == 3, f"planner.com_waypoints[{i}].offset_W", "needs 3 numbers")
        need(w.time >= 0, f"planner.com_waypoints[{i}].time", "must be >= 0")
    times = [w.time for w in s.planner.com_waypoints]
    need(times == sorted(times), "planner.com_waypoints", "times must be increasing")
    names = [e.name for e in s.controller.balancer.end_effectors]
    for i, sched in enumerate(s.planner.end_effectors):
        key = f"planner.end_effectors[{i}]"
        need(
            sched.name in names,
            f"{key}.name",
            f"unknown end effector '{sched.name}' ({', '.join(names)})",
        )
        for what, items, size, attr in (
            ("waypoints", sched.waypoints, 3, "offset_W"),
            ("wrenches", sched.wrenches, 6, "F_W"),
            ("assignment", sched.assignment, 6, "balance"),
        ):
            times = [w.time for w in items]
            need(times == sorted(times), f"{key}.{what}", "times must be increasing")
            for j, w in enumerate(items):
                need(
                    len(getattr(w, attr)) == size,
                    f"{key}.{what}[{j}].{attr}",
                    f"needs {size} numbers",
                )
                need(w.time >= 0, f"{key}.{what}[{j}].time", "must be >= 0")
        for j, a in enumerate(sched.assignment):
            need(
                all(0 <= x <= 1 for x in a.balance),
                f"{key}.assignment[{j}].balance",
                "weights in [0, 1]",
            )
            need(a.duration >= 0, f"{key}.assignment[{j}].duration", "must be >= 0")
    cs = s.planner.com_sine
    need(len(cs.axis) == 3, "planner.com_sine.axis", "needs 3 numbers")
    need(cs.frequency > 0, "planner.com_sine.frequency", "must be > 0")
    for k in ("ramp_up", "hold", "ramp_down"):
        need(getattr(cs, k) >= 0, f"planner.com_sine.{k}", "must be >= 0")
    for i, p in enumerate(s.disturbances.pushes):
        key = f"disturbances.pushes[{i}]"
        need(len(p.force_W) == 3, f"{key}.force_W", "needs 3 numbers")
        need(len(p.offset_B) == 3, f"{key}.offset_B", "needs 3 numbers")
        need(p.duration > 0, f"{key}.duration", "must be > 0")
        need(p.start_time >= 0, f"{key}.start_time", "must be >= 0")


def validate_contact_sites(sites: list[ContactSite], key: str = "contacts") -> None:
    """At least one site; each named (uniquely) with a frame, a known contact type, a
    3-number offset and, for a rectangle, ``cop_x``/``cop_y`` as [min, max]."""

    def need(ok: bool, sub: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"'{key}{sub}': {msg}")

    need(len(sites) >= 1, "", "needs at least one contact")
    names = [c.name for c in sites]
    need(len(set(names)) == len(names), "", f"duplicate names in {names}")
    for i, site in enumerate(sites):
        need(bool(site.name and site.frame), f"[{i}]", "needs a name and a frame")
        need(
            site.contact in CONTACT_TYPES,
            f"[{i}].contact",
            f"unknown contact type '{site.contact}' ({', '.join(CONTACT_TYPES)})",
        )
        need(len(site.offset) == 3, f"[{i}].offset", "needs 3 numbers")
        if site.contact == "rectangle":
            for name in ("cop_x", "cop_y"):
                v = getattr(site, name)
                need(len(v) == 2 and v[0] < v[1], f"[{i}].{name}", "must be [min, max], min < max")


def validate_estimator(e: EstimatorConfig, key: str = "estimator") -> None:
    def need(ok: bool, sub: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"'{key}.{sub}': {msg}")

    need(0.0 <= e.alpha_imu <= 1.0, "alpha_imu", "must be in [0, 1]")
    need(
        e.gyro_bias_time_constant >= 0.0,
        "gyro_bias_time_constant",
        f"must be >= 0 (0: off), got {e.gyro_bias_time_constant}",
    )
    r = e.load_range
    need(
        len(r) == 2 and all(math.isfinite(x) for x in r) and 0.0 <= r[0] < r[1],
        "load_range",
        f"must be [f0, f1] [N] with 0 <= f0 < f1, got {r}",
    )


def validate_balancer(b: BalancerConfig, key: str = "balancer") -> None:
    def need(ok: bool, sub: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"'{key}.{sub}': {msg}")

    need(b.control_period > 0, "control_period", "must be > 0")
    need(bool(b.base_body), "base_body", "set the floating base body (e.g. pelvis)")
    need(b.relax_force > 0, "relax_force", f"must be > 0, got {b.relax_force}")
    need(b.relax_torque > 0, "relax_torque", f"must be > 0, got {b.relax_torque}")
    names = [e.name for e in b.end_effectors]
    for i, e in enumerate(b.end_effectors):
        need(bool(e.name), f"end_effectors[{i}].name", "set the end effector's name")
        need(names.count(e.name) == 1, f"end_effectors[{i}].name", f"'{e.name}' is listed twice")
    for name, n, strict in (
        ("K_c", 3, True),
        ("D_c", 3, False),
        ("L_c", 3, True),
        ("B_c", 3, False),
        ("Q_c", 6, True),
    ):
        v = getattr(b, name)
        need(len(v) == n, name, f"needs {n} numbers, got {len(v)}")
        need(
            all((x > 0) if strict else (x >= 0) for x in v),
            name,
            "must be " + ("> 0" if strict else ">= 0"),
        )
    need(
        b.qp_solver in ("daqp", "osqp", "clarabel"),
        "qp_solver",
        f"'{b.qp_solver}' is not a QP back end; choose daqp, osqp or clarabel",
    )
    need(
        b.coriolis_feedforward in ("polarization", "bias_at_desired"),
        "coriolis_feedforward",
        "must be polarization or bias_at_desired",
    )
    need(b.pinv_damping >= 0, "pinv_damping", "must be >= 0")
    need(b.null_space_damping >= 0, "null_space_damping", "must be >= 0")
    need(b.contact_loss_distance >= 0, "contact_loss_distance", "must be >= 0 (0: off)")
    need(b.contact_loss_blend_time > 0, "contact_loss_blend_time", "must be > 0")
    need(b.contact_loss_polygon_margin >= 0, "contact_loss_polygon_margin", "must be >= 0")
    need(
        math.isfinite(b.free_weight) and b.free_weight > 0,
        "free_weight",
        f"must be a finite number > 0, got {b.free_weight}",
    )
    need(b.K_null >= 0, "K_null", f"must be >= 0, got {b.K_null}")
    need(b.D_null >= 0, "D_null", f"must be >= 0, got {b.D_null}")
    for name in ("K_null_joints", "D_null_joints"):
        for joint, value in getattr(b, name).items():
            need(value >= 0, f"{name}.{joint}", f"must be >= 0, got {value}")
    need(b.torque_limit_scale > 0, "torque_limit_scale", "must be > 0")
    need(b.max_failed_solves >= 0, "max_failed_solves", "must be >= 0")
    need(b.cop_margin >= 0, "cop_margin", "must be >= 0")
    need(
        0.2 <= b.model_mass_scale <= 5.0,
        "model_mass_scale",
        f"must be in [0.2, 5], got {b.model_mass_scale}",
    )
    need(len(b.model_com_offset) == 3, "model_com_offset", "needs 3 numbers")
    need(
        b.safe_mode_decay > 0 and b.safe_mode_damping >= 0,
        "safe_mode_decay",
        "must be > 0 (damping >= 0)",
    )
    need(b.assignment_blend_time >= 0, "assignment_blend_time", "must be >= 0")
    need(
        len(b.end_effectors) >= 1,
        "end_effectors",
        "needs at least one end effector (name, frame and contact of each)",
    )
    names = [e.name for e in b.end_effectors]
    need(len(set(names)) == len(names), "end_effectors", f"duplicate names in {names}")
    for i, e in enumerate(b.end_effectors):
        sub = f"end_effectors[{i}]"
        for name, n in (
            ("K", 3),
            ("D", 3),
            ("L", 3),
            ("B", 3),
            ("Q_bal", 6),
            ("Q_int", 6),
            ("balance", 6),
        ):
            v = getattr(e, name)
            need(len(v) == n, f"{sub}.{name}", f"needs {n} numbers, got {len(v)}")
        for name in ("K", "L", "Q_bal", "Q_int"):
            need(all(x > 0 for x in getattr(e, name)), f"{sub}.{name}", "must be > 0")
        for name in ("D", "B"):
            need(all(x >= 0 for x in getattr(e, name)), f"{sub}.{name}", "must be >= 0")
        need(all(0 <= x <= 1 for x in e.balance), f"{sub}.balance", "weights must be in [0, 1]")
        need(e.mu > 0, f"{sub}.mu", f"must be > 0, got {e.mu}")
        need(e.f_min >= 0, f"{sub}.f_min", f"must be >= 0, got {e.f_min}")
        need(
            e.contact in CONTACT_TYPES,
            f"{sub}.contact",
            f"unknown contact type '{e.contact}' ({', '.join(CONTACT_TYPES)})",
        )
        if e.contact == "point":
            continue
        for name in ("cop_x", "cop_y"):
            v = getattr(e, name)
            need(len(v) == 2 and v[0] < v[1], f"{sub}.{name}", "must be [min, max] with min < max")
            need(
                v[1] - v[0] > 2 * b.cop_margin,
                f"{sub}.{name}",
                f"rectangle narrower than twice cop_margin ({b.cop_margin} m)",
            )


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Load a scenario file, apply ``dotted.key=YAML`` overrides, check types and ranges.

    Raises:
        ConfigError: naming the file, line or dotted key at fault.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read scenario file '{path}': {e.strerror}") from None
    data = _parse_yaml(text, str(path))
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a scenario file must be a YAML mapping")
    overrides = list(overrides or [])
    # The robot's settings are merged before the other overrides, so that these can
    # address the settings' lists by item (``controller.balancer.end_effectors[r_hand]``).
    for ov in overrides:
        if ov.lstrip().startswith("robot."):
            apply_override(data, ov)
    if any(not ov.lstrip().startswith("robot.") for ov in overrides):
        data = with_robot_settings(data, str(path))
    for ov in overrides:
        if not ov.lstrip().startswith("robot."):
            apply_override(data, ov)
    set_keys = [ov.partition("=")[0].strip().partition("[")[0] for ov in overrides]
    return scenario_from_data(data, source=str(path), set_keys=set_keys)


def _blame(source: str, error: ConfigError, set_keys: list[str]) -> ConfigError:
    """``error`` prefixed by where its key came from: ``--set`` when an override set that
    key (or a mapping or list above it), else ``source``."""
    m = re.match(r"'([^']+)'", str(error))
    key = m.group(1) if m else ""
    if any(key == k or key.startswith((k + ".", k + "[")) for k in set_keys):
        return ConfigError(f"--set: {error}")
    return ConfigError(f"{source}: {error}")


def _merged(base: dict, over: dict, schema: Any = None) -> dict:
    """``over`` on top of ``base``: the sections of a config (dataclasses) merge key by
    key; anything else replaces: lists, numbers, strings and free-form mappings (a
    posture's ``joints`` is the whole posture)."""
    schema = Scenario if schema is None else schema
    hints = typing.get_type_hints(schema) if dc.is_dataclass(schema) else {}
    out = dict(base)
    for k, v in over.items():
        sub = hints.get(k)
        if isinstance(v, dict) and isinstance(out.get(k), dict) and dc.is_dataclass(sub):
            out[k] = _merged(out[k], v, sub)
        else:
            out[k] = v
    return out


def toro_settings_path() -> Path:
    """TORO's settings file (``models/toro/settings.yaml``)."""
    from .resources import models_dir  # noqa: PLC0415 - (pydrake at import)

    return models_dir() / "toro" / "settings.yaml"


def load_settings(path: str | Path) -> dict:
    """A robot's settings file as raw data, checked against the Scenario's keys (it
    may set any of them but ``robot``).

    Raises:
        ConfigError: naming the file and the key.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read robot settings file '{path}': {e.strerror}") from None
    data = _parse_yaml(text, str(path)) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a robot settings file must be a YAML mapping")
    if "robot" in data:
        raise ConfigError(f"{path}: 'robot' belongs in the scenario, not in the robot's settings")
    try:
        _check(Scenario, data, "")
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
    return data


def with_robot_settings(data: dict, source: str = "<data>") -> dict:
    """The scenario's raw ``data`` on top of its robot's settings file."""
    robot = data.get("robot") or {}
    settings = robot.get("settings", "") if isinstance(robot, dict) else ""
    if not isinstance(settings, str):
        raise ConfigError(f"{source}: 'robot.settings': expected a file name, got {settings!r}")
    if settings:
        path = Path(settings)
        if not path.is_absolute() and source not in ("<data>", ""):
            path = Path(source).parent / path
    elif isinstance(robot, dict) and robot.get("model"):
        return data  # (a described robot without a settings file: derived at build time)
    else:
        path = toro_settings_path()
    return _merged(load_settings(path), data)


def scenario_from_data(
    data: dict, source: str = "<data>", set_keys: list[str] | None = None
) -> Scenario:
    """Build a Scenario from raw (already parsed) YAML data on top of its robot's
    settings (:func:`with_robot_settings`). Errors name ``source``, or ``--set`` for a key
    in ``set_keys`` (the dotted keys that overrides set)."""
    keys = set_keys or []
    data = with_robot_settings(data, source)
    try:
        _check(Scenario, data, "")
    except ConfigError as e:
        raise _blame(source, e, keys) from None
    try:
        scenario = yaml_load_typed(schema=Scenario, data=yaml.safe_dump(data))
    except (RuntimeError, ValueError) as e:  # pragma: no cover - _check catches these first
        raise ConfigError(f"{source}: {str(e).splitlines()[0]}") from None
    if scenario.controller.feedforward is not None:
        scenario.controller.balancer.feedforward = scenario.controller.feedforward
    # The raw keys, for what is completed at build time (a described robot's derived
    # balancer takes only the keys the scenario set); and where relative paths start.
    scenario.source_data = data  # type: ignore[attr-defined]
    scenario.source_dir = (  # type: ignore[attr-defined]
        str(Path(source).parent) if source not in ("<data>", "") else "."
    )
    try:
        validate_scenario(scenario)
    except ConfigError as e:
        raise _blame(source, e, keys) from None
    return scenario
