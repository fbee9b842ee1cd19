"""The planner's QP: the supports a schedule gives, the condensed QP (5)-(12), its solver."""
