"""Drake LeafSystems of balance_mpc, and their plain-Python cores.

Sub-packages: `planner` (the MPC planner's core pieces) and `whole_body` (the
humanoid's estimator, controller and IK, each a core beside its LeafSystem, with the
ground-reaction meter and the Meshcat overlay). The whole-body names are re-exported
here: `from balance_mpc.systems import WholeBodyController`.
"""

from balance_mpc.systems.whole_body import (FEASIBILITY_TOL, GR_COP, GR_FX, GR_FZ,
                                            GR_LEFT_N, GR_OTHER, GR_RIGHT_N, LEG_JOINT_NAMES,
                                            TRUNK_NAME, ControlledBiped, GroundReaction,
                                            HumanoidStateEstimator,
                                            HumanoidStateEstimatorCore, IkSolution, QpRows,
                                            QpTick, QpWorkspace, RecoveryOverlay,
                                            SagittalWholeBodyIk, WholeBodyController,
                                            WholeBodyControllerCore,
                                            WholeBodyControllerParameters, WholeBodyIk)

__all__ = [  # the same as balance_mpc.systems.whole_body.__all__ (a test checks it)
    "FEASIBILITY_TOL", "GR_COP", "GR_FX", "GR_FZ", "GR_LEFT_N", "GR_OTHER", "GR_RIGHT_N",
    "ControlledBiped", "GroundReaction", "HumanoidStateEstimator",
    "HumanoidStateEstimatorCore", "IkSolution", "LEG_JOINT_NAMES", "QpRows", "QpTick",
    "QpWorkspace", "RecoveryOverlay", "SagittalWholeBodyIk", "TRUNK_NAME",
    "WholeBodyController", "WholeBodyControllerCore", "WholeBodyControllerParameters",
    "WholeBodyIk",
]
