"""Diagram builders, scenarios, the command line and figure runners.

The builders a user composes into their own Diagram (see `builders`):
`AddBalancePlanner` and `AddWholeBodyBalanceController`, with their handles.
"""

from balance_mpc.diagrams.builders import (AddBalancePlanner,
                                           AddWholeBodyBalanceController,
                                           BalancePlannerHandles, InitialPositions,
                                           PlannerBody, StepsTaken,
                                           WholeBodyBalanceControllerHandles,
                                           WholeBodyMpcParameters)

__all__ = ["AddBalancePlanner", "AddWholeBodyBalanceController", "BalancePlannerHandles",
           "InitialPositions", "PlannerBody", "StepsTaken", "WholeBodyBalanceControllerHandles",
           "WholeBodyMpcParameters"]
