"""toro-balance: passivity-based whole-body multi-contact balancing (Henze, Roa, Ott,
IJRR 2016) for Drake, on any floating-base robot.

The public API, importable from here (loaded on first use, so that ``import
toro_balance`` and the command line do not import pydrake before they need it)::

    from toro_balance import (
        AddBalancingController, AddBaseStateEstimator, AddSensors,
        derive_balancer_config, load_robot, stand_on_ground, ContactSite, ConfigError,
    )

See docs/your-robot.md for the whole path.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# name -> the module that defines it
_API = {
    "AddBalancingController": "toro_balance.systems.balancer",
    "BalancerPorts": "toro_balance.systems.balancer",
    "MultiContactBalancer": "toro_balance.systems.balancer",
    "AddBaseStateEstimator": "toro_balance.systems.estimator",
    "BaseStateEstimator": "toro_balance.systems.estimator",
    "AddSensors": "toro_balance.systems.sensors",
    "SensorPorts": "toro_balance.systems.sensors",
    "Imu": "toro_balance.systems.sensors",
    "JointEncoders": "toro_balance.systems.sensors",
    "AnkleForceTorque": "toro_balance.systems.sensors",
    "ContactLoadSensor": "toro_balance.systems.sensors",
    "BalancePlanner": "toro_balance.systems.planner",
    "InitialPose": "toro_balance.systems.planner",
    "PushSchedule": "toro_balance.systems.disturbances",
    "BalancerConfig": "toro_balance.config",
    "EndEffectorConfig": "toro_balance.config",
    "EstimatorConfig": "toro_balance.config",
    "SensorsConfig": "toro_balance.config",
    "PlannerConfig": "toro_balance.config",
    "Waypoint": "toro_balance.config",
    "EeSchedule": "toro_balance.config",
    "Push": "toro_balance.config",
    "SceneConfig": "toro_balance.config",
    "ContactSite": "toro_balance.config",
    "ConfigError": "toro_balance.errors",
    "derive_balancer_config": "toro_balance.gains",
    "null_gain_problem": "toro_balance.gains",
    "load_robot": "toro_balance.loading",
    "stand_on_ground": "toro_balance.loading",
    "LoadedRobot": "toro_balance.loading",
    "example_robot_data": "toro_balance.loading",
    "add_ground": "toro_balance.diagram",
    "MakeStation": "toro_balance.diagram",
    "Station": "toro_balance.diagram",
    "load_scenario": "toro_balance.config",
    "Scenario": "toro_balance.config",
    "simulate": "toro_balance.analysis",
    "summarize": "toro_balance.analysis",
}

__all__ = [
    "MakeStation",
    "Scenario",
    "Station",
    "load_scenario",
    "simulate",
    "summarize",
    "AddBalancingController",
    "AddBaseStateEstimator",
    "AddSensors",
    "AnkleForceTorque",
    "BalancePlanner",
    "BalancerConfig",
    "BalancerPorts",
    "BaseStateEstimator",
    "ConfigError",
    "ContactLoadSensor",
    "ContactSite",
    "EeSchedule",
    "EndEffectorConfig",
    "EstimatorConfig",
    "Imu",
    "InitialPose",
    "JointEncoders",
    "LoadedRobot",
    "MultiContactBalancer",
    "PlannerConfig",
    "Push",
    "PushSchedule",
    "SceneConfig",
    "SensorPorts",
    "SensorsConfig",
    "Waypoint",
    "add_ground",
    "derive_balancer_config",
    "example_robot_data",
    "load_robot",
    "null_gain_problem",
    "stand_on_ground",
]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'toro_balance' has no attribute '{name}'")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs
    from .analysis import simulate, summarize
    from .config import (
        BalancerConfig,
        ContactSite,
        EeSchedule,
        EndEffectorConfig,
        EstimatorConfig,
        PlannerConfig,
        Push,
        Scenario,
        SceneConfig,
        SensorsConfig,
        Waypoint,
        load_scenario,
    )
    from .diagram import MakeStation, Station, add_ground
    from .errors import ConfigError
    from .gains import derive_balancer_config, null_gain_problem
    from .loading import LoadedRobot, example_robot_data, load_robot, stand_on_ground
    from .systems.balancer import AddBalancingController, BalancerPorts, MultiContactBalancer
    from .systems.disturbances import PushSchedule
    from .systems.estimator import AddBaseStateEstimator, BaseStateEstimator
    from .systems.planner import BalancePlanner, InitialPose
    from .systems.sensors import (
        AddSensors,
        AnkleForceTorque,
        ContactLoadSensor,
        Imu,
        JointEncoders,
        SensorPorts,
    )
