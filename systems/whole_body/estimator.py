"""`HumanoidStateEstimatorCore`: the planner's reduced state read off the humanoid's
state and contact results, with no ports (`HumanoidStateEstimator`, in
whole_body.estimator_system, is its LeafSystem).

It is a "perfect" estimator: everything comes from the plant's true state (and, when
given, its contact results) by kinematics; there is no noise and no filter. Frames: W,
x forward, z up; pitches about +y, positive when a body's top tilts forward. SI units.
"""

from __future__ import annotations

import math
from typing import List, Optional, Tuple

import numpy as np
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Context

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import ParameterError, require
from balance_mpc.models.errors import finite_number as _finite


class HumanoidStateEstimatorCore:
    """The CoM, trunk and feet states of a biped from a context of its plant.

    Each method reads a plant context that holds the state to estimate from (the
    caller's; the core keeps none) and, where it says so, the sums of `ContactSums`.

    Args:
        plant: the finalized plant holding the biped (e.g. the humanoid added by
            AddHumanoid).
        model_instance: the biped's model instance; None means the one whose body is
            named `names.trunk`.
        names: the names of the biped's trunk, leg joints, feet, heels and toes; None
            means BipedNames(), the humanoid's.
        contact_force_threshold_N: a foot is in contact when its normal contact force
            exceeds this (N), >= 0.
        sole_height_threshold_m: without contact results, a foot is in contact when its
            sole is lower than this above z = 0 (m).

    Raises:
        ParameterError: for an unfinalized plant, a name of `names` that is not in the
            plant (the error names the field), or bad thresholds.
    """

    def __init__(self, plant: MultibodyPlant, *,
                 model_instance: Optional[ModelInstanceIndex] = None,
                 names: Optional[BipedNames] = None,
                 contact_force_threshold_N: float = 20.0,
                 sole_height_threshold_m: float = 0.005):
        require(isinstance(plant, MultibodyPlant) and plant.is_finalized(), "plant", plant,
                "a finalized MultibodyPlant")
        require(_finite(contact_force_threshold_N) and contact_force_threshold_N >= 0,
                "contact_force_threshold_N", contact_force_threshold_N,
                "a finite number >= 0")
        require(_finite(sole_height_threshold_m), "sole_height_threshold_m",
                sole_height_threshold_m, "a finite number")
        names = BipedNames() if names is None else names
        require(isinstance(names, BipedNames), "names", names, "a BipedNames or None")
        model_instance = names.FindModelInstance(plant, model_instance)
        self._names = names
        self._plant = plant
        self._instance = model_instance
        self._force_threshold_N = float(contact_force_threshold_N)
        self._height_threshold_m = float(sole_height_threshold_m)

        self._trunk = plant.GetBodyByName(names.trunk, model_instance)
        self._ankles = [plant.GetJointByName(name, model_instance).frame_on_child()
                        for name in names.ankles]
        self._sole_points = [[plant.GetFrameByName(heel, model_instance),
                              plant.GetFrameByName(toe, model_instance)]
                             for heel, toe in zip(names.heels, names.toes)]
        self._humanoid_bodies = {int(i) for i in plant.GetBodyIndices(model_instance)}
        self._feet = [int(plant.GetBodyByName(name, model_instance).index())
                      for name in names.feet]

    @property
    def plant(self) -> MultibodyPlant:
        """The plant whose contexts the methods read."""
        return self._plant

    @property
    def names(self) -> BipedNames:
        """The names the biped's parts were found by."""
        return self._names

    def ContactSums(self, results: Optional[ContactResults]) -> Tuple[
            Optional[np.ndarray], Optional[List[float]]]:
        """(f_W, normal_N): the sum of the contact forces on the biped (N, in W) and
        the normal force on each foot (N, left then right); (None, None) for no
        results.

        Raises:
            ParameterError: the results hold hydroelastic contacts (only point
                contacts are read).
        """
        if results is None:
            return None, None
        if results.num_hydroelastic_contacts() > 0:
            raise ParameterError(
                f"contact_results holds {results.num_hydroelastic_contacts()} hydroelastic "
                f"contacts; HumanoidStateEstimator reads point contacts only: build the "
                f"plant with contact_model='point' (see HumanoidPlantConfig).")
        f_W = np.zeros(3)
        normal_N = [0.0, 0.0]
        humanoid, foot_bodies = self._humanoid_bodies, self._feet
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            force = info.contact_force()
            # contact_force() is the force on body B; A gets its opposite.
            if b in humanoid:
                f_W += force
            if a in humanoid:
                f_W -= force
            sides = [side for side, foot in enumerate(foot_bodies) if foot in (a, b)]
            if not sides:
                continue
            # nhat_BA_W points from B into A; compression pushes B along -nhat_BA_W.
            f_n = -force.dot(info.point_pair().nhat_BA_W)
            for side in sides:
                normal_N[side] += f_n
        return f_W, normal_N

    def ComState(self, plant_context: Context, f_W: Optional[np.ndarray]) -> List[float]:
        """[x, xdot, xddot] of the whole-body CoM (m, m/s, m/s^2); xddot = (f_W[0] +
        m g_x) / m from the contact forces' sum f_W (N), 0 when f_W is None."""
        p = self._plant.CalcCenterOfMassPositionInWorld(plant_context, [self._instance])
        v = self._plant.CalcCenterOfMassTranslationalVelocityInWorld(plant_context,
                                                                     [self._instance])
        a = 0.0
        if f_W is not None:
            mass = self._plant.CalcTotalMass(plant_context, [self._instance])
            g_W = self._plant.gravity_field().gravity_vector()
            a = f_W[0] / mass + g_W[0]
        return [p[0], v[0], a]

    def TrunkState(self, plant_context: Context) -> List[float]:
        """[theta, thetadot, 0] of the trunk frame T in W (rad, rad/s, rad/s^2)."""
        R_WT = self._trunk.EvalPoseInWorld(plant_context).rotation().matrix()
        w_WT_W = self._trunk.EvalSpatialVelocityInWorld(plant_context).rotational()
        return [math.atan2(R_WT[0, 2], R_WT[2, 2]), w_WT_W[1], 0.0]

    def FeetState(self, plant_context: Context,
                  normal_N: Optional[List[float]]) -> np.ndarray:
        """[x, xdot, 0, in_contact] of the left then the right ankle (8 numbers): in
        contact by the feet's normal forces `normal_N` (N) when given, else by the
        soles' height."""
        feet = np.zeros(8)
        for side in (0, 1):
            ankle = self._ankles[side]
            x = ankle.CalcPoseInWorld(plant_context).translation()[0]
            xdot = ankle.CalcSpatialVelocityInWorld(plant_context).translational()[0]
            if normal_N is not None:
                in_contact = normal_N[side] > self._force_threshold_N
            else:
                sole_z = min(frame.CalcPoseInWorld(plant_context).translation()[2]
                             for frame in self._sole_points[side])
                in_contact = sole_z < self._height_threshold_m
            feet[4 * side:4 * side + 4] = [x, xdot, 0.0, 1.0 if in_contact else 0.0]
        return feet

    def ComHeight(self, plant_context: Context) -> List[float]:
        """[z] of the whole-body CoM (m)."""
        p = self._plant.CalcCenterOfMassPositionInWorld(plant_context, [self._instance])
        return [p[2]]
