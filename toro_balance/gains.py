"""Gains a robot can take: the discrete-time limit of the null-space joint PD (39), and
a working :class:`BalancerConfig` derived from a plant the project has never seen.

The discrete-time model (one joint of inertia ``I``, the balancer's period ``dt``): the
balancer's torque ``tau_k = -K q_k - D qdot_k`` is computed at a tick from the state of
that tick and acts on the plant during the next step (Drake updates every discrete
state of one instant from the same old state, so the plant steps with the previous
tick's output: one period of delay); the plant integrates semi-implicitly,
``qdot_{k+1} = qdot_k + dt tau / I``, ``q_{k+1} = q_k + dt qdot_{k+1}``. With
``alpha = K dt^2 / I`` and ``beta = D dt / I`` the characteristic polynomial is
``z^3 - 2 z^2 + (1 + alpha + beta) z - beta``; Jury's test gives it all roots inside
the unit circle iff ``0 < beta < 1`` and ``alpha < beta (1 - beta)``, i.e.

    K < I / (4 dt^2)   and   D_min(K) < D < D_max(K),
    D_min/max = (I / dt) (1 -/+ sqrt(1 - 4 K dt^2 / I)) / 2.

(``K = 0``: ``0 <= D < I / dt``, the position then drifts but does not grow.) The
joint inertia used is the diagonal entry ``M_jj`` of the mass matrix at the model's
default state: what the joint moves with every other degree of freedom held, which for
a distal joint (a wrist, an ankle of a lifted foot) is the light limb beyond it.
"""

from __future__ import annotations

import dataclasses as dc
import math
from typing import Any

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from .config import (
    BalancerConfig,
    ContactSite,
    EndEffectorConfig,
    _hand_defaults,
    validate_contact_sites,
)
from .errors import ConfigError
from .loading import robot_instance


def pd_damping_range(K: float, inertia: float, dt: float) -> tuple[float, float] | None:
    """(D_min, D_max) of the damping that keeps a joint PD with stiffness ``K`` stable at
    period ``dt`` on a joint of ``inertia`` (module docstring); None when no damping
    does (``K >= I / (4 dt^2)``)."""
    alpha = K * dt * dt / inertia
    if alpha >= 0.25:
        return None
    r = math.sqrt(1.0 - 4.0 * alpha)
    scale = inertia / dt
    return 0.5 * scale * (1.0 - r), 0.5 * scale * (1.0 + r)


def pd_stable(K: float, D: float, inertia: float, dt: float) -> bool:
    """Whether the joint PD (K, D) is stable at period ``dt`` (module docstring)."""
    if K == 0.0:
        return 0.0 <= D < inertia / dt
    rng = pd_damping_range(K, inertia, dt)
    return rng is not None and rng[0] < D < rng[1]


def joint_inertias(M: np.ndarray, joint_v: np.ndarray) -> np.ndarray:
    """The diagonal of the mass matrix ``M`` at the velocity indices ``joint_v``."""
    return np.ascontiguousarray(np.diag(M)[joint_v])


def null_gain_problem(K: float, D: float, inertia: float, dt: float) -> str:
    """'' when the joint PD (K, D) is stable (module docstring), else what is wrong and
    the limit, in one phrase."""
    if pd_stable(K, D, inertia, dt):
        return ""
    k_max = inertia / (4.0 * dt * dt)
    if K >= k_max:
        return f"K_null {K:g} is at or above the discrete-time limit {k_max:.3g} N m/rad"
    if K == 0.0:
        return f"D_null {D:g} is at or above the discrete-time limit {inertia / dt:.3g} N m s/rad"
    lo, hi = pd_damping_range(K, inertia, dt)  # type: ignore[misc]
    if D >= hi:
        return (
            f"D_null {D:g} is at or above the discrete-time limit {hi:.3g} N m s/rad "
            f"(with K_null {K:g})"
        )
    return (
        f"D_null {D:g} is at or below the {lo:.3g} N m s/rad the one-period delay needs "
        f"with K_null {K:g}"
    )


# TORO, for which Table 1's gains were chosen (models/toro, the default posture): mass
# [kg], centroidal rotational inertia's diagonal [kg m^2], CoM height [m], and the
# width of the sole rectangle of Table 1 [m].
TORO_MASS = 76.4
TORO_CENTROIDAL_INERTIA = (16.96, 15.24, 2.95)
TORO_COM_HEIGHT = 0.956
TORO_SOLE_WIDTH = 0.09
GRAVITY = 9.81
# The design targets of the CoM and hip impedances (19): per axis a natural frequency,
# relative to the robot's pendulum frequency omega_0 = sqrt(g / h) (h the CoM height
# above the ground contacts), and a damping ratio. The ratios are Table 1's on TORO:
# K_c (1500, 1500, 3000) N/m on 76.4 kg at h = 0.956 m is omega = (1.38, 1.38, 1.96)
# omega_0; L_c (200, 100, 100) N m/rad on its centroidal inertia (16.96, 15.24, 2.95)
# kg m^2 is (1.07, 0.80, 1.82) omega_0. A robot of another size keeps them: the
# impedance acts on the pendulum's own time scale. Table 1's damping is a ratio of
# 0.25 / 0.15 / 0 (CoM x, y, z) and 0.13 / 0.22 / 0.29 (hip), low because TORO's joint
# friction adds damping (its settings raise D_c to ratio 0.4); a simulated robot has no
# such friction, and a heavier humanoid with the scaled 0.15 swung sideways after a
# push, still 5 mm off 3 s later. DAMPING_RATIO 0.5 on every axis overshoots a step by
# 16 % at most and leaves the ankle strategy most of its speed.
DAMPING_RATIO = 0.5


def _table1_frequency_ratios() -> tuple[np.ndarray, np.ndarray]:
    """Table 1's CoM and hip natural frequencies on TORO over its pendulum frequency."""
    t1 = BalancerConfig()
    w0 = math.sqrt(GRAVITY / TORO_COM_HEIGHT)
    com = np.sqrt(np.asarray(t1.K_c) / TORO_MASS) / w0
    hip = np.sqrt(np.asarray(t1.L_c) / np.asarray(TORO_CENTROIDAL_INERTIA)) / w0
    return com, hip


def impedance_from_targets(
    mass: float,
    inertia: np.ndarray,
    com_height: float,
    damping_ratio: float = DAMPING_RATIO,
) -> tuple[list[float], list[float], list[float], list[float]]:
    """(K_c, D_c, L_c, B_c) of (19) from the design targets: natural frequencies per axis
    of Table 1's ratios to omega_0 = sqrt(g / com_height) (module constants), the damping
    ratio ``damping_ratio`` on every axis: K = m omega^2, D = 2 zeta m omega for the CoM
    (mass ``mass``), L = I omega^2, B = 2 zeta I omega for the hip (centroidal inertia
    ``inertia`` (3,))."""
    w0 = math.sqrt(GRAVITY / com_height)
    r_com, r_hip = _table1_frequency_ratios()
    w_c, w_h = r_com * w0, r_hip * w0
    I = np.asarray(inertia, dtype=float)
    return (
        [float(v) for v in mass * w_c**2],
        [float(v) for v in 2.0 * damping_ratio * mass * w_c],
        [float(v) for v in I * w_h**2],
        [float(v) for v in 2.0 * damping_ratio * I * w_h],
    )


def derive_balancer_config(
    plant: MultibodyPlant,
    base_body: str,
    contacts: list[ContactSite],
    *,
    model_instance: ModelInstanceIndex | None = None,
    servo_joints: list[str] | None = None,
    damping_ratio: float = DAMPING_RATIO,
) -> BalancerConfig:
    """A working :class:`BalancerConfig` for a robot the project has never seen.

    From the finalized ``plant`` at its default state (the standing posture):

    * the CoM and hip impedances ``K_c``, ``D_c``, ``L_c``, ``B_c`` of (19) from design
      targets (:func:`impedance_from_targets`): per axis the natural frequency Table 1
      gives TORO relative to its pendulum frequency sqrt(g / h), here with the robot's
      CoM height h above its lowest contact, mass and centroidal inertia, and the
      damping ratio ``damping_ratio`` (default 0.5, module docstring);
    * the end-effector impedances: Table 1's (TORO's) scaled by the robot's mass over
      TORO's (the same natural frequencies and damping ratios);
    * ``f_min``: Table 1's scaled by the mass (balancing contacts 50 N, others 20 N for
      TORO); the CoP margin and the contact-loss polygon margin: TORO's scaled by the
      smallest sole width over TORO's 9 cm (by the CoM height over TORO's when every
      contact is a point); the contact-loss distance TORO's 2 cm, not scaled;
    * the null-space gains of (39): Table 1's scaled by the mass, and per joint lowered
      to a stable pair with margin at the control period (``D <= I / (2 dt)`` and
      ``K dt^2 / I <= beta (1 - beta) / 2``, module docstring), in
      ``K_null_joints`` / ``D_null_joints``;
    * torque limits: the plant's actuator effort limits (the balancer reads them).

    Args:
        plant: a finalized plant holding the robot.
        base_body: the floating base body (the paper's hip frame).
        contacts: the end effectors (:class:`ContactSite`), in the balancer's order.
        model_instance: the robot in ``plant`` (default: the only one with DoFs).
        servo_joints: joints the plant's own PD holds (the balancer gives them no torque).

    Raises:
        ConfigError: unknown base body or frame, a contact type or sole it cannot use.
    """
    if not plant.is_finalized():
        raise ConfigError("derive_balancer_config: finalize the plant first")
    instance = robot_instance(plant, model_instance, "derive_balancer_config")
    if not plant.HasBodyNamed(base_body, instance):
        raise ConfigError(f"derive_balancer_config: the robot has no body '{base_body}'")
    validate_contact_sites(contacts)
    for i, c in enumerate(contacts):
        if not plant.HasFrameNamed(c.frame, instance):
            raise ConfigError(f"'contacts[{i}].frame': the robot has no frame '{c.frame}'")
    ctx = plant.CreateDefaultContext()
    bodies = list(plant.GetBodyIndices(instance))
    for b in bodies:
        m_b = plant.get_body(b).get_mass(ctx)
        if not m_b >= 0.0:
            raise ConfigError(
                f"derive_balancer_config: body '{plant.get_body(b).name()}' has mass {m_b} kg"
            )
    mass = plant.CalcTotalMass(ctx, [instance])
    com = plant.CalcCenterOfMassPositionInWorld(ctx, [instance])
    inertia = plant.CalcSpatialInertia(ctx, plant.world_frame(), bodies).Shift(com)
    I_c = np.diag(inertia.CalcRotationalInertia().CopyToFullMatrix3())
    s_m = mass / TORO_MASS
    widths = [
        min(c.cop_x[1] - c.cop_x[0], c.cop_y[1] - c.cop_y[0])
        for c in contacts
        if c.contact == "rectangle"
    ]
    lowest = min(plant.GetFrameByName(c.frame, instance).CalcPoseInWorld(ctx).translation()[2]
                 for c in contacts)  # fmt: skip
    s_len = min(widths) / TORO_SOLE_WIDTH if widths else (com[2] - lowest) / TORO_COM_HEIGHT
    M = plant.CalcMassMatrix(ctx)
    for j in plant.GetJointIndices(instance):
        joint = plant.get_joint(j)
        if joint.num_velocities() == 1 and joint.name() not in (servo_joints or []):
            if not M[joint.velocity_start(), joint.velocity_start()] > 0.0:
                raise ConfigError(
                    f"derive_balancer_config: joint '{joint.name()}' moves no mass (its "
                    "inertia is 0): give its links mass or list it in servo_joints"
                )
    if not com[2] - lowest > 0.0:
        raise ConfigError(
            "derive_balancer_config: the CoM is not above the contacts in the standing "
            f"posture (height {com[2] - lowest:.3g} m): place the robot first (stand_on_ground)"
        )
    if not 0.0 < damping_ratio <= 2.0:
        raise ConfigError(f"derive_balancer_config: damping_ratio {damping_ratio} is not in (0, 2]")
    K_c, D_c, L_c, B_c = impedance_from_targets(mass, I_c, com[2] - lowest, damping_ratio)
    table1 = BalancerConfig()
    foot0 = EndEffectorConfig()
    hand0 = _hand_defaults()
    ees = []
    for c in contacts:
        ref = foot0 if c.balancing else hand0
        ees.append(
            dc.replace(
                ref,
                name=c.name,
                frame=c.frame,
                contact=c.contact,
                cop_x=list(c.cop_x) if c.contact == "rectangle" else list(ref.cop_x),
                cop_y=list(c.cop_y) if c.contact == "rectangle" else list(ref.cop_y),
                K=[s_m * v for v in ref.K],
                D=[s_m * v for v in ref.D],
                L=[s_m * v for v in ref.L],
                B=[s_m * v for v in ref.B],
                f_min=s_m * ref.f_min,
                balance=[1.0] * 6 if c.balancing else [0.0] * 6,
                free=not c.balancing,
            )
        )
    cfg = dc.replace(
        table1,
        base_body=base_body,
        K_c=K_c,
        D_c=D_c,
        L_c=L_c,
        B_c=B_c,
        end_effectors=ees,
        servo_joints=list(servo_joints or []),
        K_null=s_m * table1.K_null,
        D_null=s_m * table1.D_null,
        cop_margin=s_len * table1.cop_margin if widths else 0.0,
        # (Not scaled with the robot: the estimate's and the feet's drift that the
        # distance must stand clear of are millimetres on any robot; Go2's 6 mm, scaled by
        # its CoM height, declared a foot lost during a lateral push and it rolled over.)
        contact_loss_distance=table1.contact_loss_distance,
        contact_loss_polygon_margin=s_len * table1.contact_loss_polygon_margin,
    )
    cfg.K_null_joints, cfg.D_null_joints = _stable_null_gains(plant, M, instance, cfg)
    return cfg


def _stable_null_gains(
    plant: MultibodyPlant, M: np.ndarray, instance: Any, cfg: BalancerConfig
) -> tuple[dict[str, float], dict[str, float]]:
    """Per-joint (K, D) where the uniform ``cfg.K_null`` / ``cfg.D_null`` would leave a
    joint with less than a factor 2 of margin to its discrete-time limit (its inertia
    the diagonal of the mass matrix ``M``): D at most ``I / (2 dt)`` (half the limit
    with K = 0), then K at most half of what that D allows."""
    dt = cfg.control_period
    K_j: dict[str, float] = {}
    D_j: dict[str, float] = {}
    servo = set(cfg.servo_joints)
    for j in plant.GetJointIndices(instance):
        joint = plant.get_joint(j)
        if joint.num_velocities() != 1 or joint.name() in servo:
            continue
        inertia = float(M[joint.velocity_start(), joint.velocity_start()])
        D = min(cfg.D_null, 0.5 * inertia / dt)
        beta = D * dt / inertia
        K = min(cfg.K_null, 0.5 * beta * (1.0 - beta) * inertia / (dt * dt))
        if D < cfg.D_null:
            D_j[joint.name()] = D
        if K < cfg.K_null:
            K_j[joint.name()] = K
    return K_j, D_j
