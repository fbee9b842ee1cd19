"""Drake LeafSystems of balance_mpc, and the planner's plain-Python core."""
