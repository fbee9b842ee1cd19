"""`BalanceMpcPlanner`: the paper's MPC scheme as a Drake LeafSystem.

Every `period_s` (T, default 0.05 s) a periodic unrestricted update re-plans from the
input ports (and once at initialisation, so that the outputs are valid from t = 0). The
plan and the gait are abstract state; the outputs only read them and the time, so they
are cached and have no direct feedthrough from the inputs. The reference outputs, which
a whole-body controller reads at every tick, evaluate the plan from a cache entry that
holds its nodes as plain floats (`_PlanTable`, refreshed only when the plan changes);
they equal BalancePlan.com_at and .trunk_at bit for bit.

Frames and units: x is horizontal, forward, in the world frame W (m); the trunk angle is
a pitch, forward positive (rad); feet are indexed LEFT = 0, RIGHT = 1 and a foot's x is
its ankle's.

Input ports:
    com_state (3): CoM [x, xdot, xddot] (m, m/s, m/s^2).
    trunk_state (3): trunk [theta, thetadot, thetaddot] (rad, rad/s, rad/s^2).
    feet_state (8): [x, xdot, xddot, in_contact] of the left then the right ankle
        (m, m/s, m/s^2, 1 or 0). A foot with in_contact < 0.5 is in the air and
        carries no CoP: while the other is on the ground it is planned as the swing
        in progress, from the first tick that sees it in the air, and lands where and
        when the plan says (`BalanceMpcCore.read_contacts`). With both in the air the
        flags are not used.

Output ports:
    plan (AbstractValue of BalancePlan): the horizon's CoM, trunk and CoP trajectories,
        the planned footsteps with their touch-down times, and the status: "ok",
        "kept_last_plan" or "unrecoverable" (`BalanceMpcCore.plan`); in a default
        context, before the first tick, "not_started" (a plan that holds the initial
        state, never solved: cost NaN).
    com_reference (3): the plan's CoM [x, xdot, xddot] at the current time.
    trunk_reference (3): the plan's trunk [theta, thetadot, thetaddot] now.
    cop_reference (1): the plan's CoP x now (m), from (8).
    trunk_torque_reference (1): the hip torque j thetaddot the plan asks for now (N m).
"""

from __future__ import annotations

import logging
from typing import List, Optional, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (BasicVector, Context, EventStatus, InputPort,
                                       LeafSystem, OutputPort, State, ValueProducer)

from balance_mpc.models.lip_flywheel import cop_coefficients
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.core import BalanceMpcCore, GaitState
from balance_mpc.systems.plan import BalancePlan, node_interval, propagate

_log = logging.getLogger("balance_mpc.planner")


class BalanceMpcPlanner(LeafSystem):
    """The balance MPC planner (see the module docstring for ports, frames and units).

    Args:
        body: body parameters (Table I); defaults to BodyParameters().
        weights: cost weights (Table I); defaults to CostWeights().
        mpc: horizon, period and gait options; defaults to MpcParameters().
        initial_com_m: CoM x used for the default plan before the first tick (m),
            whose status is "not_started".
        initial_feet_m: [left, right] ankle x for that default plan (m).
    """

    def __init__(self, body: Optional[BodyParameters] = None,
                 weights: Optional[CostWeights] = None,
                 mpc: Optional[MpcParameters] = None, *,
                 initial_com_m: float = 0.0,
                 initial_feet_m: Sequence[float] = (0.0, 0.0)):
        super().__init__()
        self.core = BalanceMpcCore(body or BodyParameters(), weights or CostWeights(),
                                   mpc or MpcParameters())
        self.body, self.weights, self.mpc = self.core.body, self.core.weights, self.core.mpc
        self._kc, self._kt = cop_coefficients(self.body)
        self._com_port = self.DeclareVectorInputPort("com_state", 3)
        self._trunk_port = self.DeclareVectorInputPort("trunk_state", 3)
        self._feet_port = self.DeclareVectorInputPort("feet_state", 8)
        default_plan = self.core.resting_plan(0.0, [initial_com_m, 0, 0], np.zeros(3),
                                              np.asarray(initial_feet_m, float))
        self._plan_index = self.DeclareAbstractState(AbstractValue.Make(default_plan))
        self._gait_index = self.DeclareAbstractState(AbstractValue.Make(GaitState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.mpc.period_s, 0.0, self._Replan)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Replan)
        plan_ticket = self.abstract_state_ticket(self._plan_index)
        self._table_entry = self.DeclareCacheEntry(
            "the plan's nodes as plain floats", ValueProducer(
                allocate=lambda: AbstractValue.Make(_PlanTable(default_plan)),
                calc=self._CalcPlanTable), prerequisites_of_calc={plan_ticket})
        reads_plan = {self.time_ticket(), plan_ticket}
        # The plan's CoM and trunk now: the four reference ports read one evaluation.
        self._now_entry = self.DeclareCacheEntry(
            "the plan's CoM and trunk at the context's time", ValueProducer(
                allocate=lambda: AbstractValue.Make(((0.0,) * 3, (0.0,) * 3)),
                calc=self._CalcReferencesNow), prerequisites_of_calc=reads_plan)
        self._plan_port = self.DeclareAbstractOutputPort(
            "plan", lambda: AbstractValue.Make(default_plan), self._CalcPlan,
            prerequisites_of_calc={self.abstract_state_ticket(self._plan_index)})
        self._com_ref_port = self.DeclareVectorOutputPort(
            "com_reference", 3, self._CalcComReference, prerequisites_of_calc=reads_plan)
        self._trunk_ref_port = self.DeclareVectorOutputPort(
            "trunk_reference", 3, self._CalcTrunkReference,
            prerequisites_of_calc=reads_plan)
        self._cop_ref_port = self.DeclareVectorOutputPort(
            "cop_reference", 1, self._CalcCopReference, prerequisites_of_calc=reads_plan)
        self._torque_ref_port = self.DeclareVectorOutputPort(
            "trunk_torque_reference", 1, self._CalcTorqueReference,
            prerequisites_of_calc=reads_plan)

    # ---- ports ------------------------------------------------------------------------
    def get_com_state_input_port(self) -> InputPort:
        return self._com_port

    def get_trunk_state_input_port(self) -> InputPort:
        return self._trunk_port

    def get_feet_state_input_port(self) -> InputPort:
        return self._feet_port

    def get_plan_output_port(self) -> OutputPort:
        return self._plan_port

    def get_com_reference_output_port(self) -> OutputPort:
        return self._com_ref_port

    def get_trunk_reference_output_port(self) -> OutputPort:
        return self._trunk_ref_port

    def get_cop_reference_output_port(self) -> OutputPort:
        return self._cop_ref_port

    def get_trunk_torque_reference_output_port(self) -> OutputPort:
        return self._torque_ref_port

    # ---- state ------------------------------------------------------------------------
    def GetPlan(self, context: Context) -> BalancePlan:
        """The plan held in `context` (the planner's own context)."""
        return context.get_abstract_state(self._plan_index).get_value()

    def GetGait(self, context: Context) -> GaitState:
        """The gait state held in `context`."""
        return context.get_abstract_state(self._gait_index).get_value()

    def _Replan(self, context: Context, state: State) -> EventStatus:
        t = context.get_time()
        last = self.GetPlan(context)
        plan, gait = self.core.plan(
            t, self._com_port.Eval(context), self._trunk_port.Eval(context),
            self._feet_port.Eval(context), self.GetGait(context), last)
        state.get_mutable_abstract_state(self._plan_index).set_value(plan)
        state.get_mutable_abstract_state(self._gait_index).set_value(gait)
        return EventStatus.Succeeded()

    # ---- outputs ----------------------------------------------------------------------
    def _CalcPlan(self, context: Context, output: AbstractValue) -> None:
        output.set_value(self.GetPlan(context))

    def _CalcPlanTable(self, context: Context, value: AbstractValue) -> None:
        value.set_value(_PlanTable(self.GetPlan(context)))

    def _CalcReferencesNow(self, context: Context, value: AbstractValue) -> None:
        table, t = self._table_entry.Eval(context), context.get_time()
        value.set_value((table.com_at(t), table.trunk_at(t)))

    def _CalcComReference(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._now_entry.Eval(context)[0])

    def _CalcTrunkReference(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._now_entry.Eval(context)[1])

    def _CalcCopReference(self, context: Context, output: BasicVector) -> None:
        c, th = self._now_entry.Eval(context)
        output.SetAtIndex(0, c[0] - self._kc * c[2] - self._kt * th[2])

    def _CalcTorqueReference(self, context: Context, output: BasicVector) -> None:
        th = self._now_entry.Eval(context)[1]
        output.SetAtIndex(0, self.body.trunk_inertia_kgm2 * th[2])


class _PlanTable:
    """A BalancePlan's nodes and jerks as lists of Python floats, so that the reference
    ports evaluate the plan at a time without numpy's per-call overhead (they run at
    every controller tick, 500 Hz to 1 kHz; numpy's searchsorted and clip on the
    few-dozen nodes cost more than the arithmetic).

    `com_at` and `trunk_at` return what BalancePlan.com_at and .trunk_at return, bit for
    bit: the same lookup (`plan.node_interval`) and motion (`plan.propagate`), on
    floats instead of numpy scalars.
    """

    __slots__ = ("_times", "_com", "_trunk", "_com_jerk", "_trunk_jerk")

    def __init__(self, plan: BalancePlan):
        self._times: List[float] = [float(t) for t in plan.node_times_s]
        self._com = [tuple(float(v) for v in row) for row in plan.com]
        self._trunk = [tuple(float(v) for v in row) for row in plan.trunk]
        self._com_jerk = [float(j) for j in plan.com_jerk]
        self._trunk_jerk = [float(j) for j in plan.trunk_jerk]

    def com_at(self, t: float) -> List[float]:
        """CoM [x, xdot, xddot] at time t (s), as BalancePlan.com_at."""
        i, tau = node_interval(self._times, t)
        return propagate(self._com[i], self._com_jerk[i], tau)

    def trunk_at(self, t: float) -> List[float]:
        """Trunk [theta, thetadot, thetaddot] at time t (s), as BalancePlan.trunk_at."""
        i, tau = node_interval(self._times, t)
        return propagate(self._trunk[i], self._trunk_jerk[i], tau)
