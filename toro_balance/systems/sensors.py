"""Simulated sensors: IMU, joint encoders, ankle force/torque and contact-load sensors.

Noise is white (Gaussian) per 1 kHz sample, drawn from a generator seeded by
(seed, sensor, sample index), so a run is reproducible and the outputs are pure
functions of time and state (no lag, no state). The IMU's gyro bias is a random walk
from t = 0, summed from the same kind of draws.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (
    BasicVector,
    Context,
    Diagram,
    DiagramBuilder,
    OutputPort,
)
from pydrake.systems.primitives import MatrixGain, Multiplexer

from ..config import EncoderConfig, FtConfig, ImuConfig, SensorsConfig
from ..errors import ConfigError
from .leaf import Leaf
from .monitor import environment_contacts

_IMU, _ENC, _FT, _BIAS = 1, 2, 3, 4


_BLOCK = 512  # samples drawn per generator call


def _normal_block(seed: int, stream: int, size: int, blk: int) -> np.ndarray:
    """Block ``blk`` (``_BLOCK`` x ``size``) of the standard normal samples of (seed,
    stream): a counter-based generator (Philox) keyed by (seed, stream), its counter
    the block index."""
    bitgen = np.random.Philox(
        key=np.array([seed & 0xFFFFFFFFFFFFFFFF, stream], dtype=np.uint64),
        counter=np.array([blk, 0, 0, 0], dtype=np.uint64),
    )
    return np.random.Generator(bitgen).standard_normal((_BLOCK, size))


def _normal(seed: int, stream: int, k: int, size: int) -> np.ndarray:
    """Standard normal samples for sample index ``k`` of (seed, stream), from
    :func:`_normal_block`, so the draw is a pure function of (seed, stream, size, k) and
    does not depend on how often or in which order outputs are evaluated. (The
    definition: the sensors keep their current block, :class:`_ScaledNoise`.)"""
    blk, row = divmod(max(k, 0), _BLOCK)
    return _normal_block(seed, stream, size, blk)[row]


class _ScaledNoise:
    """``scale * _normal(seed, stream, k, scale.size)`` for one sensor, its current block
    kept (a memo of a pure function of k: the same floats, one numpy operation and one
    cache lookup less per sample; (block index, block, its rows as lists or None)
    replaced as one tuple)."""

    def __init__(self, seed: int, stream: int, scale: np.ndarray | list[float]) -> None:
        self._seed, self._stream, self._scale = seed, stream, np.asarray(scale, dtype=float)
        self._memo: tuple[int, np.ndarray, list | None] = (-1, np.zeros(0), None)

    def _at(self, k: int) -> tuple[tuple[int, np.ndarray, list | None], int]:
        blk, row = divmod(max(k, 0), _BLOCK)
        memo = self._memo
        if memo[0] != blk:
            block = _normal_block(self._seed, self._stream, self._scale.size, blk)
            memo = self._memo = (blk, self._scale * block, None)
        return memo, row

    def row(self, k: int) -> np.ndarray:
        memo, row = self._at(k)
        return memo[1][row]

    def row_list(self, k: int) -> list[float]:
        """:meth:`row` as a list of floats (the block converted once)."""
        memo, row = self._at(k)
        if memo[2] is None:
            memo = self._memo = (memo[0], memo[1], memo[1].tolist())
        assert memo[2] is not None
        return memo[2][row]


class _BiasWalk:
    """The gyro bias at sample k: the random walk ``scale * sum_{j < k} n_j`` of the
    standard normal 3-vectors n_j of stream ``_BIAS``, summed in order. A pure function
    of (seed, scale, k) like the white noise; the sums of the current block are kept
    (as lists) with the sum carried into it, so going forward costs one row lookup
    (going back in time sums again from sample 0)."""

    _ZERO = (0.0, 0.0, 0.0)

    def __init__(self, seed: int, scale: float) -> None:
        self._seed, self._scale = seed, scale
        self._restart()

    def _restart(self) -> None:
        self._blk, self._sums = -1, np.zeros((1, 3))
        self._rows: list[list[float]] = []

    def at(self, k: int) -> Sequence[float]:
        """The bias at sample k (do not modify it)."""
        if k <= 0 or self._scale == 0.0:
            return self._ZERO
        blk, row = divmod(k - 1, _BLOCK)  # k - 1: the last sample in the sum
        if blk != self._blk:
            if blk < self._blk:
                self._restart()
            while self._blk < blk:
                self._blk += 1
                steps = self._scale * _normal_block(self._seed, _BIAS, 3, self._blk)
                self._sums = np.cumsum(np.vstack((self._sums[-1:], steps)), axis=0)[1:]
            self._rows = self._sums.tolist()
        return self._rows[row]


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product of quaternions (w, x, y, z), in floats."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _qexp(ax: float, ay: float, az: float) -> tuple[float, float, float, float]:
    """The unit quaternion of the rotation by |a| about a / |a| (axis-angle a)."""
    a = math.sqrt(ax * ax + ay * ay + az * az)
    if a < 1e-14:
        return (1.0, 0.5 * ax, 0.5 * ay, 0.5 * az)
    s = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), s * ax, s * ay, s * az)


class Imu(Leaf):
    """IMU on a frame of the robot: orientation and angular velocity.

    Output ``imu``: (quat_WI (w, x, y, z), w >= 0, w_I) - the frame's orientation in
    world, disturbed by white orientation noise and a yaw drift about the world's
    vertical (``yaw_drift_rate``, the paper's magnetometer trouble), and its angular
    velocity in the IMU frame with white noise plus a random-walk bias.

    The bias walk is a pure function of time, like the white noise: at sample k it is
    ``gyro_bias_walk sqrt(period)`` times the sum of k standard normal draws (a random
    walk started at t = 0, each step taken at a sample and held until the next), so the
    output has no state and needs no per-sample event.
    The arithmetic is in floats (quaternion products), which for one frame costs a
    fraction of numpy's per-call overhead.

    .. pydrake_system::

        name: Imu
        input_ports:
        - plant_state
        output_ports:
        - imu
    """

    def __init__(
        self, plant: MultibodyPlant, frame: str, config: ImuConfig, seed: int, period: float
    ) -> None:
        super().__init__()
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._frame = plant.GetFrameByName(frame)
        self.frame_name = frame
        self._cfg = config
        self._seed = seed
        self._dt = period
        # White orientation noise (3, [rad]) and gyro noise (3, [rad/s]) per sample.
        c = math.radians(config.orientation_noise_deg)
        self._noise = _ScaledNoise(seed, _IMU, [c] * 3 + [config.gyro_noise] * 3)
        self._walk = _BiasWalk(seed, config.gyro_bias_walk * math.sqrt(period))
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        # The frame's body is the floating base (TORO's IMU on the pelvis): its pose and
        # angular velocity are read off the state (a quaternion joint's q = (quat_WB,
        # p_WB), v = (w_WB, v_WB), both in world), without a kinematics pass.
        body = self._frame.body()
        self._from_state = body.is_floating_base_body() and body.has_quaternion_dofs()
        if self._from_state:
            q0 = body.floating_positions_start()
            w0 = plant.num_positions() + body.floating_velocities_start_in_v()
            self._qw_rows = np.r_[q0 : q0 + 4, w0 : w0 + 3]  # quat_WB, w_WB in x
            q_BI = self._frame.GetFixedPoseInBodyFrame().rotation().ToQuaternion()
            self._q_BI = (q_BI.w(), q_BI.x(), q_BI.y(), q_BI.z())
        self.DeclareVectorOutputPort("imu", 7, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        t = context.get_time()
        k = int(round(t / self._dt))
        x = self._state.Eval(context)
        if self._from_state:
            qw, qx, qy, qz, wx, wy, wz = x[self._qw_rows].tolist()
            s = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            q = _qmul((qw * s, qx * s, qy * s, qz * s), self._q_BI)
        else:
            self._plant.SetPositionsAndVelocities(self._ctx, x)
            R_WI = self._frame.CalcPoseInWorld(self._ctx).rotation().ToQuaternion()
            q = (R_WI.w(), R_WI.x(), R_WI.y(), R_WI.z())
            wx, wy, wz = self._frame.CalcSpatialVelocityInWorld(self._ctx).rotational().tolist()
        n = self._noise.row_list(k)  # (scaled: orientation, then gyro)
        q_meas = _qmul(q, _qexp(n[0], n[1], n[2]))
        if self._cfg.yaw_drift_rate != 0.0:
            half = 0.5 * self._cfg.yaw_drift_rate * t
            q_meas = _qmul((math.cos(half), 0.0, 0.0, math.sin(half)), q_meas)
        mw, mx, my, mz = q_meas
        s = 1.0 / math.sqrt(mw * mw + mx * mx + my * my + mz * mz)
        if mw < 0.0:
            s = -s
        # w_I = R_WI^T w_W, with R_WI from the true (noise-free) orientation q.
        w, a, b, d = q
        r = (
            1 - 2 * (b * b + d * d), 2 * (a * b - w * d), 2 * (a * d + w * b),
            2 * (a * b + w * d), 1 - 2 * (a * a + d * d), 2 * (b * d - w * a),
            2 * (a * d - w * b), 2 * (b * d + w * a), 1 - 2 * (a * a + b * b),
        )  # fmt: skip
        # The walk holds between samples: at t_k it has k steps, just after t_k k + 1.
        walk = self._walk.at(math.ceil(t / self._dt - 1e-6))
        b0, b1, b2 = self._cfg.gyro_bias
        bias = (walk[0] + b0, walk[1] + b1, walk[2] + b2)
        output.SetFromVector(
            [
                mw * s,
                mx * s,
                my * s,
                mz * s,
                r[0] * wx + r[3] * wy + r[6] * wz + n[3] + bias[0],
                r[1] * wx + r[4] * wy + r[7] * wz + n[4] + bias[1],
                r[2] * wx + r[5] * wy + r[8] * wz + n[5] + bias[2],
            ]
        )


class JointEncoders(Leaf):
    """Joint positions and velocities of the named 1-DoF joints, with white noise.

    Output ``joint_state``: (q, qdot) in the order of ``joint_names``.

    .. pydrake_system::

        name: JointEncoders
        input_ports:
        - plant_state
        output_ports:
        - joint_state
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        joint_names: list[str],
        config: EncoderConfig,
        seed: int,
        period: float,
        model_instance: ModelInstanceIndex | None = None,
    ) -> None:
        super().__init__()
        args = () if model_instance is None else (model_instance,)
        joints = [plant.GetJointByName(n, *args) for n in joint_names]
        self._qi = np.array([j.position_start() for j in joints])
        self._vi = np.array([plant.num_positions() + j.velocity_start() for j in joints])
        self._cfg = config
        self._seed = seed
        self._dt = period
        self._n = len(joints)
        self._rows = np.concatenate((self._qi, self._vi))  # (q, qdot) in x
        self._noise = _ScaledNoise(
            seed, _ENC, np.repeat([config.position_noise, config.velocity_noise], self._n)
        )
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        self.DeclareVectorOutputPort("joint_state", 2 * self._n, self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        x = self._state.Eval(context)
        k = int(round(context.get_time() / self._dt))
        output.SetFromVector(x[self._rows] + self._noise.row(k))


class AnkleForceTorque(Leaf):
    """6-axis force/torque sensors read from weld-joint reactions.

    Output ``wrenches``: per sensor (f, tau) [N, N m], the wrench that the part below the
    sensor (sole plate and ground) applies to the foot, about and in the sensor frame
    (the weld's joint frame), with white noise.

    .. pydrake_system::

        name: AnkleForceTorque
        input_ports:
        - reaction_forces
        output_ports:
        - wrenches
    """

    def __init__(
        self, plant: MultibodyPlant, welds: list[str], config: FtConfig, seed: int, period: float
    ) -> None:
        super().__init__()
        self._idx = [int(plant.GetJointByName(w).index()) for w in welds]
        self._cfg = config
        self._noise = _ScaledNoise(
            seed, _FT, np.tile([config.force_noise] * 3 + [config.torque_noise] * 3, len(welds))
        )
        self._seed = seed
        self._dt = period
        self._in = self.DeclareAbstractInputPort(
            "reaction_forces", AbstractValue.Make([SpatialForce()])
        )
        self.DeclareVectorOutputPort("wrenches", 6 * len(welds), self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        reactions = self._in.Eval(context)
        k = int(round(context.get_time() / self._dt))
        noise = self._noise.row_list(k)
        # Each reaction is on the plate (child) by the foot, at and in the joint frame,
        # coefficients (tau, f); the sensor reads (f, tau) on the foot: negated, swapped.
        # (In floats: two sensors cost less than numpy's per-call overhead.)
        out = []
        for j, i in enumerate(self._idx):
            m0, m1, m2, f0, f1, f2 = reactions[i].get_coeffs().tolist()
            n0, n1, n2, n3, n4, n5 = noise[6 * j : 6 * j + 6]
            out += (n0 - f0, n1 - f1, n2 - f2, n3 - m0, n4 - m1, n5 - m2)
        output.SetFromVector(out)


class ContactLoads(Diagram):
    """The measured normal load per end effector, from the force/torque sensors and,
    optionally, tactile pads.

    Input ``wrenches`` (6 per sensor, as :class:`AnkleForceTorque` outputs them, the
    sensor's z axis along the contact normal); with ``tactile``, input ``tactile_loads``
    (one per end effector, as :class:`ContactLoadSensor` outputs them). Output
    ``contact_loads`` (one per end effector) [N]: the sensor's f_z for an end effector
    with a sensor (``sensor_of`` maps end-effector index -> sensor index), the tactile
    reading for one in ``tactile``, NaN for the others (not measured).

    A Diagram around Drake's ``Multiplexer`` and ``MatrixGain`` (no Python at run time):
    a selection matrix whose row for an end effector without a sensor is NaN (NaN times
    a reading is NaN).

    .. pydrake_system::

        name: ContactLoads
        input_ports:
        - wrenches
        - tactile_loads (only with tactile)
        output_ports:
        - contact_loads
    """

    def __init__(
        self,
        num_ee: int,
        sensor_of: dict[int, int],
        num_sensors: int,
        tactile: list[int] | None = None,
    ) -> None:
        super().__init__()
        tactile = list(tactile or [])
        n_in = 6 * num_sensors + (num_ee if tactile else 0)
        D = np.full((num_ee, n_in), np.nan)
        for i, j in sensor_of.items():
            D[i] = 0.0
            D[i, 6 * j + 2] = 1.0
        for i in tactile:
            D[i] = 0.0
            D[i, 6 * num_sensors + i] = 1.0
        builder = DiagramBuilder()
        gain = builder.AddNamedSystem("select_fz", MatrixGain(D))
        if tactile:
            mux = builder.AddNamedSystem("mux", Multiplexer([6 * num_sensors, num_ee]))
            builder.Connect(mux.get_output_port(), gain.get_input_port())
            builder.ExportInput(mux.get_input_port(0), "wrenches")
            builder.ExportInput(mux.get_input_port(1), "tactile_loads")
        else:
            builder.ExportInput(gain.get_input_port(), "wrenches")
        builder.ExportOutput(gain.get_output_port(), "contact_loads")
        builder.BuildInto(self)
        self.set_name("contact_loads")


class ContactLoadSensor(Leaf):
    """Normal load per end effector from the plant's contact results: what a foot
    force sensor or pressure insole measures, for robots without an ankle F/T weld.

    Output ``contact_loads`` (one per end effector) [N]: the environment's contact
    forces on the end effector's body, summed, along the contact frame's z axis, with
    white noise of ``FtConfig.force_noise``.

    .. pydrake_system::

        name: ContactLoadSensor
        input_ports:
        - plant_state
        - contact_results
        output_ports:
        - contact_loads
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        model_instance: ModelInstanceIndex,
        ee_frames: list[str],
        config: FtConfig,
        seed: int,
        period: float,
    ) -> None:
        super().__init__()
        from pydrake.multibody.plant import ContactResults  # noqa: PLC0415

        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._frames = [plant.GetFrameByName(f, model_instance) for f in ee_frames]
        self._ee_of: dict[int, list[int]] = {}
        for i, f in enumerate(self._frames):
            self._ee_of.setdefault(int(f.body().index()), []).append(i)
        self._robot = {int(b) for b in plant.GetBodyIndices(model_instance)}
        self._noise = _ScaledNoise(seed, _FT, [config.force_noise] * len(ee_frames))
        self._dt = period
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        self.DeclareVectorOutputPort("contact_loads", len(ee_frames), self._calc)

    def _calc(self, context: Context, output: BasicVector) -> None:
        f = np.zeros((len(self._frames), 3))
        for mine, fx, fy, fz, *_ in environment_contacts(self._contacts.Eval(context), self._robot):
            for i in self._ee_of.get(mine, ()):
                f[i] += (fx, fy, fz)
        self._plant.SetPositions(self._ctx, self._state.Eval(context)[: self._nq])
        loads = [
            float(frame.CalcPoseInWorld(self._ctx).rotation().matrix()[:, 2] @ f[i])
            for i, frame in enumerate(self._frames)
        ]
        k = int(round(context.get_time() / self._dt))
        output.SetFromVector(np.array(loads) + self._noise.row(k))


@dataclass
class SensorPorts:
    """What :func:`AddSensors` returns: the systems and their outputs."""

    imu: Imu
    encoders: JointEncoders
    contact_loads: ContactLoadSensor | None
    imu_output: OutputPort
    joint_state: OutputPort
    contact_loads_output: OutputPort | None


def AddSensors(
    builder: DiagramBuilder,
    plant: MultibodyPlant,
    model_instance: ModelInstanceIndex,
    joint_names: list[str],
    imu_frame: str,
    config: SensorsConfig | None = None,
    *,
    contact_frames: list[str] | None = None,
    prefix: str = "",
) -> SensorPorts:
    """Add an IMU on ``imu_frame``, joint encoders of ``joint_names`` (in that order: the
    balancer's, ``MultiContactBalancer.model.joint_names()``) and, with
    ``contact_frames``, a :class:`ContactLoadSensor` for those end effectors, all fed
    from ``plant``'s state (and contact results).

    Raises:
        ConfigError: an unknown frame or joint, naming it.
    """
    cfg = config or SensorsConfig()
    if not plant.HasFrameNamed(imu_frame, model_instance):
        raise ConfigError(f"AddSensors: the robot has no frame '{imu_frame}' for the IMU")
    for name in joint_names:
        if not plant.HasJointNamed(name, model_instance):
            raise ConfigError(f"AddSensors: the robot has no joint '{name}'")
    for f in contact_frames or []:
        if not plant.HasFrameNamed(f, model_instance):
            raise ConfigError(f"AddSensors: the robot has no frame '{f}' for a contact load")
    frame = plant.GetFrameByName(imu_frame, model_instance)
    imu = builder.AddNamedSystem(
        f"{prefix}imu", Imu(plant, frame.name(), cfg.imu, cfg.seed, cfg.period)
    )
    enc = builder.AddNamedSystem(
        f"{prefix}encoders",
        JointEncoders(plant, joint_names, cfg.encoders, cfg.seed, cfg.period, model_instance),
    )
    state = plant.get_state_output_port()
    builder.Connect(state, imu.GetInputPort("plant_state"))
    builder.Connect(state, enc.GetInputPort("plant_state"))
    loads = None
    if contact_frames:
        loads = builder.AddNamedSystem(
            f"{prefix}contact_loads",
            ContactLoadSensor(plant, model_instance, contact_frames, cfg.ft, cfg.seed, cfg.period),
        )
        builder.Connect(state, loads.GetInputPort("plant_state"))
        builder.Connect(
            plant.get_contact_results_output_port(), loads.GetInputPort("contact_results")
        )
    return SensorPorts(
        imu=imu,
        encoders=enc,
        contact_loads=loads,
        imu_output=imu.GetOutputPort("imu"),
        joint_state=enc.GetOutputPort("joint_state"),
        contact_loads_output=None if loads is None else loads.GetOutputPort("contact_loads"),
    )
