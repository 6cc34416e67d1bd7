"""MultiContactBalancer: the paper's controller as a Drake LeafSystem."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (
    Context,
    DiagramBuilder,
    DiscreteValues,
    EventStatus,
    InputPort,
    OutputPort,
)

from ..balancing import BalancerAlgorithm
from ..config import BalancerConfig, ConfigError, PlannerConfig, validate_balancer
from ..loading import robot_instance
from ..robot import RobotModel
from ..signals import DIAG, ReferenceLayout
from .leaf import SUCCEEDED, Leaf
from .planner import BalancePlanner, initial_pose_of

_TICK = DIAG.index("tick_time_s")


class MultiContactBalancer(Leaf):
    """Passivity-based multi-contact balancing (Henze, Roa, Ott 2016, sections 3, 4.1).

    A periodic discrete update at ``config.control_period`` computes the joint torques;
    the outputs are held between ticks, like the hardware's 1 kHz loop. The controller
    evaluates its own plant context (``plant`` is the controller's model, which may
    differ from the simulated one), filled from ``estimated_state``.

    Memory (warm start / last valid solution, blended task weights, failure counters,
    the contact supervision's records: ``supervision.SupervisorState``, named views into
    one vector) lives in one discrete-state group of the Context; the periodic discrete
    update reads the inputs, takes one ``BalancerAlgorithm.step`` and writes the outputs'
    state. (A discrete update, like the plant's step and the estimator's: at each tick
    they all read the state before the tick, so the plant applies a tick's torques from
    the next tick on, as on the hardware.)

    Safe behaviour: a failed QP reuses the last valid solution (``fallback`` flag); after
    ``max_failed_solves`` failures in a row, or at once on a non-finite input, the safe
    mode outputs the last valid torques decaying with ``safe_mode_decay`` plus joint
    damping (``safe_mode`` / ``nan_input`` flags); control resumes with the next valid
    tick. Outputs are never NaN.
    Torques are clamped to the actuator limits (``torque_saturated`` counts the joints);
    ``torque_limit_excess`` holds, per joint in the paper's order (``model.joint_names()``),
    the number of ticks whose commanded torque exceeded its limit before the clamp and
    the largest excess [N m] (n counts, then n excesses).
    Contact supervision (``contact_loss_distance`` > 0): a balancing contact whose frame
    leaves its reference by more than that is declared lost (latched, ``contacts_lost``):
    it blends to interaction within ``contact_loss_blend_time`` (its (28) weighted
    ``free_weight`` as it goes), its F^d is dropped, the QP keeps its wrench at the
    impedance's (as for the end effectors marked ``free``), and the CoM reference holds: at the planner's if the
    remaining feet's CoP rectangles carry it, else at the CoM's x-y moved into them shrunk
    by ``contact_loss_polygon_margin``. ``contact_lost`` outputs the flags (for the
    estimator).
    Re-acquisition (``contact_reacquire_force`` > 0, the optional input ``contact_loads``
    connected: the measured normal load per end effector [N], NaN where not measured): a
    lost contact back within ``contact_loss_distance`` of its contact surface (the plane
    through its reference position, normal to the reference orientation's z) and flat on
    it (``contact_reacquire_tilt``) has its reference pressed into the surface along that
    normal (``contact_reacquire_speed``, at most ``contact_reacquire_depth``) until its
    load has stayed above ``contact_reacquire_force`` for ``contact_reacquire_hold_time``;
    then its flag clears (the estimator captures its pose again), its reference returns
    to the landed position (kept from then on as an offset to the planner's), and its
    assignment and F^d blend back minimum-jerk over ``contact_reacquire_blend_time``, its
    load moving with the blend (``BalancerAlgorithm._stages``, as for a free end
    effector's touch-down).
    Once no contact is lost, the CoM reference returns from the hold point to the
    planner's over the same time.

    .. pydrake_system::

        name: MultiContactBalancer
        input_ports:
        - estimated_state
        - reference
        - task_assignment
        - contact_loads (optional)
        output_ports:
        - actuation
        - contact_wrench_command
        - diagnostics
        - contact_lost
        - torque_limit_excess
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        config: BalancerConfig,
        model_instance: ModelInstanceIndex | None = None,
    ) -> None:
        super().__init__()
        validate_balancer(config)
        try:
            self._model = RobotModel(
                plant, [e.frame for e in config.end_effectors], config.base_body, model_instance
            )
            self._alg = BalancerAlgorithm(self._model, config)
        except ValueError as e:
            raise ConfigError(f"balancer: {e}") from None  # (the key in quotes, if any)
        weight = self._model.mass * 9.81
        f_min_total = sum(e.f_min for e in config.end_effectors if min(e.balance) >= 1.0)
        if f_min_total >= weight:
            raise ConfigError(
                f"balancer: the balancing end effectors' f_min add up to {f_min_total:.0f} N, "
                f"not below the robot's weight {weight:.0f} N"
            )
        self._cfg = config
        n_ee = self._model.num_ee
        self._layout = ReferenceLayout(n_ee)
        nx = plant.num_positions() + plant.num_velocities()
        self._nx = nx
        self._state_in = self.DeclareVectorInputPort("estimated_state", nx)
        self._ref_in = self.DeclareVectorInputPort("reference", self._layout.size)
        self._task_in = self.DeclareVectorInputPort("task_assignment", 6 * n_ee)
        # Optional: the measured normal load per end effector [N], for re-acquisition.
        self._loads_in = self.DeclareVectorInputPort("contact_loads", n_ee)
        nu = self._model.nu
        self._u = self.DeclareDiscreteState(nu)
        self._F = self.DeclareDiscreteState(6 * n_ee)
        self._diag = self.DeclareDiscreteState(DIAG.size)
        # The controller's memory (supervision.SupervisorState's vector), and the working
        # copy each update loads it into.
        self._work = self._alg.new_state()
        self._mem = self.DeclareDiscreteState(self._work.data)
        # The contact supervision's lost flags (1 per end effector, latched).
        self._lost = self.DeclareDiscreteState(n_ee)
        # Torque limits: per joint (paper order), the ticks whose commanded torque (35) +
        # (37) exceeded the limit before the clamp, and the largest excess [N m].
        self._excess = self.DeclareDiscreteState(2 * self._model.n)
        self.DeclareStateOutputPort("actuation", self._u)
        self.DeclareStateOutputPort("contact_wrench_command", self._F)
        self.DeclareStateOutputPort("diagnostics", self._diag)
        # The contact supervision's lost flags (1 per end effector), from the state only
        # (no feedthrough): the estimator sets their weights alpha_i to 0 (section 4.2:
        # "if one end effector is not in contact ... alpha_i = 0").
        self.DeclareStateOutputPort("contact_lost", self._lost)
        self.DeclareStateOutputPort("torque_limit_excess", self._excess)
        self.DeclarePeriodicDiscreteUpdateEvent(config.control_period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)

    @property
    def model(self) -> RobotModel:
        return self._model

    @property
    def config(self) -> BalancerConfig:
        return self._cfg

    @property
    def algorithm(self) -> BalancerAlgorithm:
        return self._alg

    def _update(self, context: Context, discrete: DiscreteValues) -> EventStatus:
        """Inputs, one controller step (``BalancerAlgorithm.step``), outputs."""
        t0 = time.perf_counter()
        # Drake hands the update the current discrete state: the memory is loaded into the
        # system's working copy and stored back, the diagnostics updated in place (a
        # view), the other groups written when they change.
        vector = discrete.get_mutable_vector(self._mem).get_mutable_value()
        mem = self._work
        mem.load(vector)
        diag = discrete.get_mutable_vector(self._diag).get_mutable_value()
        x = self._state_in.Eval(context)  # evaluates the estimator (and the sensors)
        ref = self._ref_in.Eval(context)
        w_raw = self._task_in.Eval(context)
        loads_in = self._loads_in

        def loads() -> np.ndarray | None:
            return loads_in.Eval(context) if loads_in.HasValue(context) else None

        try:
            out = self._alg.step(mem, context.get_time(), x, ref, w_raw, loads, diag)
        finally:
            mem.store(vector)
        # tick_time_s: this update (up to writing its state back) with the estimator and
        # the simulated sensors it evaluates.
        diag[_TICK] = time.perf_counter() - t0
        discrete.get_mutable_vector(self._u).SetFromVector(out.u)
        if out.F_local is not None:
            discrete.get_mutable_vector(self._F).SetFromVector(out.F_local)
        if out.lost_changed:
            discrete.get_mutable_vector(self._lost).SetFromVector(mem.lost_flags)
        tick = out.tick
        if tick is not None and tick.saturated:
            excess = np.abs(tick.tau_cmd) - self._alg.tau_max
            over = excess > 1e-9
            ex = discrete.get_mutable_vector(self._excess).get_mutable_value()
            nj = excess.size
            ex[:nj][over] += 1.0
            ex[nj:] = np.maximum(ex[nj:], np.where(over, excess, 0.0))
        return SUCCEEDED


@dataclass
class BalancerPorts:
    """What :func:`AddBalancingController` returns."""

    balancer: MultiContactBalancer
    planner: object | None
    estimated_state: InputPort
    reference: InputPort
    task_assignment: InputPort
    actuation: OutputPort
    contact_wrench_command: OutputPort
    diagnostics: OutputPort


def AddBalancingController(
    builder: DiagramBuilder,
    plant: MultibodyPlant,
    config: BalancerConfig,
    *,
    model_instance: ModelInstanceIndex | None = None,
    controller_plant: MultibodyPlant | None = None,
    planner: object | None = None,
    planner_config: PlannerConfig | None = None,
    connect_state: bool = True,
    connect_actuation: bool = True,
    name: str = "balancer",
) -> BalancerPorts:
    """Add a MultiContactBalancer for the robot ``model_instance`` of ``plant``.

    Wires ``plant``'s state of the robot into ``estimated_state`` (unless
    ``connect_state`` is False, e.g. when an estimator feeds it) and the balancer's
    ``actuation`` into the robot's actuation input. Without a ``planner`` it adds a
    BalancePlanner (``planner_config``, default: hold the plant's default configuration)
    and connects its ``reference`` and ``task_assignment``.

    Args:
        builder: the user's DiagramBuilder (``plant`` already added and finalized).
        plant: the simulated plant.
        config: the balancer configuration; its end effectors name frames of the robot.
        model_instance: the robot in ``plant`` (default: the plant's only robot).
        controller_plant: the controller's own model of the robot (a plant holding only
            the robot, finalized). Default: ``plant`` itself when it holds nothing else
            with degrees of freedom; required otherwise.
        planner: an existing system with ``reference`` and ``task_assignment`` outputs.
        name: the balancer's name in the diagram.

    Raises:
        ConfigError: with a message naming the problem (frames, plant layout, config).
    """

    if not plant.is_finalized():
        raise ConfigError("AddBalancingController: finalize the plant first")
    model_instance = robot_instance(plant, model_instance, "AddBalancingController")
    if connect_actuation and builder.IsConnectedOrExported(
        plant.get_actuation_input_port(model_instance)
    ):
        raise ConfigError(
            "AddBalancingController: the robot's actuation input is connected already (a "
            "second controller on the same robot?); pass connect_actuation=False to add "
            "one that does not drive it"
        )
    if builder.HasSubsystemNamed(name):
        raise ConfigError(f"AddBalancingController: the diagram has a system named '{name}'")
    if controller_plant is None:
        if plant.num_velocities() != plant.num_velocities(model_instance):
            raise ConfigError(
                "AddBalancingController: the plant has degrees of freedom besides the robot's; "
                "pass controller_plant= (a plant holding only the robot)"
            )
        controller_plant = plant
        ctrl_instance: ModelInstanceIndex | None = model_instance
    else:
        ctrl_instance = None
        if controller_plant.num_velocities() != plant.num_velocities(model_instance):
            raise ConfigError(
                "AddBalancingController: controller_plant's DoFs differ from the robot's"
            )
    balancer = builder.AddNamedSystem(
        name, MultiContactBalancer(controller_plant, config, ctrl_instance)
    )
    if connect_state:
        builder.Connect(
            plant.get_state_output_port(model_instance), balancer.GetInputPort("estimated_state")
        )
    if connect_actuation:
        builder.Connect(
            balancer.GetOutputPort("actuation"), plant.get_actuation_input_port(model_instance)
        )
    if planner is None:
        init = initial_pose_of(
            controller_plant,
            ctrl_instance,
            [e.frame for e in config.end_effectors],
            config.base_body,
        )
        planner = builder.AddNamedSystem(
            f"{name}_planner",
            BalancePlanner(
                planner_config or PlannerConfig(),
                init,
                [e.balance for e in config.end_effectors],
                [e.name for e in config.end_effectors],
            ),
        )
    builder.Connect(planner.GetOutputPort("reference"), balancer.GetInputPort("reference"))
    builder.Connect(
        planner.GetOutputPort("task_assignment"), balancer.GetInputPort("task_assignment")
    )
    return BalancerPorts(
        balancer=balancer,
        planner=planner,
        estimated_state=balancer.GetInputPort("estimated_state"),
        reference=balancer.GetInputPort("reference"),
        task_assignment=balancer.GetInputPort("task_assignment"),
        actuation=balancer.GetOutputPort("actuation"),
        contact_wrench_command=balancer.GetOutputPort("contact_wrench_command"),
        diagnostics=balancer.GetOutputPort("diagnostics"),
    )
