"""Typed configuration: every system's config and the Scenario, loaded with Drake's YAML.

Defaults are the paper's (Henze, Roa, Ott 2016): Table 1 for the balancer and Table 2
for the estimator. A scenario file in ``diagrams/`` overrides only what it names;
unknown keys, wrong types and out-of-range values are rejected with a
:class:`ConfigError` naming the dotted key and where it came from (the scenario file,
the robot's settings file, ``--set`` or a flag; see :func:`load_scenario`).

Every numeric field declares its unit and range beside its default (:func:`num`,
:func:`vec`, :class:`Spec`; a string field its choices, :func:`choice`): the range
checks (:func:`check_specs`), their messages and the docs' schema table
(``toro_balance/docs_schema.py``) all read that one declaration. What involves several
fields (periods against the plant's step, one end effector per frame) is checked in
:func:`validate_scenario` and its helpers.
"""

import copy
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


# ----------------------------------------------------------------------------- specs
@dc.dataclass(frozen=True)
class Spec:
    """A field's unit and allowed values. Numbers: bounds ``ge`` (>=), ``gt`` (>), ``le``
    (<=), ``lt`` (<); for a list they hold for each item and ``size`` is its length; for
    a mapping (joint name -> gain) they hold for each value. Strings: ``choices``.
    ``source``: where the default comes from (e.g. "Table 1")."""

    unit: str = ""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    size: int | None = None
    choices: tuple[str, ...] = ()
    source: str = ""

    def range_text(self) -> str:
        """The allowed values as the docs and the messages write them."""
        if self.choices:
            return " / ".join(self.choices)
        lo = (
            f"[{self.ge:g}"
            if self.ge is not None
            else (f"({self.gt:g}" if self.gt is not None else "")
        )
        hi = (
            f"{self.le:g}]"
            if self.le is not None
            else (f"{self.lt:g})" if self.lt is not None else "")
        )
        if lo and hi:
            return f"{lo}, {hi}"
        if lo:
            return (">= " if lo[0] == "[" else "> ") + lo[1:]
        if hi:
            return ("<= " if hi[-1] == "]" else "< ") + hi[:-1]
        return ""

    def _number_ok(self, x: float) -> bool:
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            return False
        return not (
            (self.ge is not None and not x >= self.ge)
            or (self.gt is not None and not x > self.gt)
            or (self.le is not None and not x <= self.le)
            or (self.lt is not None and not x < self.lt)
        )

    def _bad(self, x: Any) -> str:
        if isinstance(x, bool) or not isinstance(x, int | float):
            return f"expected a number, got {x!r}"
        if not math.isfinite(x):
            return f"must be finite, got {x!r}"
        unit = f" [{self.unit}]" if self.unit else ""
        rng = self.range_text()
        if rng.startswith(("[", "(")):
            rng = f"in {rng}"
        return f"must be {rng}{unit}, got {x!r}"

    def check(self, value: Any, key: str) -> None:
        """Raise ConfigError naming ``key`` (``key[i]`` for a list's item) when ``value``
        is outside the spec."""
        if self.choices:
            if value not in self.choices:
                raise ConfigError(
                    f"'{key}': must be one of {', '.join(self.choices)}, got {value!r}"
                )
            return
        if isinstance(value, dict):
            for k, x in value.items():
                if not self._number_ok(x):
                    raise ConfigError(f"'{key}.{k}': {self._bad(x)}")
            return
        if isinstance(value, list):
            if self.size is not None and len(value) != self.size:
                unit = f" [{self.unit}]" if self.unit else ""
                raise ConfigError(
                    f"'{key}': needs {self.size} numbers{unit}, got {len(value)}: {value!r}"
                )
            for i, x in enumerate(value):
                if not self._number_ok(x):
                    raise ConfigError(f"'{key}[{i}]': {self._bad(x)}")
            return
        if not self._number_ok(value):
            raise ConfigError(f"'{key}': {self._bad(value)}")


def spec_of(f: dc.Field) -> Spec | None:
    """The :class:`Spec` a dataclass field declares, or None."""
    return f.metadata.get("spec")


def num(default: float, unit: str = "", *, source: str = "", **bounds: float) -> Any:
    """A number field: its default, unit and bounds (``ge``, ``gt``, ``le``, ``lt``)."""
    return dc.field(default=default, metadata={"spec": Spec(unit, source=source, **bounds)})


def vec(*x: float, unit: str = "", source: str = "", **bounds: float) -> Any:
    """A fixed-length list of numbers (the default's length), each within ``bounds``."""
    spec = Spec(unit, size=len(x), source=source, **bounds)
    return dc.field(default_factory=lambda: list(x), metadata={"spec": spec})


def gains(unit: str = "", **bounds: float) -> Any:
    """A mapping name -> number (default empty), each value within ``bounds``."""
    return dc.field(default_factory=dict, metadata={"spec": Spec(unit, **bounds)})


def choice(default: str, *choices: str) -> Any:
    """A string field that must be one of ``choices``."""
    return dc.field(default=default, metadata={"spec": Spec(choices=choices)})


# Drake's MultibodyPlantConfig is not ours to annotate: its fields' specs live here.
PLANT_SPECS: dict[str, Spec] = {
    "time_step": Spec("s", gt=0.0),
    "penetration_allowance": Spec("m", gt=0.0),
    "stiction_tolerance": Spec("m/s", gt=0.0),
    # (Drake aborts the process on a negative threshold instead of raising.)
    "sap_near_rigid_threshold": Spec(ge=0.0),
    "contact_model": Spec(choices=("point", "hydroelastic", "hydroelastic_with_fallback")),
    "discrete_contact_approximation": Spec(choices=("sap", "tamsi", "similar", "lagged")),
    "contact_surface_representation": Spec(choices=("polygon", "triangle")),
}


def check_specs(obj: Any, key: str = "", skip: tuple[str, ...] = ()) -> None:
    """Check every field of the config ``obj`` (recursively) against its :class:`Spec`;
    ``skip``: dotted keys not to descend into.

    Raises:
        ConfigError: naming the dotted key (``key[i]`` for a list's item).
    """
    if isinstance(obj, MultibodyPlantConfig):
        for name, spec in PLANT_SPECS.items():
            spec.check(getattr(obj, name), f"{key}.{name}" if key else name)
        return
    for f in dc.fields(obj):
        sub = f"{key}.{f.name}" if key else f.name
        if sub in skip:
            continue
        value = getattr(obj, f.name)
        spec = spec_of(f)
        if spec is not None:
            spec.check(value, sub)
        elif dc.is_dataclass(value) or isinstance(value, MultibodyPlantConfig):
            check_specs(value, sub, skip)
        elif isinstance(value, list):
            for i, item in enumerate(value):
                if dc.is_dataclass(item):
                    check_specs(item, f"{sub}[{i}]", skip)


# ----------------------------------------------------------------------------- balancer
T1 = "Table 1"


@dc.dataclass
class EndEffectorConfig:
    """One end effector: its contact frame, impedance (20), QP weights and contact model.

    Vectors are per Cartesian DoF in the local contact frame (x, y, z) or the local
    wrench (fx, fy, fz, tx, ty, tz). Defaults: Table 1, feet column.
    """

    name: str = ""
    frame: str = ""
    K: list[float] = vec(600.0, 600.0, 600.0, unit="N/m", gt=0.0, source=T1)  # K_i of (20)
    D: list[float] = vec(30.0, 30.0, 30.0, unit="N s/m", ge=0.0, source=T1)  # D_i
    L: list[float] = vec(15.0, 15.0, 15.0, unit="N m/rad", gt=0.0, source=T1)  # Sigma_i
    B: list[float] = vec(0.5, 0.5, 0.5, unit="N m s/rad", ge=0.0, source=T1)  # B_i
    # Weights of the wrench distribution task (27) and of the impedance task (28).
    Q_bal: list[float] = vec(1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0, gt=0.0, source=T1)
    Q_int: list[float] = vec(1e3, 1e3, 1e3, 1e3, 1e3, 1e3, gt=0.0, source=T1)
    f_min: float = num(50.0, "N", ge=0.0, source=T1)  # (30)
    mu: float = num(0.4, gt=0.0, source=T1)  # pyramid coefficient of (31)
    # "rectangle": the CoP rectangle S_i of (32) (cop_x, cop_y) with its yaw rows;
    # "point": a point contact (a foot without a sole, a fingertip, a quadruped's foot):
    # (30) and (31) only, no moment (the rectangle shrunk to the frame origin;
    # cop_x, cop_y and cop_margin do not apply).
    contact: str = choice("rectangle", *CONTACT_TYPES)
    cop_x: list[float] = vec(-0.07, 0.13, unit="m", source=T1)  # rectangle S_i of (32)
    cop_y: list[float] = vec(-0.045, 0.045, unit="m", source=T1)
    torsional_friction: bool = True  # |tz| <= mu r fz rows (an extension, core/contact.py)
    # Default task assignment per local wrench DoF: 1 = balancing, 0 = interaction.
    balance: list[float] = vec(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, ge=0.0, le=1.0)
    # True: in the impedance task the end effector pushes on nothing fixed (a hand in the
    # air, or holding a free object): the wrench the QP gives it beyond its impedance
    # F_int^ctrl could only accelerate the limb, so (28) holds exactly while it is wholly
    # in the impedance task and is not relaxed for the CoM wrench (29); while its
    # assignment is between that and balancing (a touch-down) its load moves with the
    # blend (BalancerAlgorithm._stages). (Table 1's Q_c = 1e6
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

    control_period: float = num(0.001, "s", gt=0.0)
    base_body: str = ""  # the floating base body (the paper's hip frame B); required
    K_c: list[float] = vec(1500.0, 1500.0, 3000.0, unit="N/m", gt=0.0, source=T1)  # (21)
    D_c: list[float] = vec(169.0, 102.0, 0.0, unit="N s/m", ge=0.0, source=T1)
    L_c: list[float] = vec(200.0, 100.0, 100.0, unit="N m/rad", gt=0.0, source=T1)  # hip
    B_c: list[float] = vec(15.0, 17.0, 10.0, unit="N m s/rad", ge=0.0, source=T1)
    Q_c: list[float] = vec(1e6, 1e6, 1e6, 1e6, 1e6, 1e6, gt=0.0, source=T1)  # (29)
    # The end effectors, in the order of the balancer's ports (required).
    end_effectors: list[EndEffectorConfig] = dc.field(default_factory=list)
    feedforward: bool = True
    # How C(q, v) v_d is evaluated for mu v_d: "polarization" (exact bilinear form from
    # two bias evaluations) or "bias_at_desired" (C(q, v_d) v_d, one evaluation).
    coriolis_feedforward: str = choice("polarization", "polarization", "bias_at_desired")
    qp_solver: str = choice("daqp", "daqp", "osqp", "clarabel")  # the QP back end
    pinv_damping: float = num(0.01, ge=0.0)  # rho of (36)
    # rho^2 I added to Lambda^-1 in (38); 0 is (38) exactly. The damping keeps the
    # projector well conditioned near a singular arm (with the nominal posture's hanging
    # arms, box_lift's hip error was 0.9 deg with 0.01 and 2.3 deg with 0 - 0.003; in
    # box_lift's own posture both give 0.26 deg).
    null_space_damping: float = num(0.01, ge=0.0)
    # Contact supervision (an extension): a balancing end effector whose estimated
    # position leaves its reference by more than this [m] is declared lost: its
    # assignment blends to interaction within contact_loss_blend_time [s], its desired
    # wrench F^d is dropped, and the CoM reference holds at the CoM's position, moved
    # into the remaining feet's support polygon. 0 disables it.
    contact_loss_distance: float = num(0.02, "m", ge=0.0)
    contact_loss_blend_time: float = num(0.05, "s", gt=0.0)
    contact_loss_polygon_margin: float = num(0.03, "m", ge=0.0)  # inside the rectangles
    # Re-acquisition (an extension; needs the balancer's ``contact_loads`` input): a lost
    # contact whose frame is again within contact_loss_distance of its contact surface
    # (the plane through its reference position, normal to the reference's z) and tilted
    # from it by at most contact_reacquire_tilt has its reference pressed along the
    # surface normal at contact_reacquire_speed (at most contact_reacquire_depth); once its
    # measured normal load has stayed above contact_reacquire_force for
    # contact_reacquire_hold_time it is balancing again: its reference returns to where it
    # landed and its assignment and F^d blend back minimum-jerk over
    # contact_reacquire_blend_time, and, once no contact is lost, the CoM reference returns
    # from the hold point to the planner's over the same time. Force 0 disables it.
    contact_reacquire_force: float = num(15.0, "N", ge=0.0)
    contact_reacquire_hold_time: float = num(0.02, "s", ge=0.0)
    contact_reacquire_speed: float = num(0.1, "m/s", gt=0.0)
    contact_reacquire_depth: float = num(0.05, "m", ge=0.0)
    contact_reacquire_tilt: float = num(5.0, "deg", gt=0.0, le=90.0)
    contact_reacquire_blend_time: float = num(1.0, "s", gt=0.0)
    # Q_int of (28) for a contact declared lost while its assignment blends to the
    # impedance task (wholly there, its wrench is held exactly at F_int^ctrl, as a free
    # end effector's): far above Q_c, so the QP does not relax (28) to meet (29) (see
    # EndEffectorConfig.free).
    free_weight: float = num(1e8, gt=0.0)
    K_null: float = num(20.0, "N m/rad", ge=0.0)  # (39), on every joint not in K_null_joints
    D_null: float = num(2.0, "N m s/rad", ge=0.0)  # on every joint not in D_null_joints
    # Per-joint null-space gains by joint name (they replace K_null / D_null there).
    # Every joint's pair must be stable at control_period (gains.py): a gain beyond
    # that joint's discrete-time limit is refused with the joint, the value and the limit.
    K_null_joints: dict[str, float] = gains("N m/rad", ge=0.0)
    D_null_joints: dict[str, float] = gains("N m s/rad", ge=0.0)
    # Joints driven by position servos in the plant (TORO's neck): the balancer leaves
    # them at zero torque; the plant's PD holds them.
    servo_joints: list[str] = dc.field(default_factory=list)
    servo_kp: float = num(20.0, "N m/rad", ge=0.0)
    servo_kd: float = num(0.5, "N m s/rad", ge=0.0)
    # tau_max of (33) = scale * actuator effort limit
    torque_limit_scale: float = num(1.0, gt=0.0)
    # A 0 -> 1 change of a task weight takes this long.
    assignment_blend_time: float = num(0.5, "s", ge=0.0)
    # QP failures reusing the last solution before safe mode.
    max_failed_solves: int = num(20, ge=0)
    # Safety margin by which the QP shrinks every contact rectangle of Table 1 on
    # each side (0 = the paper's rectangles). A CoP commanded exactly on the sole's edge
    # leaves no room for the model errors of Remark 5: in simulation a lightly loaded
    # foot then rolls over that edge under a lateral push.
    cop_margin: float = num(0.01, "m", ge=0.0)
    # Model error of the controller's own plant (fault studies): every link mass and
    # inertia scaled by model_mass_scale, the base body's COM moved by model_com_offset
    # (in its frame). 1.0 / zero = the simulated robot's model.
    model_mass_scale: float = num(1.0, ge=0.2, le=5.0)
    model_com_offset: list[float] = vec(0.0, 0.0, 0.0, unit="m")
    # Safe mode: the last valid torques decay with this time constant, plus joint damping.
    safe_mode_decay: float = num(0.2, "s", gt=0.0)
    safe_mode_damping: float = num(2.0, "N m s/rad", ge=0.0)
    relax_force: float = num(
        2000.0, "N", gt=0.0
    )  # bound slack of (30)/(31) rows when not balancing
    relax_torque: float = num(500.0, "N m", gt=0.0)  # bound slack of (32) rows when not balancing


@dc.dataclass
class ContactSite:
    """Where a robot touches the world, for :func:`toro_balance.gains.derive_balancer_config`
    (and a scenario's ``robot.contacts``).

    ``frame``: the contact frame (z along the surface normal into the robot, x and y
    along the sole's axes); ``contact``: "rectangle" (a sole of extent ``cop_x`` x
    ``cop_y`` [m] in that frame) or "point"; ``balancing``: a support (True: a foot) or
    an end effector in the air (False: a hand). With ``body`` set, the model has no such
    frame yet: :func:`toro_balance.loading.load_robot` adds it on that body at
    ``offset`` [m] and rotated by ``rpy`` [rad] (roll, pitch, yaw of the frame in the
    body frame: what turns a lower leg's axes into a foot's with z along the ground
    normal in the standing posture, which :func:`toro_balance.loading.stand_on_ground`
    checks)."""

    name: str = ""
    frame: str = ""
    body: str = ""
    offset: list[float] = vec(0.0, 0.0, 0.0, unit="m")
    rpy: list[float] = vec(0.0, 0.0, 0.0, unit="rad")
    contact: str = choice("rectangle", *CONTACT_TYPES)
    cop_x: list[float] = vec(-0.05, 0.05, unit="m")
    cop_y: list[float] = vec(-0.03, 0.03, unit="m")
    balancing: bool = True


# ----------------------------------------------------------------------------- sensors
@dc.dataclass
class ImuConfig:
    """IMU on the pelvis frame ``imu``: white noise, gyro bias random walk, yaw drift."""

    orientation_noise_deg: float = num(0.05, "deg", ge=0.0)  # std. dev. per sample, each axis
    gyro_noise: float = num(0.002, "rad/s", ge=0.0)  # std. dev. per sample
    gyro_bias_walk: float = num(1e-4, "rad/s/sqrt(s)", ge=0.0)
    gyro_bias: list[float] = vec(0.0, 0.0, 0.0, unit="rad/s")  # constant, in the IMU frame
    yaw_drift_rate: float = num(0.0, "rad/s")  # about the world's vertical


@dc.dataclass
class EncoderConfig:
    position_noise: float = num(2e-5, "rad", ge=0.0)  # std. dev. per sample
    velocity_noise: float = num(2e-3, "rad/s", ge=0.0)


@dc.dataclass
class FtConfig:
    force_noise: float = num(0.5, "N", ge=0.0)
    torque_noise: float = num(0.05, "N m", ge=0.0)


@dc.dataclass
class SensorsConfig:
    """Sensor models (``sensors.*``); ``seed`` makes the noise reproducible."""

    seed: int = num(0, ge=0)
    period: float = num(0.001, "s", gt=0.0)  # sample period
    imu: ImuConfig = dc.field(default_factory=ImuConfig)
    encoders: EncoderConfig = dc.field(default_factory=EncoderConfig)
    ft: FtConfig = dc.field(default_factory=FtConfig)
    # End effectors whose normal load a simulated tactile pad measures (the simulator's
    # contact forces along the contact frame's z, with ``ft.force_noise``): for touch-downs
    # and re-acquisition of end effectors without a force/torque sensor. TORO has F/T
    # sensors at its ankles only; a pad on its hands is a sensor the real robot lacks. (A
    # described robot, ``robot.model``, measures every contact's load this way already.)
    tactile: list[str] = dc.field(default_factory=list)


@dc.dataclass
class EstimatorConfig:
    """BaseStateEstimator (section 4.2), Table 2 defaults. The contact weights alpha_i
    come from the planner (feet 1 when balancing, hands 0). With ``enabled: false`` the
    balancer gets the simulator's true state."""

    enabled: bool = True
    alpha_imu: float = num(1.0, ge=0.0, le=1.0, source="Table 2")
    # Load weighting (an extension within Table 2's alpha_i in [0, 1]): each alpha_i is
    # scaled by the measured normal load f of its contact (``contact_loads`` input, the
    # ankle F/T), linearly from 0 at load_range[0] to 1 at load_range[1]. A foot that
    # unloads and starts to lift or tip stops moving the base estimate, and is captured
    # again (section 4.2's repositioning) when it carries load again. Unmeasured
    # contacts (NaN) keep their alpha_i.
    load_weighting: bool = True
    load_range: list[float] = vec(10.0, 60.0, unit="N", ge=0.0)
    # Gyro bias estimate (an extension of Table 2's alpha_IMU = 1, which takes the base's
    # angular velocity from the gyro alone, bias included): while contacts hold, the
    # gyro's reading minus the kinematic angular velocity of the standing feet (which
    # has no bias) is low-pass filtered with this time constant and subtracted from
    # the gyro. 0 disables it (Table 2 as written).
    gyro_bias_time_constant: float = num(5.0, "s", ge=0.0)


# ----------------------------------------------------------------------------- planner
@dc.dataclass
class Waypoint:
    """A position offset [m] (world frame, from the initial CoM position) reached at
    ``time`` [s]: the planner's CoM waypoints."""

    time: float = num(0.0, "s", ge=0.0)
    offset_W: list[float] = vec(0.0, 0.0, 0.0, unit="m")


@dc.dataclass
class EeWaypoint:
    """An end-effector waypoint reached at ``time`` [s]: a position offset [m] (world
    frame, from the initial position) and a rotation vector [rad] (world-frame axis
    times angle, applied to the initial orientation: R = exp(rotation_W) R_0)."""

    time: float = num(0.0, "s", ge=0.0)
    offset_W: list[float] = vec(0.0, 0.0, 0.0, unit="m")
    rotation_W: list[float] = vec(0.0, 0.0, 0.0, unit="rad")


@dc.dataclass
class RotationWaypoint:
    """An orientation reached at ``time`` [s]: a rotation vector [rad] (world-frame axis
    times angle) applied to the initial orientation, R = exp(rotation_W) R_0."""

    time: float = num(0.0, "s", ge=0.0)
    rotation_W: list[float] = vec(0.0, 0.0, 0.0, unit="rad")


@dc.dataclass
class ComSine:
    """CoM sinusoid y(t) = env(t) A sin(2 pi f (t - start)) along ``axis`` (section 5.3).

    ``env`` ramps 0 -> 1 in ``ramp_up`` s, holds ``hold`` s, ramps 1 -> 0 in ``ramp_down``
    s; ramps are minimum-jerk (smooth) so the reference acceleration has no spikes.
    """

    amplitude: float = num(0.0, "m")
    frequency: float = num(1.0 / 3.0, "Hz", gt=0.0)
    axis: list[float] = vec(0.0, 1.0, 0.0)  # a direction (normalized; not zero)
    start_time: float = num(0.0, "s", ge=0.0)
    ramp_up: float = num(5.0, "s", ge=0.0)
    hold: float = num(10.0, "s", ge=0.0)
    ramp_down: float = num(5.0, "s", ge=0.0)


@dc.dataclass
class WrenchWaypoint:
    """Desired wrench F^d (f, tau) [N, N m] in world reached at ``time`` (ramped
    minimum-jerk from the previous waypoint), added to the default distribution."""

    time: float = num(0.0, "s", ge=0.0)
    F_W: list[float] = vec(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, unit="N, N m")


@dc.dataclass
class AssignmentChange:
    """From ``time`` on, blend the task assignment to ``balance`` over ``duration`` s."""

    time: float = num(0.0, "s", ge=0.0)
    balance: list[float] = vec(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, ge=0.0, le=1.0)
    duration: float = num(0.5, "s", ge=0.0)


@dc.dataclass
class Touchdown:
    """Putting an end effector down (interaction -> balancing) by its measured load, not
    by a scheduled time: from ``time`` on, its reference moves along its contact normal
    toward the surface at ``speed`` (at most ``max_distance``, then it holds); once the
    measured normal force (the ``contact_loads`` input: the F/T sensor) has stayed above
    ``force`` for ``hold_time``, the reference stops where it was when the load passed and the assignment blends to ``balance``
    minimum-jerk over ``duration`` (the desired wrench F^d moves onto the end effector
    with the blend)."""

    time: float = num(0.0, "s", ge=0.0)
    speed: float = num(0.02, "m/s", gt=0.0)
    force: float = num(15.0, "N", gt=0.0)
    hold_time: float = num(0.02, "s", ge=0.0)  # the load stays above force this long
    max_distance: float = num(0.05, "m", gt=0.0)
    duration: float = num(1.0, "s", ge=0.0)
    balance: list[float] = vec(1.0, 1.0, 1.0, 1.0, 1.0, 1.0, ge=0.0, le=1.0)


@dc.dataclass
class EeSchedule:
    """Planner schedule of one end effector (by name, e.g. ``r_hand``): pose waypoints
    (a swing: minimum-jerk in position and, along the geodesic, in orientation), wrench
    waypoints, assignment changes at fixed times (a release:
    balancing -> interaction moves its load onto the others through F^d and the blend),
    and touch-downs completed by the measured load (:class:`Touchdown`)."""

    name: str = ""
    waypoints: list[EeWaypoint] = dc.field(default_factory=list)
    wrenches: list[WrenchWaypoint] = dc.field(default_factory=list)
    assignment: list[AssignmentChange] = dc.field(default_factory=list)
    touchdowns: list[Touchdown] = dc.field(default_factory=list)


@dc.dataclass
class PlannerConfig:
    """BalancePlanner schedule."""

    # "minimum_jerk" (zero velocity and acceleration at each waypoint) or "step"
    # (a raw setpoint jump at each waypoint time).
    com_interpolation: str = choice("minimum_jerk", "minimum_jerk", "step")
    # The default desired wrench distribution F_bal^d: "even" (m g0 split evenly over
    # the fully balancing end effectors, the paper's experiments) or "static" (split so
    # that the forces alone hold the CoM reference: the lever rule between two feet,
    # systems/planner.py static_split; for shifting the weight onto one foot before a
    # release and back after a touch-down).
    desired_wrenches: str = choice("even", "even", "static")
    com_waypoints: list[Waypoint] = dc.field(default_factory=list)
    com_sine: ComSine = dc.field(default_factory=ComSine)
    # The hip (base) orientation's waypoints, minimum-jerk along the geodesic (default:
    # the initial orientation held).
    hip_waypoints: list[RotationWaypoint] = dc.field(default_factory=list)
    end_effectors: list[EeSchedule] = dc.field(default_factory=list)


# ----------------------------------------------------------------------------- scenario
@dc.dataclass
class Push:
    """A scheduled force at a body: force_W [N] in world, applied at offset_B [m]. An
    empty ``body`` in a scenario is the robot's base body."""

    body: str = ""
    start_time: float = num(1.0, "s", ge=0.0)
    duration: float = num(0.1, "s", gt=0.0)
    force_W: list[float] = vec(0.0, 0.0, 0.0, unit="N")
    offset_B: list[float] = vec(0.0, 0.0, 0.0, unit="m")


@dc.dataclass
class DisturbancesConfig:
    pushes: list[Push] = dc.field(default_factory=list)


@dc.dataclass
class BarConfig:
    """Section 5.1: a fixed vertical bar touching ``hand``'s contact pad."""

    enabled: bool = False
    hand: str = "r_hand"
    # The bar's face this far from the hand's pad along the pad's normal at the start:
    # 0 touches it; > 0, the hand reaches for it (a planner touch-down).
    gap: float = num(0.0, "m", ge=0.0, le=0.5)
    # The support gives way at release_time (< 0: never): the bar, on a stiff
    # PD-held slide, is pulled release_distance away from the hand at release_speed,
    # out of the arm's reach.
    release_time: float = num(-1.0, "s")
    release_distance: float = num(0.5, "m", gt=0.0)
    release_speed: float = num(2.0, "m/s", gt=0.0)


@dc.dataclass
class BoxConfig:
    """Section 5.2: a table and a 12.2 kg box held by both hands (weld constraints)."""

    enabled: bool = False


@dc.dataclass
class StepConfig:
    """A flat block of ``height`` under one sole (issue "one foot on a 2 cm step"):
    the robot starts with that leg bent more, both soles flat on their surfaces."""

    enabled: bool = False
    foot: str = choice("l_sole", "l_sole", "r_sole")  # the sole frame standing on the step
    height: float = num(0.02, "m", gt=0.0, le=0.05)


@dc.dataclass
class SceneConfig:
    """The environment. ``ground``: "flat" (a rigid floor) or "mats" (three layers of
    gym mats, section 5.4: a compliant floor of ``mats_stiffness`` per contact point)."""

    ground: str = choice("flat", "flat", "mats")
    ground_friction: float = num(0.8, gt=0.0)  # Coulomb coefficient between soles and floor
    ground_stiffness: float = num(1e6, "N/m", gt=0.0)  # point-contact stiffness per point
    mats_stiffness: float = num(
        1e4, "N/m", gt=0.0
    )  # per contact point (8 sole corners: ~1 cm sink)
    mats_dissipation: float = num(
        20.0, "s/m", ge=0.0
    )  # Hunt-Crossley; relaxation time 0.02 s for SAP
    support_bar: BarConfig = dc.field(default_factory=BarConfig)
    box: BoxConfig = dc.field(default_factory=BoxConfig)
    step: StepConfig = dc.field(default_factory=StepConfig)


@dc.dataclass
class PostureConfig:
    """Initial joint angles [rad] (others 0); the robot is placed with its soles flat
    on the ground and the world origin midway between the soles (section 5)."""

    joints: dict[str, float] = gains("rad")


@dc.dataclass
class JointPdConfig:
    """Baseline joint-space PD posture controller (plant PD actuators, implicit in SAP)."""

    kp: float = num(2000.0, "N m/rad", ge=0.0)
    kd: float = num(40.0, "N m s/rad", ge=0.0)


@dc.dataclass
class ControllerConfig:
    """``type``: "balancer" (the paper's controller) or "joint_pd" (baseline)."""

    type: str = choice("balancer", "balancer", "joint_pd")
    # Shorthand for balancer.feedforward (section 5.3: the feed-forward of (25) and (35)
    # on or off); when set it wins.
    feedforward: bool | None = None
    balancer: BalancerConfig = dc.field(default_factory=BalancerConfig)
    joint_pd: JointPdConfig = dc.field(default_factory=JointPdConfig)


@dc.dataclass
class AnalysisConfig:
    """How a run is judged (docs/robustness.md#what-counts-as-a-fall) and logged."""

    settle_time: float = num(0.5, "s", ge=0.0)  # skipped by the error metrics
    # Fell: the base body below this fraction of its start height, ...
    fall_height_ratio: float = num(0.7, gt=0.0, lt=1.0)
    # ... or faster than this (a standing robot, or one that can still be stopped over
    # its feet, moves far slower: docs/robustness.md#what-counts-as-a-fall) ...
    fall_speed: float = num(2.0, "m/s", gt=0.0)
    # ... or its contacts carrying under 5 % of its weight (in flight), or its CoM's
    # ground projection more than fall_com_margin outside the support polygon (the
    # hull of the loaded contact points), either for fall_time.
    fall_com_margin: float = num(0.1, "m", gt=0.0)
    fall_time: float = num(0.2, "s", gt=0.0)
    log_period: float = num(0.005, "s", gt=0.0)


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
    duration: float = num(5.0, "s", gt=0.0)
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
    """Every field against its declared :class:`Spec` (:func:`check_specs`), then the
    checks that involve several fields."""

    def need(ok: bool, key: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"'{key}': {msg}")

    r = s.robot
    derived = bool(r.model and not r.settings)  # (a derived balancer is checked when derived)
    check_specs(s, skip=("controller.balancer",) if derived else ())
    c = s.controller
    if r.model:
        need(bool(r.base_body), "robot.base_body", "set the floating base body of the model")
        need(bool(r.imu_frame), "robot.imu_frame", "set the frame the IMU sits on")
        validate_contact_sites(r.contacts, "robot.contacts")
        need(
            not (s.scene.box.enabled or s.scene.support_bar.enabled or s.scene.step.enabled),
            "scene",
            "the box, the support bar and the step are TORO's scenes (robot.model is set)",
        )
    if not derived:
        validate_balancer(c.balancer, "controller.balancer")
    validate_estimator(s.estimator, "estimator")
    step = s.plant.time_step
    for key, period in (
        ("controller.balancer.control_period", c.balancer.control_period),
        ("sensors.period", s.sensors.period),
        ("analysis.log_period", s.analysis.log_period),
    ):
        # A period below the plant's step would tick many times per step (or, at 1e-7
        # s, never finish); one above the run's duration would tick once.
        need(
            period >= step * (1 - 1e-9),
            key,
            f"must be >= 'plant.time_step' ({step} s), got {period}",
        )
        if key != "analysis.log_period":  # (a run shorter than it logs its start only)
            need(period <= s.duration, key, f"must be <= 'duration' ({s.duration} s), got {period}")
    times = [w.time for w in s.planner.com_waypoints]
    need(times == sorted(times), "planner.com_waypoints", "times must be increasing")
    times = [w.time for w in s.planner.hip_waypoints]
    need(times == sorted(times), "planner.hip_waypoints", "times must be increasing")
    names = [e.name for e in s.controller.balancer.end_effectors]
    for i, sched in enumerate(s.planner.end_effectors):
        key = f"planner.end_effectors[{i}]"
        if not derived:
            need(
                sched.name in names,
                f"{key}.name",
                f"unknown end effector '{sched.name}' ({', '.join(names)})",
            )
        for what, items in (
            ("waypoints", sched.waypoints),
            ("wrenches", sched.wrenches),
            ("assignment", sched.assignment),
            ("touchdowns", sched.touchdowns),
        ):
            times = [w.time for w in items]
            need(times == sorted(times), f"{key}.{what}", "times must be increasing")
    cs = s.planner.com_sine
    need(
        cs.amplitude == 0.0 or math.hypot(*cs.axis) > 1e-9,
        "planner.com_sine.axis",
        f"must not be zero (a direction), got {cs.axis}",
    )
    for i, p in enumerate(s.disturbances.pushes):
        need(
            p.body.lower() != "world",
            f"disturbances.pushes[{i}].body",
            "the world body cannot be pushed (name a robot body, or leave it empty: the base)",
        )


def validate_contact_sites(sites: list[ContactSite], key: str = "contacts") -> None:
    """At least one site; each named (uniquely) with a frame (one site per frame), its
    fields within their specs and, for a rectangle, ``cop_x``/``cop_y`` as [min, max]."""

    def need(ok: bool, sub: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"'{key}{sub}': {msg}")

    need(len(sites) >= 1, "", "needs at least one contact")
    names = [c.name for c in sites]
    need(len(set(names)) == len(names), "", f"duplicate names in {names}")
    for i, site in enumerate(sites):
        need(bool(site.name and site.frame), f"[{i}]", "needs a name and a frame")
        check_specs(site, f"{key}[{i}]")
        if site.contact == "rectangle":
            for name in ("cop_x", "cop_y"):
                v = getattr(site, name)
                need(v[0] < v[1], f"[{i}].{name}", f"must be [min, max], min < max, got {v}")
    frames = [(c.body, c.frame) for c in sites]
    for i, f in enumerate(frames):
        need(
            frames.index(f) == i,
            f"[{i}].frame",
            f"'{f[1]}' is also contact {frames.index(f)}'s frame (one end effector per frame)",
        )


def validate_estimator(e: EstimatorConfig, key: str = "estimator") -> None:
    """The fields' specs, and ``load_range`` as [f0, f1] with f0 < f1."""
    check_specs(e, key)
    r = e.load_range
    if not r[0] < r[1]:
        raise ConfigError(f"'{key}.load_range': must be [f0, f1] [N] with 0 <= f0 < f1, got {r}")


def validate_balancer(b: BalancerConfig, key: str = "balancer") -> None:
    """The fields' specs (:func:`check_specs`), then: a base body, at least one end
    effector, each named uniquely on its own frame, and contact rectangles wider than
    twice ``cop_margin``."""

    def need(ok: bool, sub: str, msg: str) -> None:
        if not ok:
            raise ConfigError(f"'{key}.{sub}': {msg}")

    need(bool(b.base_body), "base_body", "set the floating base body (e.g. pelvis)")
    names = [e.name for e in b.end_effectors]
    for i, e in enumerate(b.end_effectors):
        need(bool(e.name), f"end_effectors[{i}].name", "set the end effector's name")
        need(names.count(e.name) == 1, f"end_effectors[{i}].name", f"'{e.name}' is listed twice")
    check_specs(b, key)
    need(
        len(b.end_effectors) >= 1,
        "end_effectors",
        "needs at least one end effector (name, frame and contact of each)",
    )
    frames = [e.frame for e in b.end_effectors]
    for i, e in enumerate(b.end_effectors):
        sub = f"end_effectors[{i}]"
        need(
            frames.index(e.frame) == i,
            f"{sub}.frame",
            f"'{e.frame}' is also {b.end_effectors[frames.index(e.frame)].name}'s frame "
            "(one end effector per frame)",
        )
        if e.contact == "point":
            continue
        for name in ("cop_x", "cop_y"):
            v = getattr(e, name)
            need(v[0] < v[1], f"{sub}.{name}", f"must be [min, max] with min < max, got {v}")
            need(
                v[1] - v[0] > 2 * b.cop_margin,
                f"{sub}.{name}",
                f"rectangle narrower than twice '{key}.cop_margin' ({b.cop_margin} m)",
            )


def load_scenario(
    path: str | Path, overrides: list[str] | None = None, flags: dict[str, str] | None = None
) -> Scenario:
    """Load a scenario file, apply ``dotted.key=YAML`` overrides (``--set``) and the
    overrides of command-line ``flags`` (flag -> ``dotted.key=YAML``, e.g. ``{"--duration":
    "duration=3"}``), check types and ranges.

    Raises:
        ConfigError: naming the dotted key at fault (or the file and line of a YAML
            error) and where the value came from: ``--set``, the flag, the robot's
            settings file or the scenario file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"cannot read scenario file '{path}': {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not a UTF-8 text file (byte {e.start})") from None
    data = _parse_yaml(text, str(path))
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a scenario file must be a YAML mapping")
    own = copy.deepcopy(data)
    labelled = [(ov, "--set") for ov in overrides or []]
    labelled += [(ov, flag) for flag, ov in (flags or {}).items()]
    # The robot's settings are merged before the other overrides, so that these can
    # address the settings' lists by item (``controller.balancer.end_effectors[r_hand]``).
    robot_first = [x for x in labelled if x[0].lstrip().startswith("robot.")]
    for ov, label in robot_first:
        _labelled(label, apply_override, data, ov)
    settings: dict = {}
    if len(robot_first) < len(labelled):
        settings = _settings_data(data, str(path))
        data = _merged(settings, data)
    for ov, label in labelled:
        if not ov.lstrip().startswith("robot."):
            _labelled(label, apply_override, data, ov)
    set_keys = [(ov.partition("=")[0].strip().partition("[")[0], label) for ov, label in labelled]
    return scenario_from_data(data, source=str(path), set_keys=set_keys, own=own)


def _labelled(label: str, f: Any, *args: Any) -> Any:
    """``f(*args)``, its ConfigError's ``--set`` prefix replaced by ``label`` (a flag)."""
    try:
        return f(*args)
    except ConfigError as e:
        msg = str(e)
        if label != "--set" and msg.startswith("--set"):
            msg = label + msg[len("--set") :]
        raise ConfigError(msg) from None


def _has_key(data: Any, key: str) -> bool:
    """Whether raw YAML ``data`` sets the dotted ``key`` (``a.b[2].c``; ``[NAME]`` by
    name)."""
    node = data
    for part in re.findall(r"[^.\[\]]+|\[[^\]]*\]", key):
        if part.startswith("["):
            sel = part[1:-1]
            if not isinstance(node, list):
                return False
            if sel.lstrip("-").isdigit():
                k = int(sel)
                if not -len(node) <= k < len(node):
                    return False
                node = node[k]
            else:
                node = next((x for x in node if isinstance(x, dict) and x.get("name") == sel), None)
                if node is None:
                    return False
        else:
            if not isinstance(node, dict) or part not in node:
                return False
            node = node[part]
    return True


def _blame(
    source: str,
    error: ConfigError,
    set_keys: list[tuple[str, str]],
    own: dict | None = None,
    settings: tuple[str, dict] | None = None,
) -> ConfigError:
    """``error`` prefixed by where its key came from: ``--set`` (or the flag) when an
    override set that key (or a mapping or list above it); else the robot's settings
    file when the key is in ``settings`` (path, raw data) but not in the scenario's
    ``own`` raw data; else ``source``."""
    m = re.match(r"'([^']+)'", str(error))
    key = m.group(1) if m else ""
    # The key at fault, then the other keys a check across fields names ('duration').
    involved = [key, *re.findall(r"'([A-Za-z_][\w.\[\]]*)'", str(error))[1:]]
    for k, label in set_keys:
        if any(x == k or x.startswith((k + ".", k + "[")) for x in involved if x):
            return ConfigError(f"{label}: {error}")
    if settings is not None and key and not _has_key(own or {}, key):
        path, sdata = settings
        if _has_key(sdata, key):
            return ConfigError(f"{path}: {error}")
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


def _settings_path(data: dict, source: str = "<data>") -> Path | None:
    """The robot settings file a scenario's raw ``data`` stands on, or None (a described
    robot without one: derived at build time)."""
    robot = data.get("robot") or {}
    settings = robot.get("settings", "") if isinstance(robot, dict) else ""
    if not isinstance(settings, str):
        raise ConfigError(f"{source}: 'robot.settings': expected a file name, got {settings!r}")
    if settings:
        path = Path(settings)
        if not path.is_absolute() and source not in ("<data>", ""):
            path = Path(source).parent / path
        return path
    if isinstance(robot, dict) and robot.get("model"):
        return None
    return toro_settings_path()


def _settings_data(data: dict, source: str = "<data>") -> dict:
    path = _settings_path(data, source)
    return {} if path is None else load_settings(path)


def with_robot_settings(data: dict, source: str = "<data>") -> dict:
    """The scenario's raw ``data`` on top of its robot's settings file."""
    return _merged(_settings_data(data, source), data)


def scenario_from_data(
    data: dict,
    source: str = "<data>",
    set_keys: list[tuple[str, str]] | None = None,
    own: dict | None = None,
) -> Scenario:
    """Build a Scenario from raw (already parsed) YAML data on top of its robot's
    settings (:func:`with_robot_settings`). Errors name where the key came from: the
    label (``--set`` or a flag) of an entry of ``set_keys`` ((dotted key, label) of the
    overrides), the robot's settings file for a key only it sets, else ``source``
    (``own``: the scenario file's raw data, by default ``data``)."""
    keys = set_keys or []
    own = data if own is None else own
    spath = _settings_path(data, source)
    sdata = {} if spath is None else load_settings(spath)
    settings = None if spath is None else (str(spath), sdata)
    data = _merged(sdata, data)
    try:
        _check(Scenario, data, "")
    except ConfigError as e:
        raise _blame(source, e, keys, own, settings) from None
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
    # Where a key came from, for the checks that only the model can do (build time).
    scenario.blame = lambda e: _blame(source, e, keys, own, settings)  # type: ignore[attr-defined]
    try:
        validate_scenario(scenario)
    except ConfigError as e:
        raise _blame(source, e, keys, own, settings) from None
    return scenario
