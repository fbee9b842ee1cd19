"""Drake LeafSystems of balance_mpc, and their plain-Python cores.

Here: the LeafSystems of the planner's loop (`BalanceMpcPlanner`, a thin shell over
`planner.core.BalanceMpcCore`; `SwingFootInterpolator`, `PushSource`,
`LipFlywheelPlant`, `PlanLogger`) and the plan they pass (`plan`). Sub-packages:
`planner` (the MPC planner's plain-Python core: gait, schedule, QPs, solvers, duration
search, decisions, plan assembly, and the Ipopt reference that checks it) and
`whole_body` (the humanoid's estimator, controller and IK, each a core beside its
LeafSystem, with the ground-reaction meter and the Meshcat overlay). The public names
are re-exported here: `from balance_mpc.systems import BalanceMpcPlanner`.
"""

from balance_mpc.systems.balance_mpc_planner import BalanceMpcPlanner
from balance_mpc.systems.lip_flywheel_plant import LipFlywheelPlant
from balance_mpc.systems.plan import LEFT, RIGHT, BalancePlan, PlannedStep
from balance_mpc.systems.plan_logger import PlanLogger, PlanRecord
from balance_mpc.systems.planner.core import BalanceMpcCore
from balance_mpc.systems.push_source import PushSource
from balance_mpc.systems.swing_foot_interpolator import SwingFeetCore, SwingFootInterpolator

from balance_mpc.systems.whole_body import (FEASIBILITY_TOL, GR_COP, GR_FX, GR_FZ,
                                            GR_LEFT_N, GR_OTHER, GR_RIGHT_N, LEG_JOINT_NAMES,
                                            TRUNK_NAME, ControlledBiped, GroundReaction,
                                            HumanoidStateEstimator,
                                            HumanoidStateEstimatorCore, IkSolution, QpRows,
                                            QpTick, QpWorkspace, RecoveryOverlay,
                                            SagittalWholeBodyIk, WholeBodyController,
                                            WholeBodyControllerCore,
                                            WholeBodyControllerParameters, WholeBodyIk)

__all__ = [  # the planner loop's names, then balance_mpc.systems.whole_body.__all__
    "BalanceMpcCore", "BalanceMpcPlanner", "BalancePlan", "LEFT", "LipFlywheelPlant",
    "PlanLogger", "PlanRecord", "PlannedStep", "PushSource", "RIGHT",
    "SwingFeetCore", "SwingFootInterpolator",
    "FEASIBILITY_TOL", "GR_COP", "GR_FX", "GR_FZ", "GR_LEFT_N", "GR_OTHER", "GR_RIGHT_N",
    "ControlledBiped", "GroundReaction", "HumanoidStateEstimator",
    "HumanoidStateEstimatorCore", "IkSolution", "LEG_JOINT_NAMES", "QpRows", "QpTick",
    "QpWorkspace", "RecoveryOverlay", "SagittalWholeBodyIk", "TRUNK_NAME",
    "WholeBodyController", "WholeBodyControllerCore", "WholeBodyControllerParameters",
    "WholeBodyIk",
]
