"""Parameters of the body, the push and the MPC scheme, as validated dataclasses.

Every length is in metres, time in seconds, mass in kilograms, angle in radians,
force in newtons. The sagittal axis x points forward, z up; the trunk angle theta is a
pitch about y, positive when the trunk bends forward (the paper's convention: theta_max
is the forward limit).
"""


import dataclasses
import math
from dataclasses import dataclass, field
from typing import List, Optional

from balance_mpc.models.errors import require

GRAVITY = 9.81
"""Norm of gravity (m/s^2): the value the paper's numbers are consistent with."""


CLARABEL_QP_COST = 1
"""What one Clarabel solve counts for in `MpcParameters.max_qps_per_tick`, in QP solves:
the second check of a daqp infeasibility, on the same condensed QP
(`balance_mpc.systems.planner.qp_solver`; its cost: benchmarks/README.md)."""


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


@dataclass
class BodyParameters:
    """The human-sized body of Table I, plus what the paper leaves unstated.

    Table I gives H, m, h, the foot length, the trunk limits, j and tau_max. The others
    are our choices, documented here and in the README:

    - `ankle_from_heel_m`: 0.25 of the foot length. Winter's anthropometric tables put
      the ankle at about a quarter of the foot from the heel (0.039 H above the sole).
    - `com_from_heel_m`: where the standing CoM projects onto the sole. We stand the body
      with the CoM above mid-foot (0.5 of the foot). In quiet human standing the CoM
      projects a few centimetres in front of the ankle, close to mid-foot. This is also
      what the paper's ankle-only limit of 0.37 m/s fits: the capture point may move
      about 0.12-0.13 m ahead of the CoM, i.e. half a foot. With the CoM above the
      ankle it would be about 0.58 m/s.
    - `leg_reach_max_m` (l_max of (15)): the largest horizontal distance between the
      CoM and a foot on the ground. It is 0.5 m: a leg of 0.53 H = 0.933 m (Winter's
      hip height) reaches 0.5 m at a hip lowered by 15 %, the depth of a large
      recovery lunge.
    - `swing_acceleration_max_mps2` (the bound of (16)): 50 m/s^2, i.e. about 5 g. The
      swing foot of a fast human step peaks at several g. See notebooks/fig1 for how
      the optimal step duration depends on it.

    The lateral axis (y, the planner in 3D: docs/planner_3d.md) adds the following; the
    sagittal model reads none of them, so its results do not depend on them:

    - `foot_width_m`: 0.055 H = 0.0968 m, Winter's foot width (Fig 4.1 of "Biomechanics
      and Motor Control of Human Movement", the table the foot length's 0.152 H and the
      hip height's 0.53 H come from). The sole is centred on the ankle in y.
    - `hip_width_m`: the lateral distance between the two hip joint centres, 0.168 m:
      half of Winter's hip width 0.191 H (the pelvis's outer width), i.e. each hip a
      quarter of it from the mid-point, as in the URDF.
    - `trunk_roll_inertia_kgm2`: the inertia j_r of the trunk (HAT: head, arms, trunk,
      pelvis) turning in roll about the axis along x through the mid-point of the two
      hip joints, 8.0 kg m^2. Winter's Table 4.1 (Dempster's data) gives the HAT one
      radius of gyration about its CoM for both transverse axes, so its roll inertia
      about the CoM equals its pitch one, 2.811969 kg m^2 (the value that puts Table
      I's j = 8 kg m^2 about the hip's pitch axis); with the HAT's 0.678 m = 51.528 kg
      at 0.626 L = 0.317307 m above the hips, j_r = 2.811969 + 51.528 x 0.317307^2 =
      8.0 kg m^2 = j. (Dempster's unscaled rho = 0.496 L would give 8.445 kg m^2 for
      both axes.)
    - `trunk_roll_max_rad`: the lean limit |psi| <= psi_max, pi/6 (30 deg) either
      side: the common clinical range of lateral flexion of the thoracolumbar spine
      (about 25-35 deg), with the pelvis kept level. Symmetric, as the body is.
    - `hip_roll_torque_max_Nm`: the bound on the lean torque tau_r = j_r psi'', 150 N m:
      about 2 N m per kg of body mass, the order of the peak isometric hip abduction
      torque of adult men measured by dynamometry. A choice, to be varied on the maps.

    Attributes:
        height_m: body height H (m).
        mass_kg: body mass m (kg).
        com_height_m: CoM height h (m), 0.575 H.
        foot_length_m: foot length (m), 0.152 H.
        ankle_from_heel_m: horizontal distance heel -> ankle (m).
        com_from_heel_m: standing CoM projection measured from the heel (m).
        theta_max_rad: forward trunk rotation limit (rad).
        theta_min_rad: backward trunk rotation limit (rad), negative.
        trunk_inertia_kgm2: trunk inertia j about the hip's pitch axis (kg m^2).
        hip_torque_max_Nm: hip torque limit tau_max (N m).
        leg_reach_max_m: l_max of (15) (m).
        swing_acceleration_max_mps2: bound of (16) on the swing foot (m/s^2).
        gravity_mps2: g (m/s^2).
        foot_width_m: sole width (m), 0.055 H.
        hip_width_m: lateral distance between the hip joint centres (m).
        trunk_roll_inertia_kgm2: trunk inertia j_r about the lean axis (along x through
            the hips' mid-point) (kg m^2).
        trunk_roll_max_rad: lean limit psi_max, |psi| <= psi_max (rad).
        hip_roll_torque_max_Nm: lean torque limit tau_r,max (N m).
    """

    height_m: float = 1.76
    mass_kg: float = 76.0
    com_height_m: float = 1.012
    foot_length_m: float = 0.268
    ankle_from_heel_m: float = 0.067
    com_from_heel_m: float = 0.134
    theta_max_rad: float = math.pi / 2
    theta_min_rad: float = -math.pi / 3
    trunk_inertia_kgm2: float = 8.0
    hip_torque_max_Nm: float = 190.0
    leg_reach_max_m: float = 0.5
    swing_acceleration_max_mps2: float = 50.0
    gravity_mps2: float = GRAVITY
    foot_width_m: float = 0.0968
    hip_width_m: float = 0.168
    trunk_roll_inertia_kgm2: float = 8.0
    trunk_roll_max_rad: float = math.pi / 6
    hip_roll_torque_max_Nm: float = 150.0

    def __post_init__(self):
        for f in ("height_m", "mass_kg", "com_height_m", "foot_length_m",
                  "trunk_inertia_kgm2", "hip_torque_max_Nm", "leg_reach_max_m",
                  "swing_acceleration_max_mps2", "gravity_mps2", "foot_width_m",
                  "trunk_roll_inertia_kgm2", "trunk_roll_max_rad",
                  "hip_roll_torque_max_Nm"):
            v = getattr(self, f)
            require(_finite(v) and v > 0, f"BodyParameters.{f}", v, "a finite number > 0")
        for f in ("ankle_from_heel_m", "com_from_heel_m"):
            v = getattr(self, f)
            require(_finite(v) and 0 <= v <= self.foot_length_m, f"BodyParameters.{f}", v,
                    f"within the foot, 0 <= {f} <= foot_length_m = {self.foot_length_m}")
        require(_finite(self.theta_max_rad) and self.theta_max_rad > 0,
                "BodyParameters.theta_max_rad", self.theta_max_rad, "a finite number > 0")
        require(_finite(self.theta_min_rad) and self.theta_min_rad < 0,
                "BodyParameters.theta_min_rad", self.theta_min_rad, "a finite number < 0")
        require(self.theta_min_rad < self.theta_max_rad, "BodyParameters.theta_min_rad",
                self.theta_min_rad, f"< theta_max_rad = {self.theta_max_rad}")
        require(_finite(self.hip_width_m) and self.hip_width_m >= 0,
                "BodyParameters.hip_width_m", self.hip_width_m, "a finite number >= 0")

    @property
    def omega(self) -> float:
        """Natural frequency sqrt(g / h) of the LIP (1/s)."""
        return math.sqrt(self.gravity_mps2 / self.com_height_m)

    @property
    def heel_from_ankle_m(self) -> float:
        """Heel x minus ankle x (m), negative."""
        return -self.ankle_from_heel_m

    @property
    def toe_from_ankle_m(self) -> float:
        """Toe x minus ankle x (m), positive."""
        return self.foot_length_m - self.ankle_from_heel_m

    @property
    def sole_center_from_ankle_m(self) -> float:
        """Centre of the sole minus ankle x (m): the F of the (21) centring term."""
        return 0.5 * self.foot_length_m - self.ankle_from_heel_m

    @property
    def standing_com_from_ankle_m(self) -> float:
        """Standing CoM x minus ankle x (m)."""
        return self.com_from_heel_m - self.ankle_from_heel_m


@dataclass
class CostWeights:
    """The weights alpha_1..alpha_6 of the cost (21), Table I defaults.

    A term is divided by alpha^2, so a smaller alpha penalises more. `alpha3=None` means
    the swing foot is not modelled at all: no acceleration cost and no bound (16), the
    setting of the paper's "no penalisation" curves (and of its reference [28]).

    Attributes:
        alpha1: CoM velocity (m/s).
        alpha2: trunk angular velocity (rad/s).
        alpha3: swing-foot acceleration (m/s^2), or None for no penalty.
        alpha4: CoM jerk (m/s^3).
        alpha5: trunk angular jerk (rad/s^3).
        alpha6: CoP distance to the centre of the support (m).
    """

    alpha1: float = 1.0
    alpha2: float = 10.0
    alpha3: Optional[float] = 200.0
    alpha4: float = 100.0
    alpha5: float = 300.0
    alpha6: float = 100.0

    def __post_init__(self):
        for f in ("alpha1", "alpha2", "alpha4", "alpha5", "alpha6"):
            v = getattr(self, f)
            require(_finite(v) and v > 0, f"CostWeights.{f}", v, "a finite number > 0")
        if self.alpha3 is not None:
            require(_finite(self.alpha3) and self.alpha3 > 0, "CostWeights.alpha3",
                    self.alpha3, "a finite number > 0, or None for no penalty")


@dataclass
class MpcParameters:
    """The prediction horizon, the gait model and the solver settings.

    Attributes:
        horizon_intervals: N, the number of intervals of length T in the horizon.
        period_s: T (s), also the planner's re-planning period.
        stepping: whether steps may be taken at all (False: the ankle and hip strategies
            only, as in Fig 2).
        hip_strategy: whether the trunk may rotate (False: the ankle strategy alone).
        optimize_durations: whether the durations of the current and next steps are
            decisions (section III); otherwise every step lasts `step_duration_s`.
        step_duration_s: the step duration used when durations are not optimised, and the
            first guess when they are (s).
        min_step_duration_s: lower bound of a step's duration (s).
        max_step_duration_s: upper bound of a step's duration (s).
        step_threshold_m: a planned step shorter than this is not taken (m).
        double_support_s: while the body keeps stepping, how long both feet carry the
            CoP after each touch-down before the next foot lifts off (s), a finite
            number > 0: the CoP is continuous (the jerks are piecewise constant), so
            it needs a double support to pass from one sole to the other. One
            interval by default, as much time as the paper's grid gives the CoP to
            move after a touch-down. The step durations D1 and D2 are swing
            durations, lift-off to touch-down: a later step lands D2 +
            double_support_s after the previous one.
        feet_grouped_m: the feet are side by side (grouped) when their ankles are
            less than this apart (m); a recovery that comes to a stop with them
            farther apart ends with a grouping step. 1 cm, what the Fig 4 and Fig 5
            tests ask; it was step_threshold_m (2 cm), which left the whole body's
            feet 1-2 cm apart when a grouping step landed short (on the 95 pushes of
            the whole-body sweep, 75 instead of 58 meet every Fig 4 criterion).
        step_cost_margin: a step is taken (or stepping goes on) only if it lowers the
            optimal cost (21) by more than this fraction of the cost without it.
        duration_tolerance_s: the accuracy to which the duration search
            (`BalanceMpcCore.iterate_durations`) locates the optimal durations (s).
        max_qps_per_tick: the budget of the planner's one decision rule and duration
            search (`BalanceMpcCore.decide`): at most this many QP solves per tick, a
            Clarabel solve counting as `CLARABEL_QP_COST` of them; a count, not a
            wall-clock deadline, so that a run does not depend on the machine's load.
            An integer >= 1 + CLARABEL_QP_COST (4, the default): the search goes on
            over the following ticks from where it stopped (on a state that holds
            still it ends at the converged answer). None: no limit, every search
            driven to its end in its tick (the converged search, checked against
            Ipopt by `step_timing_reference`; up to 0.4 s on a push tick).
    """

    horizon_intervals: int = 20
    period_s: float = 0.05
    stepping: bool = True
    hip_strategy: bool = True
    optimize_durations: bool = True
    step_duration_s: float = 0.3
    min_step_duration_s: float = 0.15
    max_step_duration_s: float = 0.6
    step_threshold_m: float = 0.02
    double_support_s: float = 0.05
    feet_grouped_m: float = 0.01
    step_cost_margin: float = 1e-3
    duration_tolerance_s: float = 0.002
    max_qps_per_tick: Optional[int] = 4

    def __post_init__(self):
        require(isinstance(self.horizon_intervals, int) and self.horizon_intervals >= 1,
                "MpcParameters.horizon_intervals", self.horizon_intervals,
                "an integer >= 1")
        for f in ("period_s", "step_duration_s", "min_step_duration_s",
                  "max_step_duration_s", "duration_tolerance_s", "double_support_s"):
            v = getattr(self, f)
            require(_finite(v) and v > 0, f"MpcParameters.{f}", v, "a finite number > 0")
        require(self.max_qps_per_tick is None or (
            isinstance(self.max_qps_per_tick, int)
            and not isinstance(self.max_qps_per_tick, bool)
            and self.max_qps_per_tick >= 1 + CLARABEL_QP_COST),
            "MpcParameters.max_qps_per_tick", self.max_qps_per_tick,
            f"None or an integer >= {1 + CLARABEL_QP_COST}")
        require(_finite(self.step_threshold_m) and self.step_threshold_m >= 0,
                "MpcParameters.step_threshold_m", self.step_threshold_m, "a number >= 0")
        require(_finite(self.feet_grouped_m) and self.feet_grouped_m > 0,
                "MpcParameters.feet_grouped_m", self.feet_grouped_m, "a number > 0")
        require(_finite(self.step_cost_margin) and 0 <= self.step_cost_margin < 1,
                "MpcParameters.step_cost_margin", self.step_cost_margin, "in [0, 1)")
        require(self.min_step_duration_s <= self.max_step_duration_s,
                "MpcParameters.min_step_duration_s", self.min_step_duration_s,
                f"<= max_step_duration_s = {self.max_step_duration_s}")
        require(self.min_step_duration_s <= self.step_duration_s
                <= self.max_step_duration_s or not self.optimize_durations,
                "MpcParameters.step_duration_s", self.step_duration_s,
                f"within [min_step_duration_s, max_step_duration_s] = "
                f"[{self.min_step_duration_s}, {self.max_step_duration_s}]")

    @property
    def horizon_s(self) -> float:
        """Length N T of the prediction horizon (s)."""
        return self.horizon_intervals * self.period_s


@dataclass
class PushParameters:
    """A horizontal push: a constant force during a time window.

    Attributes:
        magnitude_body_weights: force as a multiple of the body weight m g (the paper's
            Fig 4 push is 1.5); >= 0.
        duration_s: how long the force acts (s), > 0.
        start_time_s: when it starts (s), >= 0.
        direction_W: unit-free direction in the world frame [x, y, z]; normalised on use.
            [1, 0, 0] pushes forward, [-1, 0, 0] backward.
        height_m: height above the ground where it is applied (m); None means the CoM
            height.
    """

    magnitude_body_weights: float = 1.5
    duration_s: float = 0.05
    start_time_s: float = 0.1
    direction_W: List[float] = field(default_factory=lambda: [1.0, 0.0, 0.0])
    height_m: Optional[float] = None

    def __post_init__(self):
        require(_finite(self.magnitude_body_weights) and self.magnitude_body_weights >= 0,
                "PushParameters.magnitude_body_weights", self.magnitude_body_weights,
                "a finite number >= 0")
        require(_finite(self.duration_s) and self.duration_s > 0,
                "PushParameters.duration_s", self.duration_s, "a finite number > 0")
        require(_finite(self.start_time_s) and self.start_time_s >= 0,
                "PushParameters.start_time_s", self.start_time_s, "a finite number >= 0")
        d = self.direction_W
        require(isinstance(d, (list, tuple)) and len(d) == 3 and all(_finite(x) for x in d)
                and math.hypot(*d) > 0, "PushParameters.direction_W", d,
                "three finite numbers, not all zero")
        if self.height_m is not None:
            require(_finite(self.height_m) and self.height_m >= 0,
                    "PushParameters.height_m", self.height_m, "a number >= 0, or None")

    def unit_direction_W(self) -> List[float]:
        """The direction normalised to unit length."""
        n = math.hypot(*self.direction_W)
        return [x / n for x in self.direction_W]

    def force_N(self, mass_kg: float, gravity_mps2: float = GRAVITY) -> List[float]:
        """The force vector in W (N) for a body of `mass_kg`."""
        f = self.magnitude_body_weights * mass_kg * gravity_mps2
        return [f * x for x in self.unit_direction_W()]

    def is_active(self, t: float) -> bool:
        """Whether the force acts at time t (s): start <= t < start + duration."""
        return self.start_time_s <= t < self.start_time_s + self.duration_s


@dataclass
class PlantPerturbation:
    """How the simulated whole body differs from the model its planner, controller and
    state estimator use (they keep the nominal one). The defaults change nothing.

    Attributes:
        mass_fraction: every body's mass scaled by 1 + x (inertias with it),
            -0.1 <= x <= 0.1.
        trunk_com_fraction: the trunk's CoM, measured from the trunk frame (the hips),
            scaled by 1 + x, -0.1 <= x <= 0.1.
        sensing_delay_ticks: the plant state that the estimator and the controller read
            is this many control periods old: 0, 1 or 2 (the contact results are not
            delayed).
        ground_friction: the ground's Coulomb friction (HumanoidParameters), > 0;
            Drake combines it with the feet's 1.0 as 2 a b / (a + b).
    """

    mass_fraction: float = 0.0
    trunk_com_fraction: float = 0.0
    sensing_delay_ticks: int = 0
    ground_friction: float = 1.0

    def __post_init__(self):
        for name in ("mass_fraction", "trunk_com_fraction"):
            x = getattr(self, name)
            require(_finite(x) and -0.1 <= x <= 0.1, f"PlantPerturbation.{name}", x,
                    "a number in [-0.1, 0.1]")
        require(isinstance(self.sensing_delay_ticks, int)
                and not isinstance(self.sensing_delay_ticks, bool)
                and self.sensing_delay_ticks in (0, 1, 2),
                "PlantPerturbation.sensing_delay_ticks", self.sensing_delay_ticks,
                "0, 1 or 2")
        require(_finite(self.ground_friction) and self.ground_friction > 0,
                "PlantPerturbation.ground_friction", self.ground_friction,
                "a finite number > 0")

    def is_nominal(self) -> bool:
        """Whether it changes nothing."""
        return self == PlantPerturbation()


def replace(obj, **changes):
    """dataclasses.replace that re-runs validation (a thin, named alias)."""
    return dataclasses.replace(obj, **changes)
