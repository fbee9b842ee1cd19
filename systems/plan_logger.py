"""`PlanLogger`: keeps a summary of every plan the planner publishes.

A periodic publish (at the planner's period) reads the `plan` input and appends a
`PlanRecord`. The records are kept per Context, as Drake's `VectorLogSink` keeps its
log: `GetRecords(context)` (this system's context) or `FindRecords(root_context)`; two
Simulators of one Diagram keep two logs. `Clear(context)` empties one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (Context, EventStatus, InputPort, LeafSystem,
                                       ValueProducer)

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
        # The log: a cache entry that nothing invalidates, written by the publish event
        # (what VectorLogSink does), so that it lives in each Context.
        self._records_entry = self.DeclareCacheEntry(
            "the plan records", ValueProducer(
                allocate=lambda: AbstractValue.Make([]), calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()})

    def get_plan_input_port(self) -> InputPort:
        return self._plan_port

    def GetRecords(self, context: Context) -> List[PlanRecord]:
        """The records of this system's `context`, oldest first (the live list)."""
        self.ValidateContext(context)
        return self._records_entry.get_mutable_cache_entry_value(
            context).GetMutableValueOrThrow()

    def FindRecords(self, root_context: Context) -> List[PlanRecord]:
        """The records of this system in a Diagram's root context."""
        return self.GetRecords(self.GetMyContextFromRoot(root_context))

    def Clear(self, context: Context) -> None:
        """Forgets the records of this system's `context`."""
        self.GetRecords(context).clear()

    def _Record(self, context: Context) -> EventStatus:
        plan: BalancePlan = self._plan_port.Eval(context)
        records = self.GetRecords(context)
        if records and records[-1].start_time_s == plan.start_time_s \
                and records[-1].time_s == context.get_time():
            return EventStatus.DidNothing()
        records.append(PlanRecord(context.get_time(), plan.start_time_s, plan.status,
                                  plan.cost, plan.solve_time_s, list(plan.steps),
                                  plan.message))
        return EventStatus.Succeeded()
