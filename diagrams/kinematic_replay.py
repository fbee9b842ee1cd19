"""The reduced model's motion shown on the humanoid, through the IK, without physics.

The paper's simulation is the reduced model (LIP + flywheel + feet); its Fig 4 shows
that motion as snapshots of a human figure. Here each logged instant of a reduced run
becomes a whole-body posture of the shipped humanoid through `SagittalWholeBodyIk`,
with the targets (world frame W, x forward, z up, pitches about y, forward positive):

- CoM p_WCcm = [x(t), h]: x from the run, z the body's CoM height h (the LIP's);
- trunk pitch theta(t) from the run;
- each foot: ankle x from the feet log; ankle z = a + l height_bump(s) while the foot is
  in the air, a otherwise, with a the model's ankle height above the sole (0.039 H),
  l the swing foot interpolator's step height and s in [0, 1] the fraction of the
  swing done (from the contact flags of the feet log: 0 at the last sample on the
  ground, 1 at the first one back on it); foot pitch 0 (flat).

The humanoid cannot always meet all of these: the LIP's constant height and flat feet
are the reduced model's idealisations, its CoM x, trunk pitch and footholds are what
the planner decided. Where the legs cannot reach, the idealisations give way, the least
needed (see `_PostureSolver`), and the trajectory reports by how much:

- the rear foot of a double support whose flat foot is out of reach (too far, or past
  the ankle's dorsiflexion limit) rolls onto its toe, which stays where the flat
  foot's toe was: the heel rises by the smallest pitch that reaches it (toe-off);
- a foot that leaves the ground rolled onto its toe keeps that offset from the
  nominal swing at lift-off and sheds it smoothly, 1 - (3 s^2 - 2 s^3), by touchdown;
- if that is not enough (or in single support, or with the feet together), the CoM
  target comes down below h to the highest height at which the legs reach their feet
  (bending forward at the hips lowers a real body's CoM too).

On the paper's Fig 4 run (Table I body) the CoM x, trunk pitch and ankle points are
met to 1e-5 m and rad; the CoM comes down by at most 6.0 cm (the trunk's bend alone
lowers it 7.3 cm at its largest pitch, 0.85 rad; 4.5 cm at 0.7 rad with the converged
search), the rear heel rises by at most 0.12 rad and no ankle moves more than 1 cm
from the log; a lifted foot pitches by up to 0.1 rad where the
ankle's dorsiflexion limit stops it staying flat.

Nothing is simulated: the postures are the IK's, played back in Meshcat
(`record_kinematic_replay`) or drawn as stick figures (`fig4_snapshots`). The CoP is
the run's, not a contact force's.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np
from pydrake.geometry import (Cylinder, Meshcat, MeshcatCone, MeshcatVisualizer,
                              MeshcatVisualizerParams, Rgba, Role, SceneGraph, Sphere)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.errors import require
from balance_mpc.models.humanoid import (AddHumanoid, HumanoidNames, HumanoidParameters,
                                         StandingPosition)
from balance_mpc.systems.whole_body.ik import SagittalWholeBodyIk
from balance_mpc.systems.swing_foot_interpolator import SwingFootInterpolator, height_bump

_FPS = 50.0
_ROOT = "/kinematic_replay"
_OVERLAY_Y_M = -0.25           # overlays drawn between the camera (at -y) and the body
_FIRST_SOLVE_ITERATIONS = 100
_SOLVE_ITERATIONS = 20
_SNAPSHOTS = 6
_MET_TOLERANCE = 1e-5          # m for an ankle point, rad for a foot pitch
_REAR_FOOT_GAP_M = 0.01        # a foot this far behind the other is the rear foot
_MAX_HEEL_RISE_RAD = 0.8       # the toe-off search goes no farther
_HEEL_RISE_RESOLUTION_RAD = 1e-4
_HEIGHT_STEP_M = 0.002         # first step of the search for a reachable CoM height,
_MAX_LOWERING_M = 0.3          # which goes no lower than this below h
_HEIGHT_RESOLUTION_M = 1e-4    # and bisects to this


def _step_height_default_m() -> float:
    """The step height of a SwingFootInterpolator built with its defaults (the reduced
    run's), read from its signature so that the two cannot drift apart."""
    return float(inspect.signature(SwingFootInterpolator.__init__)
                 .parameters["step_height_m"].default)


@dataclass(frozen=True)
class IkErrors:
    """How well the IK met its targets, and how far the targets had to give way: the
    largest values over a trajectory, measured on the plant's kinematics.

    Attributes:
        com_m: max |p_WCcm(q) - [x, z]| (m), [x, z] the CoM target used.
        com_x_m: max |x of p_WCcm(q) - x of the run| (m).
        com_lowered_m: max h - z (m): how far the CoM target came down below the LIP's
            height for the legs to reach (0: never).
        trunk_rad: max |trunk pitch(q) - theta of the run| (rad).
        feet_m: max over both feet of |ankle point(q) - ankle target used| (m).
        heel_rise_rad: max pitch target of a foot rolled onto its toe (rad) (0: never).
        ankle_shift_m: max |ankle x target used - ankle x of the feet log| (m), from
            the toe-offs (and the swings that start from one).
        grounded_foot_pitch_rad: max |foot pitch(q) - target| of feet on the ground.
        swing_foot_pitch_rad: max |foot pitch(q) - target| of a foot in the air (rad);
            not 0 where the ankle's dorsiflexion limit keeps a lifted foot from
            following it (a cosmetic error: its ankle point is met).
    """

    com_m: float
    com_x_m: float
    com_lowered_m: float
    trunk_rad: float
    feet_m: float
    heel_rise_rad: float
    ankle_shift_m: float
    grounded_foot_pitch_rad: float
    swing_foot_pitch_rad: float


@dataclass
class KinematicTrajectory:
    """The humanoid's postures along a reduced run (unpacks as `times, q = ...`).

    Attributes:
        times_s: (k,) the run's log times (s).
        positions: (k, nq) the plant's generalized positions q at those times (planar
            base then joints, the order of the plant `_humanoid_plant` builds).
        com_targets: (k, 2) CoM targets [x, z] used (m): z is h, or lower where the
            legs cannot reach with it at h.
        trunk_targets: (k,) trunk pitch targets (rad), the run's.
        feet_targets: (k, 6) targets used, [left ankle x, z, pitch, right ankle x, z,
            pitch] (m, rad): the nominal ones but for toe-offs and the swings that
            start from them.
        nominal_feet_targets: (k, 6) the same from the feet log, feet flat.
        in_contact: (k, 2) whether each foot (left, right) is on the ground (the log's).
        errors: the largest errors and relaxations over the run.
    """

    times_s: np.ndarray
    positions: np.ndarray
    com_targets: np.ndarray
    trunk_targets: np.ndarray
    feet_targets: np.ndarray
    nominal_feet_targets: np.ndarray
    in_contact: np.ndarray
    errors: IkErrors

    def __iter__(self) -> Iterator[np.ndarray]:
        yield self.times_s
        yield self.positions


def _check_result(result) -> int:
    """The number of samples of a ReducedResult, or ParameterError saying what is wrong."""
    for name in ("times_s", "com", "trunk", "cop", "feet", "push_force"):
        require(hasattr(result, name), "result", type(result).__name__,
                f"a ReducedResult (with a '{name}' field)")
    t = np.asarray(result.times_s, dtype=float)
    k = t.shape[0] if t.ndim == 1 else -1
    require(k >= 1, "result.times_s", f"an array of shape {t.shape}",
            "a non-empty 1-D array: the result of a run that logged at least one sample")
    for name, shape in (("com", (k, 3)), ("trunk", (k, 3)), ("feet", (k, 8)),
                        ("cop", (k,)), ("push_force", (k,))):
        v = np.asarray(getattr(result, name), dtype=float)
        require(v.shape == shape, f"result.{name}", f"an array of shape {v.shape}",
                f"of shape {shape}, one row per log time")
        require(bool(np.all(np.isfinite(v))), f"result.{name}", "an array with NaN or inf",
                "finite")
    require(bool(np.all(np.isfinite(t))) and bool(np.all(np.diff(t) > 0)),
            "result.times_s", "times not finite or not increasing",
            "finite and strictly increasing")
    return k


def _humanoid_plant(scenario: Scenario,
                    builder: Optional[DiagramBuilder] = None
                    ) -> Tuple[MultibodyPlant, SceneGraph]:
    """A finalized continuous MultibodyPlant with the humanoid (planar base, ground)
    registered with a SceneGraph, in `builder` (a fresh one if None). Never stepped: it
    is used for kinematics and drawing only."""
    builder = DiagramBuilder() if builder is None else builder
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.set_name("plant")
    AddHumanoid(plant, parameters=HumanoidParameters(body=scenario.body))
    plant.Finalize()
    return plant, scene_graph


def _ankle_height_m(plant: MultibodyPlant) -> float:
    """Height of the ankle point above the sole (m), from the model's sole frame."""
    return float(-plant.GetFrameByName(HumanoidNames.SOLES[0])
                 .GetFixedPoseInBodyFrame().translation()[2])


def _swing_phase(times: np.ndarray, in_contact: np.ndarray, min_swing_s: float
                 ) -> np.ndarray:
    """Fraction s of the swing done at each sample, 0 where the foot is on the ground.

    A swing runs from the last sample on the ground before it (s = 0) to the first one
    back on it (s = 1), linearly in time. A swing still going at the end of the log
    ends at the later of the last log time and lift-off + `min_swing_s`, so the foot
    does not drop to the ground at the last sample.
    """
    k = len(times)
    s = np.zeros(k)
    i = 0
    while i < k:
        if in_contact[i]:
            i += 1
            continue
        j = i
        while j < k and not in_contact[j]:
            j += 1
        t_lift = times[i - 1] if i > 0 else times[i]
        t_land = times[j] if j < k else max(times[-1], t_lift + min_swing_s)
        duration = max(t_land - t_lift, 1e-12)
        s[i:j] = np.clip((times[i:j] - t_lift) / duration, 0.0, 1.0)
        i = j
    return s


def _smoothstep(s: float) -> float:
    """3 s^2 - 2 s^3: from 0 at s = 0 to 1 at s = 1 with zero slope at both ends."""
    return s * s * (3.0 - 2.0 * s)


def _pitch(R: np.ndarray) -> float:
    """The pitch of a rotation about y, R = R_y(pitch) (rad)."""
    return math.atan2(R[0, 2], R[2, 2])


def _wrap(angle: float) -> float:
    return float((angle + math.pi) % (2 * math.pi) - math.pi)


@dataclass
class _Posture:
    """One instant's IK outcome: whether every target was met, q, the CoM height and
    the feet targets used."""

    met: bool
    positions: np.ndarray
    com_z: float
    feet: np.ndarray


class _PostureSolver:
    """The IK of one instant, with the idealisations of the module docstring giving way.

    At a CoM height z the IK is solved with the nominal feet; if the rear foot of a
    double support is not met, its pitch phi about the toe is bisected to the smallest
    that meets it (a foot further up its toe is nearer the hip and needs less
    dorsiflexion). The height is h if that meets every target; otherwise z steps down
    from the last instant's height in doubling steps (`_HEIGHT_STEP_M` first) to a
    height that does, and is bisected to the highest one. "Met": the CoM within the
    IK's tolerance and, measured on the plant, every ankle point and every grounded
    foot's pitch within `_MET_TOLERANCE` (a foot in the air needs only its ankle
    point: its flatness is cosmetic).
    """

    def __init__(self, plant: MultibodyPlant, instance, q_standing: np.ndarray):
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._ik = SagittalWholeBodyIk(plant, model_instance=instance)
        self._q_standing = q_standing
        self._ankles = [plant.GetJointByName(n, instance).frame_on_child()
                        for n in HumanoidNames.ANKLES]
        self._feet = [plant.GetBodyByName(n, instance) for n in HumanoidNames.FEET]
        # The toe from the ankle point, in the foot frame (x, z).
        self._toe_from_ankle = []
        for f, name in enumerate(HumanoidNames.TOES):
            p_FT = plant.GetFrameByName(name, instance).GetFixedPoseInBodyFrame() \
                .translation()
            p_FA = self._ankles[f].GetFixedPoseInBodyFrame().translation()
            self._toe_from_ankle.append((float(p_FT[0] - p_FA[0]),
                                         float(p_FT[2] - p_FA[2])))

    def toe_off(self, nominal: np.ndarray, foot: int, phi: float) -> np.ndarray:
        """The feet targets with `foot` pitched by phi about its toe, which stays where
        the flat foot's toe is: ankle = toe - R_y(phi) (toe - ankle)."""
        feet = nominal.copy()
        dx, dz = self._toe_from_ankle[foot]
        c, s = math.cos(phi), math.sin(phi)
        toe_x, toe_z = nominal[3 * foot] + dx, nominal[3 * foot + 1] + dz
        feet[3 * foot: 3 * foot + 3] = (toe_x - (dx * c + dz * s),
                                        toe_z - (-dx * s + dz * c), phi)
        return feet

    def _met_feet(self, q: np.ndarray, feet: np.ndarray, grounded) -> List[bool]:
        self._plant.SetPositions(self._context, q)
        met = []
        for f in (0, 1):
            p = self._ankles[f].CalcPoseInWorld(self._context).translation()
            ok = math.hypot(p[0] - feet[3 * f], p[2] - feet[3 * f + 1]) <= _MET_TOLERANCE
            if grounded[f]:
                R = self._feet[f].EvalPoseInWorld(self._context).rotation().matrix()
                ok = ok and abs(_wrap(_pitch(R) - feet[3 * f + 2])) <= _MET_TOLERANCE
            met.append(ok)
        return met

    def _solve(self, x: float, z: float, theta: float, feet: np.ndarray, q: np.ndarray,
               grounded) -> Tuple[bool, List[bool], np.ndarray]:
        solution = self._ik.Solve([x, z], theta, feet, initial_positions=q,
                                  max_iterations=_SOLVE_ITERATIONS)
        if not solution.converged:
            # The warm start can sit at a straight knee, where the Newton steps of the
            # trunk position stall: start again from the standing posture.
            solution = self._ik.Solve([x, z], theta, feet,
                                      initial_positions=self._q_standing,
                                      max_iterations=_FIRST_SOLVE_ITERATIONS)
        met = self._met_feet(solution.positions, feet, grounded)
        return solution.converged, met, solution.positions

    def _at_height(self, x: float, z: float, theta: float, nominal: np.ndarray,
                   grounded, rear: Optional[int], q: np.ndarray) -> _Posture:
        converged, met, q_z = self._solve(x, z, theta, nominal, q, grounded)
        if converged and all(met):
            return _Posture(True, q_z, z, nominal)
        if rear is None or met[rear]:
            return _Posture(False, q_z, z, nominal)
        feet = self.toe_off(nominal, rear, _MAX_HEEL_RISE_RAD)
        converged, met, q_hi = self._solve(x, z, theta, feet, q, grounded)
        if not (converged and met[rear]):
            return _Posture(False, q_z, z, nominal)
        lo, hi = 0.0, _MAX_HEEL_RISE_RAD
        while hi - lo > _HEEL_RISE_RESOLUTION_RAD:
            mid = 0.5 * (lo + hi)
            feet_mid = self.toe_off(nominal, rear, mid)
            converged, met_mid, q_mid = self._solve(x, z, theta, feet_mid, q, grounded)
            if converged and met_mid[rear]:
                hi, feet, met, q_hi = mid, feet_mid, met_mid, q_mid
            else:
                lo = mid
        return _Posture(all(met), q_hi, z, feet)

    def solve(self, x: float, h: float, theta: float, nominal: np.ndarray, grounded,
              q: np.ndarray, z_hint: float) -> _Posture:
        """The posture of one instant (class docstring), warm-started from q; the
        search for a lower CoM height starts at `z_hint` (the last instant's)."""
        rear = None
        if all(grounded):
            gap = nominal[3] - nominal[0]
            if abs(gap) > _REAR_FOOT_GAP_M:
                rear = 0 if gap > 0 else 1

        def at(z: float, q_start: np.ndarray) -> _Posture:
            return self._at_height(x, z, theta, nominal, grounded, rear, q_start)

        at_h = at(h, q)
        if at_h.met:
            return at_h
        # Bracket the highest height that meets the targets, from the hint outwards
        # with doubling steps, then bisect.
        step = _HEIGHT_STEP_M
        z0 = min(z_hint, h - step)
        posture = at(z0, q)
        if posture.met:
            low, high = posture, h
            while True:
                z_up = low.com_z + step
                if z_up >= h:
                    break
                posture = at(z_up, low.positions)
                if not posture.met:
                    high = z_up
                    break
                low, step = posture, 2 * step
        else:
            low, high = None, z0
            while low is None:
                z_down = high - step
                if z_down < h - _MAX_LOWERING_M:
                    return at_h  # out of reach at every height: the IK's nearest
                posture = at(z_down, q)
                if posture.met:
                    low = posture
                else:
                    high, step = z_down, 2 * step
        assert low is not None
        while high - low.com_z > _HEIGHT_RESOLUTION_M:
            mid = 0.5 * (high + low.com_z)
            posture = at(mid, low.positions)
            if posture.met:
                low = posture
            else:
                high = mid
        return low


def kinematic_humanoid_trajectory(result, scenario: Scenario, *,
                                  step_height_m: Optional[float] = None
                                  ) -> KinematicTrajectory:
    """The humanoid's positions at each logged time of a reduced-model run, by IK.

    The targets are those of the module docstring, relaxed where the humanoid cannot
    meet them (toe-off of the rear foot, then a lower CoM; reported in `errors`). The
    first sample is solved from the standing posture, each next one warm-started from
    the previous solution. The errors are measured on the plant's kinematics.

    Args:
        result: a ReducedResult (from `simulate_reduced(scenario)`).
        scenario: its scenario (its body gives h and the model's check).
        step_height_m: top of the swing above the ankle height (m), >= 0; None means
            the SwingFootInterpolator's default, the one the reduced run uses.

    Returns:
        The KinematicTrajectory; `times, q = kinematic_humanoid_trajectory(...)` also
        works.

    Raises:
        ParameterError: the result is empty or malformed, or step_height_m is not a
            number >= 0.
    """
    k = _check_result(result)
    if step_height_m is None:
        step_height_m = _step_height_default_m()
    require(isinstance(step_height_m, (int, float)) and math.isfinite(step_height_m)
            and step_height_m >= 0, "step_height_m", step_height_m, "a finite number >= 0")
    body = scenario.body
    h = body.com_height_m
    plant, _ = _humanoid_plant(scenario)
    context = plant.CreateDefaultContext()
    instance = plant.GetModelInstanceByName(HumanoidNames.MODEL)
    q = StandingPosition(plant, parameters=body)
    solver = _PostureSolver(plant, instance, q)
    ankle_z = _ankle_height_m(plant)

    times = np.asarray(result.times_s, dtype=float)
    feet_log = np.asarray(result.feet, dtype=float)
    com_x = np.asarray(result.com, float)[:, 0]
    trunk_targets = np.asarray(result.trunk, float)[:, 0].copy()
    nominal = np.zeros((k, 6))
    in_contact = feet_log[:, [3, 7]] > 0.5
    phase = np.zeros((k, 2))
    for f in (0, 1):
        phase[:, f] = _swing_phase(times, in_contact[:, f],
                                   scenario.mpc.min_step_duration_s)
        lift = np.array([step_height_m * height_bump(s) if s > 0 else 0.0
                         for s in phase[:, f]])
        nominal[:, 3 * f] = feet_log[:, 4 * f]
        nominal[:, 3 * f + 1] = ankle_z + lift

    trunk = plant.GetBodyByName(HumanoidNames.TRUNK, instance)
    feet_bodies = [plant.GetBodyByName(n, instance) for n in HumanoidNames.FEET]
    ankles = [plant.GetJointByName(n, instance).frame_on_child()
              for n in HumanoidNames.ANKLES]
    positions = np.zeros((k, plant.num_positions()))
    com_targets = np.zeros((k, 2))
    feet_targets = np.zeros((k, 6))
    err = dict(com=0.0, com_x=0.0, trunk=0.0, feet=0.0, grounded=0.0, swing=0.0)
    lift_off_offset = np.zeros(6)
    for i in range(k):
        targets = nominal[i].copy()
        for f in (0, 1):
            sl = slice(3 * f, 3 * f + 3)
            if i > 0 and in_contact[i - 1, f] and not in_contact[i, f]:
                lift_off_offset[sl] = feet_targets[i - 1, sl] - nominal[i - 1, sl]
            if not in_contact[i, f]:
                targets[sl] += lift_off_offset[sl] * (1.0 - _smoothstep(phase[i, f]))
        posture = solver.solve(float(com_x[i]), h, float(trunk_targets[i]), targets,
                               tuple(bool(c) for c in in_contact[i]), q,
                               z_hint=h if i == 0 else float(com_targets[i - 1, 1]))
        q = posture.positions
        positions[i] = q
        com_targets[i] = com_x[i], posture.com_z
        feet_targets[i] = posture.feet
        plant.SetPositions(context, q)
        p_WC = plant.CalcCenterOfMassPositionInWorld(context, [instance])
        err["com"] = max(err["com"],
                         math.hypot(p_WC[0] - com_x[i], p_WC[2] - posture.com_z))
        err["com_x"] = max(err["com_x"], abs(float(p_WC[0]) - com_x[i]))
        theta = _pitch(trunk.EvalPoseInWorld(context).rotation().matrix())
        err["trunk"] = max(err["trunk"], abs(_wrap(theta - trunk_targets[i])))
        for f in (0, 1):
            p = ankles[f].CalcPoseInWorld(context).translation()
            err["feet"] = max(err["feet"], math.hypot(p[0] - posture.feet[3 * f],
                                                      p[2] - posture.feet[3 * f + 1]))
            R = feet_bodies[f].EvalPoseInWorld(context).rotation().matrix()
            pitch = abs(_wrap(_pitch(R) - posture.feet[3 * f + 2]))
            key = "grounded" if in_contact[i, f] else "swing"
            err[key] = max(err[key], pitch)
    return KinematicTrajectory(
        times_s=times.copy(), positions=positions, com_targets=com_targets,
        trunk_targets=trunk_targets, feet_targets=feet_targets,
        nominal_feet_targets=nominal, in_contact=in_contact,
        errors=IkErrors(
            com_m=float(err["com"]), com_x_m=float(err["com_x"]),
            com_lowered_m=float(h - com_targets[:, 1].min()),
            trunk_rad=float(err["trunk"]), feet_m=float(err["feet"]),
            heel_rise_rad=float(np.max(feet_targets[:, [2, 5]])),
            ankle_shift_m=float(np.max(np.abs(feet_targets[:, [0, 3]]
                                              - nominal[:, [0, 3]]))),
            grounded_foot_pitch_rad=float(err["grounded"]),
            swing_foot_pitch_rad=float(err["swing"])))


def _check_trajectory(trajectory: KinematicTrajectory, result, plant: MultibodyPlant
                      ) -> None:
    require(isinstance(trajectory, KinematicTrajectory), "trajectory",
            type(trajectory).__name__, "a KinematicTrajectory or None")
    require(trajectory.positions.shape == (len(result.times_s), plant.num_positions())
            and np.array_equal(trajectory.times_s, np.asarray(result.times_s, float)),
            "trajectory", f"positions of shape {trajectory.positions.shape}",
            "the kinematic_humanoid_trajectory of this result")


def _set_arrow(meshcat: Meshcat, path: str, tip_W: np.ndarray, direction_W: np.ndarray,
               length_m: float, head_m: float, time_s: float) -> None:
    """Poses the arrow at `path` (shaft `path`/shaft of unit length, head `path`/head)
    so that its tip is at tip_W and it points along direction_W (W, m), at time_s."""
    d = np.asarray(direction_W, float) / np.linalg.norm(direction_W)
    shaft = max(length_m - head_m, 1e-3)
    # MeshcatCone has its apex at its origin and opens along +z; Cylinder is centred.
    meshcat.SetTransform(f"{path}/head", RigidTransform(
        RotationMatrix.MakeFromOneVector(-d, 2), tip_W), time_s)
    meshcat.SetTransform(f"{path}/shaft", RigidTransform(
        RotationMatrix.MakeFromOneVector(d, 2), tip_W - d * (head_m + 0.5 * shaft)),
        time_s)
    meshcat.SetProperty(f"{path}/shaft", "scale", [1.0, 1.0, shaft], time_s)


def _add_arrow(meshcat: Meshcat, path: str, radius_m: float, head_m: float,
               rgba: Rgba) -> None:
    meshcat.SetObject(f"{path}/shaft", Cylinder(radius_m, 1.0), rgba)
    meshcat.SetObject(f"{path}/head", MeshcatCone(head_m, 2 * radius_m, 2 * radius_m),
                      rgba)


def _push_point_W(result, scenario: Scenario, k: int) -> np.ndarray:
    """Where the push acts in the reduced model, at the CoM x and the push height."""
    h = scenario.body.com_height_m if scenario.push.height_m is None \
        else scenario.push.height_m
    return np.array([float(result.com[k, 0]), 0.0, h])


def record_kinematic_replay(result, scenario: Scenario, meshcat: Meshcat, *,
                            trajectory: Optional[KinematicTrajectory] = None) -> str:
    """Records the humanoid following a reduced run in `meshcat`; returns the HTML.

    The humanoid (MeshcatVisualizer of a plant that is never stepped) is posed at the
    IK positions, frame by frame at 50 frames/s, with the recording on; the CoP is a
    red arrow pointing down at the ground beside the feet, the push an orange arrow
    ending at its point of application while it acts.

    Args:
        result: a ReducedResult.
        scenario: its scenario.
        meshcat: where to draw (headless is fine); the caller's, never created here.
        trajectory: `kinematic_humanoid_trajectory(result, scenario)` if already
            computed; None computes it.

    Returns:
        The text of meshcat.StaticHtml(): one self-contained HTML file.

    Raises:
        ParameterError: the result is empty or malformed, or the trajectory is not
            this result's.
    """
    _check_result(result)
    builder = DiagramBuilder()
    plant, scene_graph = _humanoid_plant(scenario, builder)
    if trajectory is None:
        trajectory = kinematic_humanoid_trajectory(result, scenario)
    _check_trajectory(trajectory, result, plant)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                MeshcatVisualizerParams())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    visualizer.Delete()
    meshcat.Delete(_ROOT)
    _add_arrow(meshcat, f"{_ROOT}/cop", 0.008, 0.04, Rgba(0.9, 0.1, 0.1, 1.0))
    meshcat.SetObject(f"{_ROOT}/cop_mark", Cylinder(0.02, 0.004), Rgba(0.9, 0.1, 0.1, 1))
    _add_arrow(meshcat, f"{_ROOT}/push", 0.015, 0.06, Rgba(1.0, 0.6, 0.0, 1.0))
    meshcat.SetCameraPose(np.array([0.4, -3.0, 1.0]), np.array([0.3, 0.0, 0.7]))

    t = trajectory.times_s
    push_dir = np.asarray(scenario.push.unit_direction_W(), float)
    meshcat.StartRecording(frames_per_second=_FPS, set_visualizations_while_recording=False)
    for tf in np.arange(t[0], t[-1] + 1e-9, 1.0 / _FPS):
        k = min(int(np.searchsorted(t, tf - 1e-9)), len(t) - 1)
        context.SetTime(tf)
        plant.SetPositions(plant_context, trajectory.positions[k])
        visualizer.ForcedPublish(visualizer.GetMyContextFromRoot(context))
        cop = float(result.cop[k])
        _set_arrow(meshcat, f"{_ROOT}/cop", np.array([cop, _OVERLAY_Y_M, 0.0]),
                   np.array([0.0, 0.0, -1.0]), 0.2, 0.04, tf)
        meshcat.SetTransform(f"{_ROOT}/cop_mark",
                             RigidTransform([cop, _OVERLAY_Y_M, 0.002]), tf)
        active = bool(abs(result.push_force[k]) > 0)
        tip = _push_point_W(result, scenario, k) + np.array([0.0, _OVERLAY_Y_M, 0.0])
        _set_arrow(meshcat, f"{_ROOT}/push", tip, push_dir, 0.4, 0.06, tf)
        meshcat.SetProperty(f"{_ROOT}/push", "visible", active, tf)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return meshcat.StaticHtml()


def _default_snapshot_times(result, scenario: Scenario) -> np.ndarray:
    """About six instants from the push to the end of the recovery: the later of the
    last touchdown and the time the body came to rest (the run's end if neither)."""
    t = np.asarray(result.times_s, float)
    start = min(max(scenario.push.start_time_s, t[0]), t[-1])
    end = max([s.touchdown_time_s for s in getattr(result, "steps", [])]
              + [result.rest_time_s if getattr(result, "rest_time_s", None) is not None
                 else t[-1]])
    end = min(max(end, start), t[-1])
    return np.linspace(start, end, _SNAPSHOTS)


def _trunk_drawing(plant: MultibodyPlant, scene_graph: SceneGraph):
    """The head sphere of the trunk, (centre in the trunk frame, radius), from the
    model's illustration geometry; None if it has no sphere."""
    inspector = scene_graph.model_inspector()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    for geometry_id in inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(trunk.index()),
                                               Role.kIllustration):
        shape = inspector.GetShape(geometry_id)
        if isinstance(shape, Sphere):
            return (inspector.GetPoseInFrame(geometry_id).translation(), shape.radius())
    return None


def fig4_snapshots(result, scenario: Scenario, path: Union[str, Path],
                   times: Optional[Sequence[float]] = None, *,
                   trajectory: Optional[KinematicTrajectory] = None) -> Path:
    """Writes a PNG of stick-figure snapshots of the recovery (the paper's Fig 4).

    Sagittal view (x right, z up), one panel per instant side by side on the same
    world axes: trunk and head, thighs, shanks and feet (left leg blue, right leg
    orange) from the plant's kinematics at the IK positions, the CoM (black dot), the
    CoP as a red arrow below the feet pointing up at it, and the push (orange arrow)
    while it acts.

    Args:
        result: a ReducedResult.
        scenario: its scenario.
        path: the PNG file to write (its folder must exist).
        times: the instants (s) within the run; None: six from the push to the end of
            the recovery.
        trajectory: `kinematic_humanoid_trajectory(result, scenario)` if already
            computed; None computes it.

    Returns:
        The path written.

    Raises:
        ParameterError: the result is empty or malformed, a time is outside the run,
            or the trajectory is not this result's.
    """
    # A bare Figure draws with Agg whatever pyplot's backend is, and touches no GUI.
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    _check_result(result)
    t_log = np.asarray(result.times_s, float)
    snap = _default_snapshot_times(result, scenario) if times is None \
        else np.asarray(times, dtype=float).reshape(-1)
    require(snap.size >= 1 and bool(np.all(np.isfinite(snap)))
            and bool(np.all((snap >= t_log[0] - 1e-9) & (snap <= t_log[-1] + 1e-9))),
            "times", times,
            f"one or more finite times within the run, [{t_log[0]}, {t_log[-1]}] s")
    plant, scene_graph = _humanoid_plant(scenario)
    if trajectory is None:
        trajectory = kinematic_humanoid_trajectory(result, scenario)
    _check_trajectory(trajectory, result, plant)
    context = plant.CreateDefaultContext()
    instance = plant.GetModelInstanceByName(HumanoidNames.MODEL)
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK, instance)
    head = _trunk_drawing(plant, scene_graph)
    joints = {n: plant.GetJointByName(n, instance).frame_on_child()
              for n in HumanoidNames.JOINTS}
    heels = [plant.GetFrameByName(n, instance) for n in HumanoidNames.HEELS]
    toes = [plant.GetFrameByName(n, instance) for n in HumanoidNames.TOES]
    legs = ((HumanoidNames.HIPS[0], HumanoidNames.KNEES[0], HumanoidNames.ANKLES[0]),
            (HumanoidNames.HIPS[1], HumanoidNames.KNEES[1], HumanoidNames.ANKLES[1]))
    colors = ("#4d80cc", "#cc7340")
    push_dir = np.asarray(scenario.push.unit_direction_W(), float)

    x_lo = min(float(np.min(result.feet[:, [0, 4]])), float(np.min(result.cop))) - 0.35
    x_hi = max(float(np.max(result.feet[:, [0, 4]])), float(np.max(result.cop))) + 0.45
    fig = Figure(figsize=(2.0 * len(snap) + 0.6, 4.4), dpi=110, layout="constrained")
    axes = fig.subplots(1, len(snap), sharey=True, squeeze=False)[0]
    for ax, ts in zip(axes, snap):
        k = min(int(np.searchsorted(t_log, ts - 1e-9)), len(t_log) - 1)
        plant.SetPositions(context, trajectory.positions[k])

        def xz(frame):
            p = frame.CalcPoseInWorld(context).translation()
            return p[0], p[2]

        ax.axhline(0.0, color="0.3", lw=1.2)
        ax.fill_between([x_lo, x_hi], -0.25, 0.0, color="0.9", lw=0)
        for f, (hip, knee, ankle) in enumerate(legs):
            chain = [xz(joints[hip]), xz(joints[knee]), xz(joints[ankle]),
                     xz(toes[f]), xz(heels[f]), xz(joints[ankle])]
            ax.plot(*zip(*chain), color=colors[f], lw=2.5, solid_joinstyle="round")
        X_WT = trunk.EvalPoseInWorld(context)
        if head is not None:
            centre, radius = head
            neck = X_WT @ (centre - np.array([0.0, 0.0, radius]))
            c = X_WT @ centre
            ax.add_patch(Circle((c[0], c[2]), radius, facecolor="0.75",
                                edgecolor="0.35", lw=1.5))
        else:
            # No head to end at: draw the trunk twice as long as its CoM is high.
            neck = X_WT @ (2.0 * trunk.CalcCenterOfMassInBodyFrame(context))
        hip_mid = X_WT.translation()
        ax.plot([hip_mid[0], neck[0]], [hip_mid[2], neck[2]], color="0.35", lw=4,
                solid_capstyle="round")
        p_WC = plant.CalcCenterOfMassPositionInWorld(context, [instance])
        ax.plot(p_WC[0], p_WC[2], "o", color="k", ms=5)
        cop = float(result.cop[k])
        ax.annotate("", xy=(cop, 0.0), xytext=(cop, -0.22),
                    arrowprops=dict(arrowstyle="-|>", color="#d62728", lw=2))
        if abs(result.push_force[k]) > 0:
            p = _push_point_W(result, scenario, k)
            ax.annotate("", xy=(p[0], p[2]),
                        xytext=(p[0] - 0.35 * push_dir[0], p[2] - 0.35 * push_dir[2]),
                        arrowprops=dict(arrowstyle="-|>", color="#ff9900", lw=2.5))
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(-0.25, 1.95)
        ax.set_aspect("equal")
        ax.set_title(f"t = {t_log[k]:.2f} s", fontsize=10)
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("z (m)")
    fig.suptitle(f"{scenario.name}: humanoid posed by IK on the reduced-model run "
                 "(CoP: red arrow)", fontsize=10)
    path = Path(path)
    fig.savefig(path)
    return path
