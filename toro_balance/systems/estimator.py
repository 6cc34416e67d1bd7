"""BaseStateEstimator: the floating base from leg kinematics and the IMU (section 4.2)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiagramBuilder,
    DiscreteValues,
    EventStatus,
    ValueProducer,
)

from ..config import EstimatorConfig, validate_estimator
from ..core.estimation import estimated_state, gyro_bias_step
from ..core.rotation import matrix_to_quat, quat_to_matrix, quats_to_matrices
from ..errors import ConfigError
from ..robot import RobotModel
from .leaf import SUCCEEDED, Leaf

if TYPE_CHECKING:
    from .balancer import BalancerPorts
    from .sensors import SensorPorts


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """``idx`` as a slice when it is a contiguous ascending run, else itself."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class BaseStateEstimator(Leaf):
    """Lag-free estimate of the full plant state from joint encoders, the IMU and the
    end effectors' contact weights alpha_i (section 4.2, Fig. 7, Table 2 defaults).

    The end effectors' world poses are captured at start (``initial_ee_poses``, the
    world frame "arbitrarily fixed to the environment") and captured again, from the
    current estimate of the other contacts and the IMU, when an end effector's weight
    returns from 0 (repositioning); until then it is not used. The captured poses live
    in the Context's discrete state, refreshed at ``period``.

    The end effectors' poses and velocities relative to the base come from ``model``'s
    kinematics pass (``RobotModel.joint_kinematics``): given the balancer's model (as
    :func:`AddBaseStateEstimator` does), the balancer's tick at the estimate reuses the
    same pass, so Drake computes the tick's kinematics once.

    .. pydrake_system::

        name: BaseStateEstimator
        input_ports:
        - joint_state
        - imu
        - contact_weights
        - contact_lost (optional)
        - contact_loads (optional)
        output_ports:
        - estimated_state
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        config: EstimatorConfig,
        ee_frames: list[str],
        initial_ee_poses: list[RigidTransform],
        base_body: str,
        imu_frame: str,
        period: float = 0.001,
        model: RobotModel | None = None,
    ) -> None:
        super().__init__()
        validate_estimator(config)
        if model is None:
            model = RobotModel(plant, ee_frames, base_body)
        elif (
            model.plant is not plant
            or model.base.name() != base_body
            or [f.name() for f in model.frames] != list(ee_frames)
        ):
            raise ValueError(
                "model: a RobotModel of another plant, base body or end-effector frames "
                f"(it has {model.base.name()!r}, {[f.name() for f in model.frames]})"
            )
        self._model = model
        self._cfg = config
        self._plant = plant
        n_ee = len(ee_frames)
        self._n_ee = n_ee
        imu = plant.GetFrameByName(imu_frame)
        X_BI = imu.CalcPose(plant.CreateDefaultContext(), self._model.base.body_frame())
        self._R_BI = X_BI.rotation().matrix()
        self._w_BI0 = np.zeros(3)
        # An IMU on another body than the base (behind joints: a torso's) moves relative
        # to it: its orientation and angular velocity relative to the base come from the
        # tick's kinematics pass at the measured joint positions and rates.
        self._imu_tracked = (
            self._model.track_frame(imu_frame)
            if imu.body().index() != self._model.base.index()
            else None
        )
        n = self._model.n
        self._joint_in = self.DeclareVectorInputPort("joint_state", 2 * n)
        self._imu_in = self.DeclareVectorInputPort("imu", 7)
        self._alpha_in = self.DeclareVectorInputPort("contact_weights", n_ee)
        # Optional: the balancer's contact supervision flags; a lost contact's alpha_i is
        # 0 (section 4.2). Unconnected: none lost.
        self._lost_in = self.DeclareVectorInputPort("contact_lost", n_ee)
        # Optional: measured normal loads [N] (NaN: not measured), for load_weighting.
        self._loads_in = self.DeclareVectorInputPort("contact_loads", n_ee)
        self._f0, self._f1 = (float(v) for v in config.load_range)
        # The weights alpha_i, cached on these three inputs: the recapture event and the
        # output both read them each tick.
        self._weights_entry = self.DeclareCacheEntry(
            "contact weights alpha_i",
            ValueProducer(allocate=AbstractValue.Make([0.0] * n_ee).Clone, calc=self._calc_weights),
            {
                self.input_port_ticket(port.get_index())
                for port in (self._alpha_in, self._lost_in, self._loads_in)
            },
        )
        # The joint kinematics relative to the base (x, X_BE, V_BE) on the encoders: the
        # output and the update event both read them each tick.
        self._relative_entry = self.DeclareCacheEntry(
            "relative kinematics",
            ValueProducer(allocate=AbstractValue.Make((None,) * 5).Clone, calc=self._calc_relative),
            {self.input_port_ticket(self._joint_in.get_index())},
        )
        # captured poses (quat 4 + p 3 per end effector) | valid flags
        init = np.zeros(8 * n_ee)
        for i, X in enumerate(initial_ee_poses):
            init[7 * i : 7 * i + 4] = X.rotation().ToQuaternion().wxyz()
            init[7 * i + 4 : 7 * i + 7] = X.translation()
        init[7 * n_ee :] = 1.0
        self._poses = self.DeclareDiscreteState(init)
        # The gyro bias estimate, in the IMU frame [rad/s] (gyro_bias_time_constant).
        self._bias = self.DeclareDiscreteState(3)
        self._bias_gain = (
            min(1.0, period / config.gyro_bias_time_constant)
            if config.gyro_bias_time_constant > 0
            else 0.0
        )
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._recapture)
        nq, nv = plant.num_positions(), plant.num_velocities()
        self._x0 = np.zeros(nq + nv)
        self._poses_key: bytes | None = None
        self._R_WE = np.zeros((n_ee, 3, 3))
        self._p_WE = np.zeros((n_ee, 3))
        self._qs = self._model.base.floating_positions_start()
        self._vs = nq + self._model.base.floating_velocities_start_in_v()
        self._x0[self._qs] = 1.0
        # Where the encoders' q and qdot go in x (slices when contiguous: cheaper).
        self._xq = _as_slice(self._model.joint_q)
        self._xv = _as_slice(self._model.nq + self._model.joint_v)
        self.DeclareVectorOutputPort("estimated_state", nq + nv, self._calc)
        # Compile (or load from numba's cache) the estimate now, not in the first tick.
        k = n_ee
        estimated_state(
            self._x0, self._qs, self._vs, np.ones(k), config.alpha_imu, np.tile(np.eye(3), (k, 1, 1)),
            np.zeros((k, 3)), np.tile(np.eye(3, 4), (k, 1, 1)), np.zeros((k, 6)),
            np.array([1.0, 0, 0, 0, 0, 0, 0]), self._R_BI, self._w_BI0,
        )  # fmt: skip
        gyro_bias_step(
            np.zeros(3), 0.0, np.zeros(7)[4:7], np.ones(k), np.zeros((k, 6)), self._R_BI,
            self._w_BI0,
        )  # fmt: skip

    def _joint_template(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The state with the encoders' joints, an identity base pose and zero base
        velocity."""
        x = self._x0.copy()
        x[self._xq] = q
        x[self._xv] = qd
        return x

    def _relative(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The end effectors' poses (Psi, 3, 4) and spatial velocities (Psi, 6) (w, v)
        relative to the base, in the base frame, at ``x`` (:meth:`_joint_template`: the
        base at rest), from the model's kinematics pass: the poses as they are, the
        velocities its Jacobians times x's velocities."""
        m = self._model
        _, J, X = m.joint_kinematics(x[m.joint_q])
        V = (J @ x[m.nq :]).reshape(-1, 6)
        return X, V

    def _imu_relative(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The IMU's orientation (3, 3) and angular velocity (3,) relative to the base, in
        the base frame, at ``x`` (:meth:`_joint_template`): fixed for an IMU on the base,
        else from the model's kinematics pass (its tracked frame)."""
        i = self._imu_tracked
        if i is None:
            return self._R_BI, self._w_BI0
        m = self._model
        X, J = m.tracked_kinematics(x[m.joint_q])
        return np.ascontiguousarray(X[i, :, 0:3]), J[6 * i : 6 * i + 3] @ x[m.nq :]

    def _calc_relative(self, context: Context, value: AbstractValue) -> None:
        js = self._joint_in.Eval(context)
        n = self._model.n
        x = self._joint_template(js[:n], js[n:])
        value.set_value((x, *self._relative(x), *self._imu_relative(x)))

    def _captured(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_WE (k, 3, 3), p_WE (k, 3)) of the captured poses, cached while the poses
        hold (they change rarely); ``_poses_key`` identifies the cached ones."""
        key = poses.tobytes()
        if key != self._poses_key:
            k = self._n_ee
            self._poses_key = key
            rows = poses[0 : 7 * k].reshape(k, 7)
            self._R_WE = quats_to_matrices(np.ascontiguousarray(rows[:, 0:4]))
            self._p_WE = np.ascontiguousarray(rows[:, 4:7])
        return self._R_WE, self._p_WE

    def _alpha(self, context: Context) -> np.ndarray:
        """The weights alpha_i >= 0: zero for contacts the balancer declared lost, and
        scaled by the measured load (``load_weighting``) where it is measured, unless
        that leaves no weight at all (no load measured yet at the start, or in flight):
        then unscaled."""
        return np.array(self._weights(context))

    def _weights(self, context: Context) -> list[float]:
        """:meth:`_alpha` as a list (cached; do not modify it)."""
        return self._weights_entry.Eval(context)

    def _calc_weights(self, context: Context, value: AbstractValue) -> None:
        value.set_value(self._compute_weights(context))

    def _compute_weights(self, context: Context) -> list[float]:
        # Plain floats: a handful of end effectors costs less than numpy's per-call
        # overhead.
        alpha = [a if a > 0.0 else 0.0 for a in self._alpha_in.Eval(context).tolist()]
        if self._lost_in.HasValue(context):
            for i, flag in enumerate(self._lost_in.Eval(context).tolist()):
                if flag > 0.5:
                    alpha[i] = 0.0
        if self._cfg.load_weighting and self._loads_in.HasValue(context):
            f0, span = self._f0, self._f1 - self._f0
            scaled = list(alpha)
            for i, f in enumerate(self._loads_in.Eval(context).tolist()):
                if math.isfinite(f):  # NaN: not measured, the weight stays
                    scaled[i] *= min(max((f - f0) / span, 0.0), 1.0)
            if sum(scaled) > 0.0:
                return scaled
        return alpha

    def _estimate(self, context: Context, valid_mask: np.ndarray) -> np.ndarray:
        """The estimated state (``core.estimation.estimated_state``) with the contacts'
        weights times ``valid_mask``, and the relative poses it used (Psi, 3, 4)."""
        x, X_BE, V_BE, R_BI, w_BI = self._relative_entry.Eval(context)
        poses = context.get_discrete_state(self._poses).get_value()
        R_WE, p_WE = self._captured(poses)
        imu = self._imu_in.Eval(context)
        if self._bias_gain > 0.0:
            imu = imu.copy()
            imu[4:7] -= context.get_discrete_state(self._bias).get_value()
        out = estimated_state(
            x, self._qs, self._vs, self._alpha(context) * valid_mask, self._cfg.alpha_imu,
            R_WE, p_WE, X_BE, V_BE, imu, R_BI, w_BI,
        )  # fmt: skip
        return out, X_BE

    def _calc(self, context: Context, output: BasicVector) -> None:
        valid = context.get_discrete_state(self._poses).get_value()[7 * self._n_ee :]
        output.SetFromVector(self._estimate(context, valid)[0])

    def _update_bias(
        self, context: Context, discrete: DiscreteValues, weights: list[float]
    ) -> None:
        """One step of the gyro bias filter (``core.estimation.gyro_bias_step``): toward
        the gyro's reading minus the angular velocity the captured contacts measure, in
        the IMU frame."""
        valid = context.get_discrete_state(self._poses).get_value()[7 * self._n_ee :]
        _, _, V_BE, R_BI, w_BI = self._relative_entry.Eval(context)
        bias = discrete.get_mutable_vector(self._bias).get_mutable_value()
        gyro_bias_step(
            bias, self._bias_gain, self._imu_in.Eval(context)[4:7],
            np.asarray(weights) * valid, V_BE, R_BI, w_BI,
        )  # fmt: skip

    def _recapture(self, context: Context, discrete: DiscreteValues) -> EventStatus:
        current = context.get_discrete_state(self._poses).get_value()
        weights = self._weights(context)
        if self._bias_gain > 0.0:
            self._update_bias(context, discrete, weights)
        # The flags are 0 or 1: compared as lists (the common case: they match).
        if [1.0 if a > 0.0 else 0.0 for a in weights] == current[7 * self._n_ee :].tolist():
            return SUCCEEDED  # nothing to capture or drop: the state holds
        alpha = np.array(weights)
        captured = current[7 * self._n_ee :] > 0.5
        stale = (alpha > 0.0) & ~captured
        poses = current.copy()
        valid = poses[7 * self._n_ee :].copy()
        if np.any(stale) and (alpha * valid).sum() > 0.0:
            # Captured from the current estimate of the other contacts and the IMU.
            x, X_BE = self._estimate(context, valid)
            qs = self._qs
            R_WB, p_WB = quat_to_matrix(x[qs : qs + 4]), x[qs + 4 : qs + 7]
            for i in np.flatnonzero(stale):
                poses[7 * i : 7 * i + 4] = matrix_to_quat(R_WB @ X_BE[i, :, 0:3])
                poses[7 * i + 4 : 7 * i + 7] = p_WB + R_WB @ X_BE[i, :, 3]
                valid[i] = 1.0
        valid[alpha <= 0.0] = 0.0
        poses[7 * self._n_ee :] = valid
        discrete.get_mutable_vector(self._poses).SetFromVector(poses)
        return SUCCEEDED


def AddBaseStateEstimator(
    builder: DiagramBuilder,
    controller: BalancerPorts,
    sensors: SensorPorts,
    config: EstimatorConfig | None = None,
    *,
    imu_frame: str | None = None,
    period: float | None = None,
    name: str = "estimator",
) -> BaseStateEstimator:
    """Add a BaseStateEstimator between ``sensors`` and the balancer of ``controller``.

    The balancer must have been added with ``connect_state=False``. The estimator works
    on the balancer's own plant model, for its end effectors and base body; it captures
    the end effectors' poses from that model's default state (the standing posture),
    reads the planner's ``contact_weights`` and the balancer's ``contact_lost``, and,
    when the sensors have a contact-load output, weighs the contacts by their load and
    feeds it to the balancer's ``contact_loads`` (re-acquisition of lost contacts) unless
    that input is connected already.

    Args:
        builder: the user's DiagramBuilder.
        controller: what :func:`AddBalancingController` returned.
        sensors: what :func:`toro_balance.systems.sensors.AddSensors` returned (its
            encoders in the balancer's joint order).
        config: Table 2's defaults when None.
        imu_frame: the IMU's frame on the controller's model (default: the sensors').
        period: the estimator's period (default: the balancer's control period).

    Raises:
        ConfigError: the balancer's state input is already connected, an unknown frame.
    """
    balancer = controller.balancer
    model = balancer.model
    cfg = balancer.config
    if builder.IsConnectedOrExported(controller.estimated_state):
        raise ConfigError(
            "AddBaseStateEstimator: the balancer's estimated_state is connected already; "
            "add the balancer with connect_state=False"
        )
    frame = imu_frame or sensors.imu.frame_name
    if not model.plant.HasFrameNamed(frame):
        raise ConfigError(f"AddBaseStateEstimator: the controller's model has no frame '{frame}'")
    if controller.planner is None:
        raise ConfigError("AddBaseStateEstimator: the controller has no planner")
    ctx = model.plant.CreateDefaultContext()
    frames = [e.frame for e in cfg.end_effectors]
    poses = [model.plant.GetFrameByName(f).CalcPoseInWorld(ctx) for f in frames]
    try:
        est = builder.AddNamedSystem(
            name,
            BaseStateEstimator(
                model.plant,
                config or EstimatorConfig(),
                frames,
                poses,
                cfg.base_body,
                frame,
                period or cfg.control_period,
                model=model,
            ),
        )
    except ValueError as e:
        raise ConfigError(f"estimator: {e}") from None
    builder.Connect(sensors.joint_state, est.GetInputPort("joint_state"))
    builder.Connect(sensors.imu_output, est.GetInputPort("imu"))
    builder.Connect(
        controller.planner.GetOutputPort("contact_weights"), est.GetInputPort("contact_weights")
    )
    builder.Connect(balancer.GetOutputPort("contact_lost"), est.GetInputPort("contact_lost"))
    if sensors.contact_loads_output is not None:
        builder.Connect(sensors.contact_loads_output, est.GetInputPort("contact_loads"))
        loads_in = balancer.GetInputPort("contact_loads")
        if not builder.IsConnectedOrExported(loads_in):  # (the balancer's re-acquisition)
            builder.Connect(sensors.contact_loads_output, loads_in)
    builder.Connect(est.GetOutputPort("estimated_state"), controller.estimated_state)
    return est
