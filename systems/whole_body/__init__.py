"""The whole-body humanoid's systems: estimator, controller and IK, each a plain-Python
core beside the LeafSystem that calls it, and the ground-reaction meter and Meshcat
overlay of its Diagram.

| module | holds |
| --- | --- |
| estimator | HumanoidStateEstimatorCore: CoM, trunk and feet states from a plant context |
| estimator_system | HumanoidStateEstimator, its LeafSystem |
| biped_model | ControlledBiped: what the controller reads off the plant |
| controller_parameters | WholeBodyControllerParameters, QpTick |
| controller_qp | QpWorkspace: the QP's daqp solve, re-checked by Clarabel |
| controller_rows | QpRows: the QP's variables, constraint rows and bounds |
| controller | WholeBodyControllerCore: the tasks (the cost) and one tick |
| controller_system | WholeBodyController, its LeafSystem |
| planar_chain | the IK's planar base and closed-form legs |
| ik | SagittalWholeBodyIk, IkSolution |
| ik_system | WholeBodyIk, its LeafSystem |
| ground_reaction | GroundReaction: the ground's force on the biped |
| overlay | RecoveryOverlay: CoM, CoP and push drawn in Meshcat |
"""

from balance_mpc.systems.whole_body.biped_model import ControlledBiped
from balance_mpc.systems.whole_body.controller import WholeBodyControllerCore
from balance_mpc.systems.whole_body.controller_parameters import (
    QpTick, WholeBodyControllerParameters)
from balance_mpc.systems.whole_body.controller_qp import FEASIBILITY_TOL, QpWorkspace
from balance_mpc.systems.whole_body.controller_rows import QpRows
from balance_mpc.systems.whole_body.controller_system import WholeBodyController
from balance_mpc.systems.whole_body.estimator import HumanoidStateEstimatorCore
from balance_mpc.systems.whole_body.estimator_system import HumanoidStateEstimator
from balance_mpc.systems.whole_body.ground_reaction import (
    GR_COP, GR_FX, GR_FZ, GR_LEFT_N, GR_OTHER, GR_RIGHT_N, GroundReaction)
from balance_mpc.systems.whole_body.ik import (LEG_JOINT_NAMES, TRUNK_NAME, IkSolution,
                                               SagittalWholeBodyIk)
from balance_mpc.systems.whole_body.ik_system import WholeBodyIk
from balance_mpc.systems.whole_body.overlay import RecoveryOverlay

__all__ = [
    "FEASIBILITY_TOL", "GR_COP", "GR_FX", "GR_FZ", "GR_LEFT_N", "GR_OTHER", "GR_RIGHT_N",
    "ControlledBiped", "GroundReaction", "HumanoidStateEstimator",
    "HumanoidStateEstimatorCore", "IkSolution", "LEG_JOINT_NAMES", "QpRows", "QpTick",
    "QpWorkspace", "RecoveryOverlay", "SagittalWholeBodyIk", "TRUNK_NAME",
    "WholeBodyController", "WholeBodyControllerCore", "WholeBodyControllerParameters",
    "WholeBodyIk",
]
