"""`PlanLogger`: keeps a summary of every plan the planner publishes.

A periodic publish (at the planner's period) reads the `plan` input and appends a
`PlanRecord`. The records live on the system (like a log sink's buffer), so a
Simulator run leaves them behind for plots and checks; `Clear()` empties them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, EventStatus, InputPort, LeafSystem

from balance_mpc.systems.plan import BalancePlan, PlannedStep, empty_plan


@dataclass
class PlanRecord:
    """One tick's plan, summarised.

    Attributes:
        time_s: when it was read (s).
        start_time_s: when the plan was computed (s).
        status: the plan's status.
        cost: the plan's optimal cost.
        solve_time_s: wall time the tick took (s).
        steps: the planned steps.
        message: the plan's message.
    """

    time_s: float
    start_time_s: float
    status: str
    cost: float
    solve_time_s: float
    steps: List[PlannedStep]
    message: str


class PlanLogger(LeafSystem):
    """Records a PlanRecord every `period_s` (s) from its `plan` input port."""

    def __init__(self, period_s: float):
        super().__init__()
        self._plan_port = self.DeclareAbstractInputPort(
            "plan", AbstractValue.Make(empty_plan()))
        self.DeclarePeriodicPublishEvent(period_s, 0.0, self._Record)
        self.records: List[PlanRecord] = []

    def get_plan_input_port(self) -> InputPort:
        return self._plan_port

    def Clear(self) -> None:
        self.records.clear()

    def _Record(self, context: Context) -> EventStatus:
        plan: BalancePlan = self._plan_port.Eval(context)
        if self.records and self.records[-1].start_time_s == plan.start_time_s \
                and self.records[-1].time_s == context.get_time():
            return EventStatus.DidNothing()
        self.records.append(PlanRecord(context.get_time(), plan.start_time_s, plan.status,
                                       plan.cost, plan.solve_time_s, list(plan.steps),
                                       plan.message))
        return EventStatus.Succeeded()
