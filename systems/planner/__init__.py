"""The MPC planner's plain-Python core, by concept (no LeafSystem here).

`core` (BalanceMpcCore: one tick, state in, plan out), `gait` (the gait state and its
rules), `schedule` (the time grid and the steps of one pair of durations), `supports`
(the feet a schedule stands on), `condensed_qp` (the paper's condensed QP (5)-(21))
and `sparse_qp` (the same QP with node states as variables: long horizons, and the
condensed one's test oracle), `qp_solver` (daqp, the second checks), `candidates`
(one schedule solved within the tick's budget), `duration_search` and `durations`
(the one duration search), `decisions` (the one decision rule), `feasibility` and
`plan_assembly`; `step_timing_reference` (the durations by Ipopt: the converged
search's test oracle, never a solve path)."""
