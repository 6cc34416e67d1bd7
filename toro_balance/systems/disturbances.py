"""Scheduled pushes: external spatial forces applied to bodies of the simulated plant."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import Context

from ..config import ConfigError, Push
from .leaf import Leaf


class PushSchedule(Leaf):
    """Applies each push ``{body, start_time, duration, force_W, offset_B}`` as a
    constant world-frame force at a point of the body during its time window.

    .. pydrake_system::

        name: PushSchedule
        output_ports:
        - applied_spatial_force
    """

    def __init__(self, plant: MultibodyPlant, pushes: list[Push]) -> None:
        super().__init__()
        self._items = []
        for i, p in enumerate(pushes):
            if not p.body:
                raise ConfigError(f"'disturbances.pushes[{i}].body': name the body to push")
            if not plant.HasBodyNamed(p.body):
                raise ConfigError(f"'disturbances.pushes[{i}].body': no body named '{p.body}'")
            body = plant.GetBodyByName(p.body)
            welded = {int(b.index()) for b in plant.GetBodiesWeldedTo(plant.world_body())}
            if int(body.index()) in welded:
                raise ConfigError(
                    f"'disturbances.pushes[{i}].body': '{p.body}' is fixed to the world "
                    "and cannot be pushed"
                )
            self._items.append(
                (
                    body.index(),
                    float(p.start_time),
                    float(p.start_time + p.duration),
                    np.asarray(p.force_W, dtype=float),
                    np.asarray(p.offset_B, dtype=float),
                )
            )
        self.DeclareAbstractOutputPort(
            "applied_spatial_force",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc,
        )

    def _calc(self, context: Context, output: AbstractValue) -> None:
        t = context.get_time()
        forces = []
        for body_index, t0, t1, f_W, p_BoBq_B in self._items:
            if t0 <= t < t1:
                F = ExternallyAppliedSpatialForce()
                F.body_index = body_index
                F.p_BoBq_B = p_BoBq_B
                F.F_Bq_W = SpatialForce(np.zeros(3), f_W)
                forces.append(F)
        output.set_value(forces)
