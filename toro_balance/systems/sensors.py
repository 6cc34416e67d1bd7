"""Simulated sensors: IMU, joint encoders and ankle force/torque sensors.

Noise is white (Gaussian) per 1 kHz sample, drawn from a generator seeded by
(seed, sensor, sample index), so a run is reproducible and the outputs are pure
functions of time and state (no lag). The IMU's gyro bias is a random walk kept in the
Context's discrete state.
"""

from __future__ import annotations

import math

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
    DiscreteValues,
    EventStatus,
    LeafSystem,
)
from pydrake.systems.primitives import MatrixGain

from ..config import EncoderConfig, FtConfig, ImuConfig
from ..core.rotation import axis_angle_to_matrix, matrix_to_quat, quat_to_matrix
from ..signals import SENSOR_CLOCK

_IMU, _ENC, _FT, _BIAS = 1, 2, 3, 4


_FT_ORDER = np.array([3, 4, 5, 0, 1, 2])  # (tau, f) coefficients -> (f, tau)
_BLOCK = 512  # samples drawn per generator call
_CACHE: dict[tuple[int, int, int], tuple[int, np.ndarray]] = {}


def _normal(seed: int, stream: int, k: int, size: int) -> np.ndarray:
    """Standard normal samples for sample index ``k`` of (seed, stream): a counter-based
    generator (Philox) keyed by (seed, stream), whose counter selects a block of
    ``_BLOCK`` samples, so the draw is a pure function of (seed, stream, size, k) and
    does not depend on how often or in which order outputs are evaluated. The current
    block of each stream is cached (a few kB), so a draw is one row lookup."""
    blk, row = divmod(max(k, 0), _BLOCK)
    key = (seed, stream, size)
    hit = _CACHE.get(key)
    if hit is None or hit[0] != blk:
        if len(_CACHE) > 64:  # many seeds in one process (sweeps): keep it bounded
            _CACHE.clear()
        bitgen = np.random.Philox(
            key=np.array([seed & 0xFFFFFFFFFFFFFFFF, stream], dtype=np.uint64),
            counter=np.array([blk, 0, 0, 0], dtype=np.uint64),
        )
        hit = (blk, np.random.Generator(bitgen).standard_normal((_BLOCK, size)))
        _CACHE[key] = hit
    return hit[1][row]


class Imu(LeafSystem):
    """IMU on a frame of the robot: orientation and angular velocity.

    Output ``imu``: (quat_WI (w, x, y, z), w_I) - the frame's orientation in world,
    disturbed by white orientation noise and a yaw drift about the world's vertical
    (``yaw_drift_rate``, the paper's magnetometer trouble), and its angular velocity in
    the IMU frame with white noise plus a random-walk bias.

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
        self._cfg = config
        self._seed = seed
        self._dt = period
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        # The frame's body is the floating base (TORO's IMU on the pelvis): its pose and
        # angular velocity are read off the state (a quaternion joint's q = (quat_WB,
        # p_WB), v = (w_WB, v_WB), both in world), without a kinematics pass.
        body = self._frame.body()
        self._from_state = body.is_floating_base_body() and body.has_quaternion_dofs()
        if self._from_state:
            self._q0 = body.floating_positions_start()
            self._w0 = plant.num_positions() + body.floating_velocities_start_in_v()
            self._R_BI = self._frame.GetFixedPoseInBodyFrame().rotation().matrix()
        self._bias = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._walk)
        self.DeclareVectorOutputPort("imu", 7, self._calc)

    def _walk(self, context: Context, discrete: DiscreteValues) -> EventStatus:
        k = int(round(context.get_time() / self._dt))
        b = context.get_discrete_state(self._bias).get_value()
        step = self._cfg.gyro_bias_walk * math.sqrt(self._dt) * _normal(self._seed, _BIAS, k, 3)
        discrete.get_mutable_vector(self._bias).SetFromVector(b + step)
        return EventStatus.Succeeded()

    @SENSOR_CLOCK.timed
    def _calc(self, context: Context, output: BasicVector) -> None:
        t = context.get_time()
        k = int(round(t / self._dt))
        x = self._state.Eval(context)
        if self._from_state:
            R = quat_to_matrix(x[self._q0 : self._q0 + 4]) @ self._R_BI
            w_W = x[self._w0 : self._w0 + 3]
        else:
            self._plant.SetPositionsAndVelocities(self._ctx, x)
            R = self._frame.CalcPoseInWorld(self._ctx).rotation().matrix()
            w_W = self._frame.CalcSpatialVelocityInWorld(self._ctx).rotational()
        n = _normal(self._seed, _IMU, k, 6)
        R_meas = R @ axis_angle_to_matrix(math.radians(self._cfg.orientation_noise_deg) * n[0:3])
        if self._cfg.yaw_drift_rate != 0.0:
            drift = axis_angle_to_matrix(np.array([0.0, 0.0, self._cfg.yaw_drift_rate * t]))
            R_meas = drift @ R_meas
        bias = context.get_discrete_state(self._bias).get_value()
        w_I = R.T @ w_W + self._cfg.gyro_noise * n[3:6] + bias
        output.SetFromVector(np.concatenate((matrix_to_quat(R_meas), w_I)))


class JointEncoders(LeafSystem):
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
        self._scale = np.repeat([config.position_noise, config.velocity_noise], self._n)
        self._state = self.DeclareVectorInputPort(
            "plant_state", plant.num_positions() + plant.num_velocities()
        )
        self.DeclareVectorOutputPort("joint_state", 2 * self._n, self._calc)

    @SENSOR_CLOCK.timed
    def _calc(self, context: Context, output: BasicVector) -> None:
        x = self._state.Eval(context)
        k = int(round(context.get_time() / self._dt))
        n = _normal(self._seed, _ENC, k, 2 * self._n)
        output.SetFromVector(x[self._rows] + self._scale * n)


class AnkleForceTorque(LeafSystem):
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
        self._scale = np.tile([config.force_noise] * 3 + [config.torque_noise] * 3, len(welds))
        self._seed = seed
        self._dt = period
        self._in = self.DeclareAbstractInputPort(
            "reaction_forces", AbstractValue.Make([SpatialForce()])
        )
        self.DeclareVectorOutputPort("wrenches", 6 * len(welds), self._calc)

    @SENSOR_CLOCK.timed
    def _calc(self, context: Context, output: BasicVector) -> None:
        reactions = self._in.Eval(context)
        k = int(round(context.get_time() / self._dt))
        n = _normal(self._seed, _FT, k, 6 * len(self._idx))
        # Each reaction is on the plate (child) by the foot, at and in the joint frame,
        # coefficients (tau, f); the sensor reads (f, tau) on the foot: negated, swapped.
        C = np.array([reactions[i].get_coeffs() for i in self._idx])
        output.SetFromVector(self._scale * n - C[:, _FT_ORDER].reshape(-1))


class ContactLoads(Diagram):
    """The measured normal load per end effector, from the force/torque sensors.

    Input ``wrenches`` (6 per sensor, as :class:`AnkleForceTorque` outputs them, the
    sensor's z axis along the contact normal); output ``contact_loads`` (one per end
    effector) [N]: the sensor's f_z for an end effector with a sensor (``sensor_of``
    maps end-effector index -> sensor index), NaN for one without (not measured).

    A Diagram around one Drake ``MatrixGain`` (no Python at run time): a selection matrix
    whose row for an end effector without a sensor is NaN (NaN times a reading is NaN).

    .. pydrake_system::

        name: ContactLoads
        input_ports:
        - wrenches
        output_ports:
        - contact_loads
    """

    def __init__(self, num_ee: int, sensor_of: dict[int, int], num_sensors: int) -> None:
        super().__init__()
        D = np.full((num_ee, 6 * num_sensors), np.nan)
        for i, j in sensor_of.items():
            D[i] = 0.0
            D[i, 6 * j + 2] = 1.0
        builder = DiagramBuilder()
        gain = builder.AddNamedSystem("select_fz", MatrixGain(D))
        builder.ExportInput(gain.get_input_port(), "wrenches")
        builder.ExportOutput(gain.get_output_port(), "contact_loads")
        builder.BuildInto(self)
        self.set_name("contact_loads")
