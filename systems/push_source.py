"""PushSource: the external push of the scenarios, as a force and as a plant input.

A push (`PushParameters`) is a constant force of `magnitude_body_weights` m g along
`direction_W`, acting during [start, start + duration) and zero otherwise.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import (
    BasicVector,
    Context,
    EventStatus,
    LeafSystem,
    OutputPort,
)

from balance_mpc.models.errors import require
from balance_mpc.models.errors import finite_number as _finite
from balance_mpc.models.humanoid import HumanoidNames
from balance_mpc.models.parameters import GRAVITY, PushParameters, replace

_TIME_ROUND_OFF_S = 1e-9
"""Simulation times are sums of steps and carry round-off; a time within this of the
window's start counts as in it, within this of its end as after it (s). It is far below
any time step and far above the round-off of times below 1e6 s."""

MIN_DURATION_S = 1e-7
"""The shortest push (s), 100 times _TIME_ROUND_OFF_S: its edges are known to within
that, so its impulse to within 1 %."""

_EDGE_EVENT_REPEAT_S = 3600.0
"""A LeafSystem's timed events are periodic: each edge's event repeats this long after
the edge (s), doing nothing. (One event of period duration_s fired 1 / duration_s
times a second: a push of 1e-7 s never ended.)"""


class PushSource(LeafSystem):
    """A push during a time window, for a plant's `applied_spatial_force` input.

    Output ports:
        force: the force f_W (N), 3-vector in the world frame: m g magnitude along the
            push direction while start <= t < start + duration, zero otherwise.
        spatial_forces: (only when a plant is given) a list of one
            ExternallyAppliedSpatialForce, that force applied at the point Bq of body B
            (no torque about Bq), for the plant's `applied_spatial_force` input port.

    Timing. The force is a function of time alone, and the window's start and end are
    declared as events (two periodic events, offset at the edges, that repeat only an
    hour later). A variable-step integrator therefore ends a step at each edge of the
    window and never steps over it; a push must last at least MIN_DURATION_S (1e-7 s).
    A discrete MultibodyPlant samples its inputs once per step, at the step's start
    time: a step starting in [start, start + duration) applies the whole force for the
    whole step, so the impulse is exactly f_W duration when start and duration are
    multiples of the plant's time step (the default push on a 1 ms plant: 50 steps; on
    the push-recovery Diagram's 2 ms plant: 25), and within one step's worth otherwise;
    with a discrete plant a push must last at least one time step.

    Application point. `p_BoBq_B` (m) is the point Bq in body B's frame. By default it
    is the point of B that, in the plant's default context, is at the model's standing
    whole-body CoM: x and y of the CoM of B's model instance, z = `push.height_m`, or
    the CoM height if that is None. For the humanoid in its default (straight
    standing) pose this is the point of the trunk at the whole-body CoM, 1.027 m above
    the ground and 2 mm in front of the hips. The point is fixed in B: it moves with B.
    """

    def __init__(self, push: PushParameters, mass_kg: float, *,
                 plant: Optional[MultibodyPlant] = None,
                 body_index: Optional[BodyIndex] = None,
                 p_BoBq_B: Optional[Sequence[float]] = None,
                 gravity_mps2: float = GRAVITY):
        """Declares the ports and the window's events.

        Args:
            push: the push; validated again here (it is a plain dataclass, so fields
                may have been changed since it was made).
            mass_kg: the body mass m that scales the push (kg), > 0.
            plant: the finalized plant to push, or None for the `force` port only.
            body_index: the pushed body B; None means the humanoid's trunk.
            p_BoBq_B: the application point in B (m); None means the default above.
            gravity_mps2: the g of "m g" (m/s^2), > 0; the paper's 9.81 by default,
                whatever gravity the plant has.

        Raises:
            ParameterError: naming the field, for a bad push, mass, gravity, body or
                point, a body or point given without a plant, or a push shorter than
                MIN_DURATION_S or than the time step of a discrete plant.
        """
        super().__init__()
        require(isinstance(push, PushParameters), "push", push, "a PushParameters")
        self._push = replace(push)
        require(_finite(mass_kg) and mass_kg > 0, "mass_kg", mass_kg, "a finite number > 0")
        require(_finite(gravity_mps2) and gravity_mps2 > 0, "gravity_mps2", gravity_mps2,
                "a finite number > 0")
        require(self._push.duration_s >= MIN_DURATION_S, "push.duration_s",
                self._push.duration_s, f"at least {MIN_DURATION_S:g} s (the push's edges "
                f"are known to within {_TIME_ROUND_OFF_S:g} s)")
        self._f_W = np.array(self._push.force_N(mass_kg, gravity_mps2))
        self._start_s = self._push.start_time_s
        self._end_s = self._push.start_time_s + self._push.duration_s

        self._force_port = self.DeclareVectorOutputPort(
            "force", 3, self._CalcForce, prerequisites_of_calc={self.time_ticket()})
        for edge_s in (self._start_s, self._end_s):
            self.DeclarePeriodicPublishEvent(period_sec=_EDGE_EVENT_REPEAT_S,
                                             offset_sec=edge_s, publish=self._OnWindowEdge)

        self._spatial_forces_port = None
        self._body_index = None
        self._p_BoBq_B = None
        if plant is None:
            require(body_index is None, "body_index", body_index,
                    "None when no plant is given")
            require(p_BoBq_B is None, "p_BoBq_B", p_BoBq_B, "None when no plant is given")
            return
        require(isinstance(plant, MultibodyPlant) and plant.is_finalized(), "plant", plant,
                "a finalized MultibodyPlant, or None")
        require(self._push.duration_s >= plant.time_step(), "push.duration_s",
                self._push.duration_s, f"at least the plant's time step, "
                f"{plant.time_step():g} s (a discrete plant applies a push for whole "
                "steps)")
        self._body_index = _ResolveBody(plant, body_index)
        if p_BoBq_B is None:
            self._p_BoBq_B = _DefaultApplicationPoint(plant, self._body_index,
                                                      self._push.height_m)
        else:
            require(len(p_BoBq_B) == 3 and all(_finite(float(x)) for x in p_BoBq_B),
                    "p_BoBq_B", p_BoBq_B, "three finite numbers (m)")
            self._p_BoBq_B = np.array(p_BoBq_B, dtype=float)
        self._spatial_forces_port = self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._CalcSpatialForces, prerequisites_of_calc={self.time_ticket()})

    def get_force_output_port(self) -> OutputPort:
        """The `force` output port (3-vector, N, in W)."""
        return self._force_port

    def get_spatial_forces_output_port(self) -> OutputPort:
        """The `spatial_forces` output port (list of ExternallyAppliedSpatialForce).

        Raises:
            ParameterError: if this source was made without a plant.
        """
        require(self._spatial_forces_port is not None, "plant", None,
                "given to PushSource for it to have a spatial_forces port")
        return self._spatial_forces_port

    @property
    def push(self) -> PushParameters:
        """The (validated) push."""
        return self._push

    @property
    def body_index(self) -> Optional[BodyIndex]:
        """The pushed body, or None without a plant."""
        return self._body_index

    @property
    def p_BoBq_B(self) -> Optional[np.ndarray]:
        """The application point Bq in the pushed body's frame (m), or None."""
        return None if self._p_BoBq_B is None else self._p_BoBq_B.copy()

    def force_W(self, t: float) -> np.ndarray:
        """The force in W (N) at time t (s)."""
        active = self._start_s - _TIME_ROUND_OFF_S <= t < self._end_s - _TIME_ROUND_OFF_S
        return self._f_W.copy() if active else np.zeros(3)

    def _CalcForce(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.force_W(context.get_time()))

    def _CalcSpatialForces(self, context: Context, output: AbstractValue) -> None:
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = self._p_BoBq_B
        force.F_Bq_W = SpatialForce(np.zeros(3), self.force_W(context.get_time()))
        output.set_value([force])

    def _OnWindowEdge(self, context: Context) -> EventStatus:
        # The event exists for its time (it ends integration steps at the edges of
        # the window); the force needs no state.
        return EventStatus.DidNothing()


def _ResolveBody(plant: MultibodyPlant, body_index: Optional[BodyIndex]) -> BodyIndex:
    if body_index is None:
        require(plant.HasBodyNamed(HumanoidNames.TRUNK), "body_index", body_index,
                f"a body of the plant, or None when the plant has a body named "
                f"'{HumanoidNames.TRUNK}'")
        return plant.GetBodyByName(HumanoidNames.TRUNK).index()
    require(isinstance(body_index, BodyIndex) and 0 < int(body_index) < plant.num_bodies(),
            "body_index", body_index, f"a BodyIndex of a body of the plant other than "
            f"the world, 1 .. {plant.num_bodies() - 1}")
    return body_index


def _DefaultApplicationPoint(plant: MultibodyPlant, body_index: BodyIndex,
                             height_m: Optional[float]) -> np.ndarray:
    """p_BoBq_B of the point of B at the standing CoM (default context), at height_m."""
    context = plant.CreateDefaultContext()
    body = plant.get_body(body_index)
    p_WCcm = plant.CalcCenterOfMassPositionInWorld(context, [body.model_instance()])
    p_WQ = np.array([p_WCcm[0], p_WCcm[1], p_WCcm[2] if height_m is None else height_m])
    return body.EvalPoseInWorld(context).inverse() @ p_WQ
