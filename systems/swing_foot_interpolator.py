"""The feet's motion between footsteps: section II-C's quintics, as a LeafSystem.

The planner decides where and when each foot lands; this system turns those footsteps
into smooth ankle trajectories. "The motion of the feet is interpolated with 5th degree
polynomials between their current position, velocity and acceleration and their desired
position on the ground with zero velocity and acceleration (no impact)" (section II-C).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Optional, Tuple, Union

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    BasicVector, Context, InputPort, LeafSystem, OutputPort, State)

from balance_mpc.models.errors import require
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.models.quintic import evaluate_state, quintic_coefficients
from balance_mpc.systems.plan import (
    LEFT, RIGHT, STATUS_NOT_STARTED, BalancePlan, PlannedStep)

# Event times are sums of floating-point periods (41 * 0.005 = 0.20500000000000002): a
# lift-off at 0.205 is "now" at that event. Far below any time scale of a step.
_SAME_TIME_S = 1e-9


def _is_finite_number(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class FootOnGround:
    """A foot standing still, its ankle at x = `position_m` in W (m)."""

    position_m: float

    def __deepcopy__(self, memo) -> "FootOnGround":
        # Immutable: the copies Drake makes of abstract state (every unrestricted
        # update clones it) may share it.
        return self


@dataclass(frozen=True)
class FootSwing:
    """A foot in the air, following one quintic from `start_time_s` to its landing.

    Attributes:
        start_time_s: absolute time the polynomial starts (s): a lift-off or a re-target.
        coefficients: the six coefficients of x(t - start_time_s), lowest degree first.
        target_m: landing ankle x in W (m).
        touchdown_time_s: absolute landing time (s).
        phase_at_start: the swing fraction at `start_time_s`, for the height profile.
    """

    start_time_s: float
    coefficients: Tuple[float, ...]
    target_m: float
    touchdown_time_s: float
    phase_at_start: float

    def __deepcopy__(self, memo) -> "FootSwing":
        return self  # immutable (floats and a tuple of floats), as FootOnGround

    def is_airborne(self, t: float) -> bool:
        return t < self.touchdown_time_s

    def horizontal(self, t: float) -> Tuple[float, float, float]:
        """Ankle [x, xdot, xddot] at absolute time t (m, m/s, m/s^2)."""
        if not self.is_airborne(t):
            return self.target_m, 0.0, 0.0
        tau = max(t - self.start_time_s, 0.0)
        return evaluate_state(self.coefficients, tau)  # at every controller tick

    def phase(self, t: float) -> float:
        """Fraction s in [0, 1] of the swing done at time t (dimensionless).

        It grows linearly from `phase_at_start` at `start_time_s` to 1 at
        `touchdown_time_s`. A re-target starts a new line from the fraction reached, so
        s stays continuous when the touchdown time moves.
        """
        if not self.is_airborne(t):
            return 1.0
        rate = (1.0 - self.phase_at_start) / (self.touchdown_time_s - self.start_time_s)
        s = self.phase_at_start + rate * (t - self.start_time_s)
        return min(max(s, 0.0), 1.0)


FootMotion = Union[FootOnGround, FootSwing]


def height_bump(s: float) -> float:
    """The lift-off profile 64 s^3 (1 - s)^3: 0 at s = 0 and 1, its top 1 at s = 1/2.

    Its first and second derivatives vanish at both ends, so the ankle leaves and
    reaches the ground with zero vertical velocity and acceleration, like the
    horizontal quintic (no impact).

    Args:
        s: fraction of the swing in [0, 1] (dimensionless).

    Returns:
        The height as a fraction of the step height (dimensionless).
    """
    return 64.0 * s**3 * (1.0 - s) ** 3


def _empty_plan() -> BalancePlan:
    """A plan with no steps: the input port's model value."""
    times = np.array([0.0, 1.0])
    zeros3 = np.zeros((2, 3))
    return BalancePlan(start_time_s=0.0, node_times_s=times, com=zeros3, trunk=zeros3,
                       com_jerk=np.zeros(1), trunk_jerk=np.zeros(1), cop=np.zeros(2),
                       support_min=np.zeros(2), support_max=np.zeros(2), steps=[],
                       status=STATUS_NOT_STARTED)


class SwingFeetCore:
    """The swing feet's rules, without Drake: what `SwingFootInterpolator` does at each
    update and output, on plain values (a foot's motion is `FootOnGround` or `FootSwing`).

    Args:
        step_height_m: top of the swing above the standing ankle height (m), >= 0.
        ankle_height_m: ankle height above the sole when standing (m), >= 0.
        min_swing_time_s: a re-target with less time than this left lands the foot at
            once (s), > 0.
        anchor_speed_mps: a foot on the ground moves to the measured one only when that
            is slower than this (m/s), > 0.
        anchor_tolerance_m: ... and farther than this (m), >= 0.
        owner: the name errors give the fields (e.g. "SwingFootInterpolator").

    Raises:
        ParameterError: an argument is outside what is allowed.
    """

    def __init__(self, *, step_height_m: float = 0.05,
                 ankle_height_m: float = 0.039 * BodyParameters().height_m,
                 min_swing_time_s: float = 0.001, anchor_speed_mps: float = 0.05,
                 anchor_tolerance_m: float = 0.001, owner: str = "SwingFeetCore"):
        require(_is_finite_number(step_height_m) and step_height_m >= 0,
                f"{owner}.step_height_m", step_height_m, "a finite number >= 0")
        require(_is_finite_number(ankle_height_m) and ankle_height_m >= 0,
                f"{owner}.ankle_height_m", ankle_height_m, "a finite number >= 0")
        require(_is_finite_number(min_swing_time_s) and min_swing_time_s > 0,
                f"{owner}.min_swing_time_s", min_swing_time_s, "a finite number > 0")
        require(_is_finite_number(anchor_speed_mps) and anchor_speed_mps > 0,
                f"{owner}.anchor_speed_mps", anchor_speed_mps, "a finite number > 0")
        require(_is_finite_number(anchor_tolerance_m) and anchor_tolerance_m >= 0,
                f"{owner}.anchor_tolerance_m", anchor_tolerance_m, "a finite number >= 0")
        self.step_height_m = float(step_height_m)
        self.ankle_height_m = float(ankle_height_m)
        self.min_swing_time_s = float(min_swing_time_s)
        self.anchor_speed_mps = float(anchor_speed_mps)
        self.anchor_tolerance_m = float(anchor_tolerance_m)

    def update(self, motion: FootMotion, plan: BalancePlan, foot: int, t: float,
               measured: Optional[Sequence[float]] = None) -> FootMotion:
        """One foot's motion after the update at time t (s): re-targeted to the plan's
        step in progress, landed, or moved to the measured foot ([x, xdot, xddot,
        in_contact] of all feet, 8 values; None: not measured). Returns `motion`
        itself when nothing changes."""
        new_motion = self._next_motion(motion, plan, foot, t)
        if measured is not None and isinstance(new_motion, FootOnGround):
            x, xdot, _, in_contact = measured[4 * foot:4 * foot + 4]
            if in_contact > 0.5 and abs(xdot) < self.anchor_speed_mps and \
                    abs(x - new_motion.position_m) > self.anchor_tolerance_m:
                new_motion = FootOnGround(float(x))
        return new_motion

    def _next_motion(self, motion: FootMotion, plan: BalancePlan, foot: int,
                     t: float) -> FootMotion:
        step = self._step_in_progress(plan, foot, t)
        if step is not None and not (
                isinstance(motion, FootSwing) and motion.target_m == step.position_m
                and motion.touchdown_time_s == step.touchdown_time_s):
            return self._retarget(motion, step, t)
        if isinstance(motion, FootSwing) and not motion.is_airborne(t):
            return FootOnGround(motion.target_m)
        return motion

    @staticmethod
    def _step_in_progress(plan: BalancePlan, foot: int, t: float) -> Optional[PlannedStep]:
        """The plan's first step of `foot` whose swing contains t (or starts now)."""
        for i, step in enumerate(plan.steps):
            if step.foot != foot:
                continue
            if step.liftoff_time_s <= t + _SAME_TIME_S and t < step.touchdown_time_s:
                for field in ("position_m", "touchdown_time_s"):
                    value = getattr(step, field)
                    require(_is_finite_number(value), f"plan.steps[{i}].{field}", value,
                            "a finite number")
                return step
        return None

    def _retarget(self, motion: FootMotion, step: PlannedStep, t: float) -> FootMotion:
        """A new quintic from the foot's state at t to the step's landing, at rest."""
        remaining_s = step.touchdown_time_s - t
        if remaining_s < self.min_swing_time_s:
            return FootOnGround(float(step.position_m))
        if isinstance(motion, FootSwing) and motion.is_airborne(t):
            p0, v0, a0 = motion.horizontal(t)
            phase = motion.phase(t)
        else:
            # On the ground, or a swing that has just landed: lift off from rest.
            p0 = motion.position_m if isinstance(motion, FootOnGround) else motion.target_m
            v0 = a0 = phase = 0.0
        coefficients = quintic_coefficients(p0, v0, a0, float(step.position_m), remaining_s)
        return FootSwing(start_time_s=t, coefficients=tuple(float(c) for c in coefficients),
                      target_m=float(step.position_m),
                      touchdown_time_s=float(step.touchdown_time_s), phase_at_start=phase)

    @staticmethod
    def foot_state(motion: FootMotion, t: float) -> Tuple[float, float, float, float]:
        """[x, xdot, xddot, in_contact] of one foot at time t (m, m/s, m/s^2, 1 or 0)."""
        if isinstance(motion, FootOnGround):
            return motion.position_m, 0.0, 0.0, 1.0
        x, xdot, xddot = motion.horizontal(t)
        return x, xdot, xddot, 0.0 if motion.is_airborne(t) else 1.0

    def ankle_height(self, motion: FootMotion, t: float) -> float:
        """The ankle's height above the ground at time t (m)."""
        if isinstance(motion, FootOnGround):
            return self.ankle_height_m
        return self.ankle_height_m + self.step_height_m * height_bump(motion.phase(t))


class SwingFootInterpolator(LeafSystem):
    """Ankle trajectories of both feet that follow the planner's footsteps.

    Frames and units: W is the world frame, x forward, z up, the ground at z = 0; every
    x is an ankle's, in W (m), as in `BalancePlan`; times are absolute (s). Feet are
    indexed LEFT = 0, RIGHT = 1.

    Horizontal motion (section II-C). Each foot's abstract state is either "on the
    ground at x" or "a quintic in progress" (its absolute start time, coefficients,
    landing x and touchdown time). A periodic unrestricted update every
    `update_period_s` reads the plan and, for each foot:

    - if the plan has a step of that foot whose swing contains the current time t
      (lift-off <= t < touchdown; a lift-off between two updates takes effect at the
      next one) and whose landing x or touchdown time differs from the quintic in
      progress (a foot on the ground has none), it re-targets: a new quintic from the
      foot's position, velocity and acceleration at t (those of the old quintic; a foot
      on the ground starts at rest) to the step's landing x with zero velocity and
      acceleration, over the time left until the step's touchdown. The motion is thus
      C2-continuous across re-targets. If less than `min_swing_time_s` is left, the
      foot lands at the step's x at once: such a short quintic would need an
      unbounded acceleration;
    - otherwise a swing whose touchdown time has passed ends: the foot is on the
      ground at its landing x. A swing whose step has left the plan carries on to its
      landing x (a foot is not stopped in the air).

    Measured feet (optional). With `measured_feet_state` connected (the estimator's
    feet_state: [x, xdot, xddot, in_contact] of each measured ankle), the same update
    moves a foot that is on the ground (not in a swing) to where the measured foot
    stands, when the measured foot is in contact, slower than `anchor_speed_mps` and
    more than `anchor_tolerance_m` away: a real foot lands a few centimetres off its
    target (it bounces and slides at the impact), and the planner, which reads this
    system's feet, then plans the CoP and the next footstep (grouping the feet) about
    the feet as they are rather than as they were meant to be.

    Height (our choice: the paper is sagittal and gives none). The ankle height is
    `ankle_height_m + step_height_m * height_bump(s)`, with s the fraction of the swing
    done: 0 when the foot leaves the ground, 1 at touchdown, growing linearly in time.
    When a re-target moves the touchdown time, s carries on from the value reached to 1
    at the new touchdown, so the height stays continuous (its velocity may jump).

    Outputs are computed at the context's time from the stored quintic, not at the last
    update; they depend on the state and time only, never directly on `plan`, so they
    may feed the planner without an algebraic loop.

    Input ports:
        plan: AbstractValue of `BalancePlan`; only `steps` is read.
        measured_feet_state (optional, 8): the measured feet [x, xdot, xddot,
            in_contact] of LEFT then RIGHT (m, m/s, m/s^2, 1 or 0); see above.

    Output ports:
        feet_state: 8-vector [x, xdot, xddot, in_contact] of LEFT then RIGHT: ankle x
            in W (m), its velocity (m/s) and acceleration (m/s^2), and in_contact 1.0
            when the foot is on the ground, 0.0 in the air.
        feet_pose: 6-vector [x, z, pitch] of LEFT then RIGHT: ankle x in W (m), ankle
            height above the ground (m), foot pitch about y (rad), always 0 (flat).
    """

    def __init__(self, initial_foot_positions_m: Sequence[float] = (0.0, 0.0), *,
                 update_period_s: float = 0.005, step_height_m: float = 0.05,
                 ankle_height_m: float = 0.039 * BodyParameters().height_m,
                 min_swing_time_s: float = 0.001, anchor_speed_mps: float = 0.05,
                 anchor_tolerance_m: float = 0.001):
        """Declares the `plan` input, one abstract state per foot, the update and outputs.

        Args:
            initial_foot_positions_m: [left, right] ankle x in W of the feet, on the
                ground, in the default context (m).
            update_period_s: period of the update that reads the plan (s), > 0.
            step_height_m: top of the swing above the standing ankle height (m), >= 0.
            ankle_height_m: ankle height above the sole when standing (m), >= 0. The
                default is 0.039 H of the default body (Winter's anthropometric tables,
                see `BodyParameters`).
            min_swing_time_s: a re-target with less time than this left lands the foot
                at once (s), > 0.
            anchor_speed_mps: a foot on the ground moves to the measured one only when
                that is slower than this (m/s), > 0.
            anchor_tolerance_m: ... and farther than this (m), >= 0.

        Raises:
            ParameterError: an argument is outside what is allowed.
        """
        super().__init__()
        name = type(self).__name__
        self._check_positions(initial_foot_positions_m, f"{name}.initial_foot_positions_m")
        require(_is_finite_number(update_period_s) and update_period_s > 0,
                f"{name}.update_period_s", update_period_s, "a finite number > 0")
        self.core = SwingFeetCore(step_height_m=step_height_m,
                                  ankle_height_m=ankle_height_m,
                                  min_swing_time_s=min_swing_time_s,
                                  anchor_speed_mps=anchor_speed_mps,
                                  anchor_tolerance_m=anchor_tolerance_m, owner=name)
        self._update_period_s = float(update_period_s)

        self._plan_port = self.DeclareAbstractInputPort(
            "plan", AbstractValue.Make(_empty_plan()))
        self._measured_port = self.DeclareVectorInputPort("measured_feet_state", 8)
        self._motion_indices = tuple(
            self.DeclareAbstractState(AbstractValue.Make(FootOnGround(float(x))))
            for x in initial_foot_positions_m)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            self._update_period_s, 0.0, self._update_motions)

        depends_on = {self.time_ticket()} | {
            self.abstract_state_ticket(i) for i in self._motion_indices}
        self._feet_state_port = self.DeclareVectorOutputPort(
            "feet_state", 8, self._calc_feet_state, prerequisites_of_calc=depends_on)
        self._feet_pose_port = self.DeclareVectorOutputPort(
            "feet_pose", 6, self._calc_feet_pose, prerequisites_of_calc=depends_on)

    def get_plan_input_port(self) -> InputPort:
        return self._plan_port

    def get_measured_feet_state_input_port(self) -> InputPort:
        return self._measured_port

    def get_feet_state_output_port(self) -> OutputPort:
        return self._feet_state_port

    def get_feet_pose_output_port(self) -> OutputPort:
        return self._feet_pose_port

    @property
    def update_period_s(self) -> float:
        """Period of the update that reads the plan (s)."""
        return self._update_period_s

    def SetFootPositions(self, context: Context, foot_positions_m: Sequence[float]) -> None:
        """Puts both feet on the ground, at rest, at the given ankle x.

        Args:
            context: this system's context.
            foot_positions_m: [left, right] ankle x in W (m).

        Raises:
            ParameterError: not two finite numbers.
        """
        self._check_positions(foot_positions_m, "foot_positions_m")
        for index, x in zip(self._motion_indices, foot_positions_m):
            context.SetAbstractState(index, FootOnGround(float(x)))

    @staticmethod
    def _check_positions(positions, field: str) -> None:
        require(isinstance(positions, (Sequence, np.ndarray)) and len(positions) == 2
                and all(_is_finite_number(x) for x in positions), field, positions,
                "two finite numbers [left, right] (m)")

    def _motion(self, context: Context, foot: int) -> FootMotion:
        return context.get_abstract_state(self._motion_indices[foot]).get_value()

    def _update_motions(self, context: Context, state: State) -> None:
        plan: BalancePlan = self._plan_port.Eval(context)
        t = context.get_time()
        measured = (self._measured_port.Eval(context)
                    if self._measured_port.HasValue(context) else None)
        for foot in (LEFT, RIGHT):
            motion = self._motion(context, foot)
            new_motion = self.core.update(motion, plan, foot, t, measured)
            if new_motion is not motion:
                state.get_mutable_abstract_state(self._motion_indices[foot]).set_value(
                    new_motion)

    def _foot_state(self, context: Context, foot: int) -> Tuple[float, float, float, float]:
        """[x, xdot, xddot, in_contact] of one foot at the context's time."""
        return self.core.foot_state(self._motion(context, foot), context.get_time())

    def _calc_feet_state(self, context: Context, output: BasicVector) -> None:
        # Tuples of floats, no numpy: this runs at every controller tick.
        output.SetFromVector(self._foot_state(context, LEFT)
                             + self._foot_state(context, RIGHT))

    def _calc_feet_pose(self, context: Context, output: BasicVector) -> None:
        feet_state = self._feet_state_port.Eval(context)  # cached: the same motions
        pose = []
        for foot in (LEFT, RIGHT):
            pose += [float(feet_state[4 * foot]),
                     self.core.ankle_height(self._motion(context, foot),
                                            context.get_time()), 0.0]
        output.SetFromVector(pose)
