"""`WholeBodyIk`: the LeafSystem over `SagittalWholeBodyIk` (whole_body.ik), re-solved
every update period and held as discrete state."""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from balance_mpc.models.errors import require
from balance_mpc.systems.whole_body.ik import SagittalWholeBodyIk
from balance_mpc.systems.whole_body.planar_chain import _require_finite


class WholeBodyIk(LeafSystem):
    """The IK block: CoM, trunk and feet targets in; the plant's desired q and [q; v] out.

    Input ports (W frame, x forward, z up, pitches about y, forward positive):
        com_position (2): the whole-body CoM target [x, z] (m).
        trunk_pitch (1): the trunk pitch target theta (rad).
        feet_pose (6): [left ankle x, z, pitch, right ankle x, z, pitch] (m, m, rad).

    Output ports:
        desired_positions (nq): the plant's generalized positions q (floating base and
            joints), in the plant's order (m for prismatic/planar translations, rad).
        desired_state (nq + nv): the plant's state [q; v], the layout of a full plant
            state (what PidController or InverseDynamicsController take). v is the
            finite difference (q_k - q_{k-1}) / update_period_s of successive solutions,
            mapped to v by the plant (so it lags the targets by one update), or zero
            with `zero_velocities=True`. It is zero at the first solution. The targets
            carry no rates, hence differences rather than J^+ times target rates. The
            plant's own per-instance `desired_state` input wants the actuated
            coordinates only: select them with `plant.MakeStateSelectorMatrix`.

    The state is the last solution [q; v] plus a flag, as discrete state: an
    initialization event solves from the inputs (from the plant's default positions,
    up to `initial_max_iterations` Newton iterations), then a periodic update every
    `update_period_s` re-solves warm-started from the last q (up to
    `max_iterations_per_update`, usually 1 or 2 needed). Outputs only read the state, so
    they are cached and cheap.

    Args:
        plant: a finalized MultibodyPlant holding the humanoid (used for kinematics
            only, through a context of its own).
        update_period_s: period of the re-solve (s), e.g. the control period.
        zero_velocities: output v = 0 instead of differences.
        max_iterations_per_update: Newton iterations per periodic update.
        initial_max_iterations: Newton iterations of the initialization solve.
        ik: a configured `SagittalWholeBodyIk` of `plant` (other names, tolerance);
            None builds one with the defaults.

    Raises:
        ParameterError: a bad argument, or a NaN/inf/wrong-size value on an input port
            when the system updates (the message names the port).
    """

    def __init__(self, plant: MultibodyPlant, update_period_s: float = 0.005, *,
                 zero_velocities: bool = False, max_iterations_per_update: int = 5,
                 initial_max_iterations: int = 100,
                 ik: Optional[SagittalWholeBodyIk] = None):
        super().__init__()
        require(isinstance(update_period_s, (int, float)) and math.isfinite(update_period_s)
                and update_period_s > 0, "WholeBodyIk.update_period_s", update_period_s,
                "a finite number > 0")
        for name, v in (("max_iterations_per_update", max_iterations_per_update),
                        ("initial_max_iterations", initial_max_iterations)):
            require(isinstance(v, int) and v >= 1, f"WholeBodyIk.{name}", v, "an integer >= 1")
        if ik is None:
            ik = SagittalWholeBodyIk(plant)
        require(ik.plant is plant, "WholeBodyIk.ik", ik, "a SagittalWholeBodyIk of `plant`")
        self._ik = ik
        self._period = float(update_period_s)
        self._zero_velocities = bool(zero_velocities)
        self._max_iterations = max_iterations_per_update
        self._initial_max_iterations = initial_max_iterations
        self._nq = plant.num_positions()
        self._nv = plant.num_velocities()

        self._com_position_port = self.DeclareVectorInputPort("com_position", 2)
        self._trunk_pitch_port = self.DeclareVectorInputPort("trunk_pitch", 1)
        self._feet_pose_port = self.DeclareVectorInputPort("feet_pose", 6)
        self._solution_index = self.DeclareDiscreteState(
            BasicVector(np.r_[ik.q_default, np.zeros(self._nv)]))
        self._solved_index = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self._desired_positions_port = self.DeclareVectorOutputPort(
            "desired_positions", self._nq, self._calc_desired_positions,
            prerequisites_of_calc={self.discrete_state_ticket(self._solution_index)})
        self._desired_state_port = self.DeclareStateOutputPort(
            "desired_state", self._solution_index)

    @property
    def ik(self) -> SagittalWholeBodyIk:
        """The plain-Python core."""
        return self._ik

    def get_com_position_input_port(self):
        return self._com_position_port

    def get_trunk_pitch_input_port(self):
        return self._trunk_pitch_port

    def get_feet_pose_input_port(self):
        return self._feet_pose_port

    def get_desired_positions_output_port(self):
        return self._desired_positions_port

    def get_desired_state_output_port(self):
        return self._desired_state_port

    def _targets(self, context: Context):
        targets = []
        for port, size in ((self._com_position_port, 2), (self._trunk_pitch_port, 1),
                           (self._feet_pose_port, 6)):
            value = port.Eval(context)
            _require_finite(f"WholeBodyIk input port '{port.get_name()}'", value, size)
            targets.append(value)
        return targets

    def _solve(self, context: Context, discrete_state, warm: bool, max_iterations: int):
        com, pitch, feet = self._targets(context)
        xd = context.get_discrete_state(self._solution_index).get_value()
        solved = context.get_discrete_state(self._solved_index).get_value()[0] > 0.5
        q_last = xd[:self._nq]
        solution = self._ik.Solve(com, pitch, feet,
                                  initial_positions=q_last if warm else None,
                                  max_iterations=max_iterations)
        q = solution.positions
        if self._zero_velocities or not solved:
            v = np.zeros(self._nv)
        else:
            v = self._ik.MapQDotToVelocity(q, (q - q_last) / self._period)
        discrete_state.set_value(self._solution_index, np.r_[q, v])
        discrete_state.set_value(self._solved_index, [1.0])

    def _initialize(self, context: Context, discrete_state) -> None:
        self._solve(context, discrete_state, warm=False,
                    max_iterations=self._initial_max_iterations)

    def _update(self, context: Context, discrete_state) -> None:
        solved = context.get_discrete_state(self._solved_index).get_value()[0] > 0.5
        self._solve(context, discrete_state, warm=solved,
                    max_iterations=(self._max_iterations if solved
                                    else self._initial_max_iterations))

    def _calc_desired_positions(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(
            context.get_discrete_state(self._solution_index).get_value()[:self._nq])
