"""HumanoidStateEstimator: the planner's reduced state read off the humanoid's state.

It is a "perfect" estimator: everything comes from the plant's true state (and, when
connected, its contact results) by kinematics; there is no noise and no filter.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (BasicVector, Context, InputPort, LeafSystem,
                                       OutputPort, ValueProducer)

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import ParameterError, require
from balance_mpc.models.errors import finite_number as _finite


class HumanoidStateEstimator(LeafSystem):
    """The CoM, trunk and feet states of the humanoid, in the world frame W.

    Input ports:
        state: the plant's state vector [q; v] (plant.num_multibody_states()), e.g. from
            the plant's `state` output port.
        contact_results: optional; the plant's ContactResults (AbstractValue), e.g. from
            its `contact_results` output port. Only point contacts are read (the
            humanoid's feet touch through spheres); results holding hydroelastic
            contacts raise ParameterError.

    Output ports (x is horizontal, forward; z up; angles are pitches about y, positive
    when a body's top tilts forward):
        com_state: [x, xdot, xddot] of the humanoid's whole-body CoM (m, m/s, m/s^2).
            xddot = (sum of the x contact forces on the humanoid + m g_x) / m when
            contact_results is connected, else 0. External forces other than contact
            (a push through `applied_spatial_force`, say) are not in it.
        trunk_state: [theta, thetadot, thetaddot] of the trunk (rad, rad/s, rad/s^2):
            theta = atan2(R_WT[0, 2], R_WT[2, 2]), the pitch of the trunk frame T in W,
            and thetadot the y component of T's angular velocity in W. thetaddot is 0:
            the state holds no accelerations.
        feet_state: [x, xdot, xddot, in_contact] of the left foot then the right foot
            (8 numbers; index with FOOT_X, FOOT_XDOT, FOOT_XDDOT, FOOT_IN_CONTACT plus
            4 * side). x is the world x of the ankle joint (the origin of its frame on
            the foot), xdot its rate; xddot is 0 (no accelerations in the state).
            in_contact is 1.0 or 0.0: with contact_results connected, whether the
            normal contact forces on the foot sum to more than
            `contact_force_threshold_N`; without, whether the lower of the sole's heel
            and toe points is less than `sole_height_threshold_m` above the ground
            plane z = 0.
        com_height: [z] of the whole-body CoM (m).
    """

    FOOT_X = 0
    FOOT_XDOT = 1
    FOOT_XDDOT = 2
    FOOT_IN_CONTACT = 3

    def __init__(self, plant: MultibodyPlant, *,
                 model_instance: Optional[ModelInstanceIndex] = None,
                 names: Optional[BipedNames] = None,
                 contact_force_threshold_N: float = 20.0,
                 sole_height_threshold_m: float = 0.005):
        """Declares the ports.

        Args:
            plant: the finalized plant holding the biped (e.g. the humanoid added by
                AddHumanoid).
            model_instance: the biped's model instance; None means the one whose
                body is named `names.trunk`.
            names: the names of the biped's trunk, leg joints, feet, heels and toes;
                None means BipedNames(), the humanoid's.
            contact_force_threshold_N: a foot is in contact when its normal contact
                force exceeds this (N), >= 0.
            sole_height_threshold_m: without contact results, a foot is in contact when
                its sole is lower than this above z = 0 (m).

        Raises:
            ParameterError: for an unfinalized plant, a name of `names` that is not
                in the plant (the error names the field), or bad thresholds.
        """
        super().__init__()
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

        self._state_port = self.DeclareVectorInputPort("state",
                                                       plant.num_multibody_states())
        self._contact_results_port = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        # The plant's context at the input state, per Context and made once per state:
        # every output's kinematics read it.
        self._plant_context_entry = self.DeclareCacheEntry(
            "the plant context at the input state", ValueProducer(
                allocate=lambda: AbstractValue.Make(plant.CreateDefaultContext()),
                calc=self._CalcPlantContext),
            prerequisites_of_calc={self.input_port_ticket(self._state_port.get_index())})
        # The contact results' sums that com_state and feet_state read, made once per
        # contact results (one pass over the contacts for both).
        self._contact_sums_entry = self.DeclareCacheEntry(
            "the contact forces on the humanoid and the feet's normal forces",
            ValueProducer(allocate=lambda: AbstractValue.Make((None, None)),
                          calc=self._CalcContactSums),
            prerequisites_of_calc={self.input_port_ticket(
                self._contact_results_port.get_index())})
        self._com_state_port = self.DeclareVectorOutputPort("com_state", 3,
                                                            self._CalcComState)
        self._trunk_state_port = self.DeclareVectorOutputPort("trunk_state", 3,
                                                              self._CalcTrunkState)
        self._feet_state_port = self.DeclareVectorOutputPort("feet_state", 8,
                                                             self._CalcFeetState)
        self._com_height_port = self.DeclareVectorOutputPort("com_height", 1,
                                                             self._CalcComHeight)

    @property
    def names(self) -> BipedNames:
        """The names the biped's parts were found by."""
        return self._names

    def get_state_input_port(self) -> InputPort:
        """The `state` input port: the plant's [q; v]."""
        return self._state_port

    def get_contact_results_input_port(self) -> InputPort:
        """The optional `contact_results` input port (ContactResults)."""
        return self._contact_results_port

    def get_com_state_output_port(self) -> OutputPort:
        """The `com_state` output port: CoM [x, xdot, xddot] (m, m/s, m/s^2)."""
        return self._com_state_port

    def get_trunk_state_output_port(self) -> OutputPort:
        """The `trunk_state` output port: [theta, thetadot, 0] (rad, rad/s, rad/s^2)."""
        return self._trunk_state_port

    def get_feet_state_output_port(self) -> OutputPort:
        """The `feet_state` output port: [x, xdot, 0, in_contact] left, then right."""
        return self._feet_state_port

    def get_com_height_output_port(self) -> OutputPort:
        """The `com_height` output port: [z] of the CoM (m)."""
        return self._com_height_port

    def _CalcPlantContext(self, context: Context, value: AbstractValue) -> None:
        self._plant.SetPositionsAndVelocities(value.get_mutable_value(),
                                              self._state_port.Eval(context))

    def _PlantContext(self, context: Context) -> Context:
        """The plant's context at this system's input state (a cache entry)."""
        return self._plant_context_entry.Eval(context)

    def _ContactResults(self, context: Context) -> Optional[ContactResults]:
        if not self._contact_results_port.HasValue(context):
            return None
        results = self._contact_results_port.Eval(context)
        if results.num_hydroelastic_contacts() > 0:
            raise ParameterError(
                f"contact_results holds {results.num_hydroelastic_contacts()} hydroelastic "
                f"contacts; HumanoidStateEstimator reads point contacts only: build the "
                f"plant with contact_model='point' (see HumanoidPlantConfig).")
        return results

    def _CalcContactSums(self, context: Context, value: AbstractValue) -> None:
        """(f_W, normal_N): the sum of the contact forces on the humanoid (N, in W) and
        the normal force on each foot (N, left then right); (None, None) without
        contact results."""
        results = self._ContactResults(context)
        if results is None:
            value.set_value((None, None))
            return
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
        value.set_value((f_W, normal_N))

    def _CalcComState(self, context: Context, output: BasicVector) -> None:
        plant_context = self._PlantContext(context)
        p = self._plant.CalcCenterOfMassPositionInWorld(plant_context, [self._instance])
        v = self._plant.CalcCenterOfMassTranslationalVelocityInWorld(plant_context,
                                                                     [self._instance])
        a = 0.0
        f_W = self._contact_sums_entry.Eval(context)[0]
        if f_W is not None:
            mass = self._plant.CalcTotalMass(plant_context, [self._instance])
            g_W = self._plant.gravity_field().gravity_vector()
            a = f_W[0] / mass + g_W[0]
        output.SetFromVector([p[0], v[0], a])

    def _CalcTrunkState(self, context: Context, output: BasicVector) -> None:
        plant_context = self._PlantContext(context)
        R_WT = self._trunk.EvalPoseInWorld(plant_context).rotation().matrix()
        w_WT_W = self._trunk.EvalSpatialVelocityInWorld(plant_context).rotational()
        output.SetFromVector([math.atan2(R_WT[0, 2], R_WT[2, 2]), w_WT_W[1], 0.0])

    def _CalcFeetState(self, context: Context, output: BasicVector) -> None:
        plant_context = self._PlantContext(context)
        normal_N = self._contact_sums_entry.Eval(context)[1]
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
        output.SetFromVector(feet)

    def _CalcComHeight(self, context: Context, output: BasicVector) -> None:
        plant_context = self._PlantContext(context)
        p = self._plant.CalcCenterOfMassPositionInWorld(plant_context, [self._instance])
        output.SetFromVector([p[2]])
