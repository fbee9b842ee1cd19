"""HumanoidStateEstimator: the planner's reduced state read off the humanoid's state.

The LeafSystem over `HumanoidStateEstimatorCore` (whole_body.estimator), which does the
kinematics; this system declares the ports and caches the plant context and the
contact sums per Context. It is a "perfect" estimator: everything comes from the
plant's true state (and, when connected, its contact results) by kinematics; there is
no noise and no filter.
"""

from __future__ import annotations

from typing import Optional

from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (BasicVector, Context, InputPort, LeafSystem,
                                       OutputPort, ValueProducer)

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.systems.whole_body.estimator import HumanoidStateEstimatorCore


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
        self._core = HumanoidStateEstimatorCore(
            plant, model_instance=model_instance, names=names,
            contact_force_threshold_N=contact_force_threshold_N,
            sole_height_threshold_m=sole_height_threshold_m)
        self._plant = plant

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
    def core(self) -> HumanoidStateEstimatorCore:
        """The plain-Python estimator this system calls."""
        return self._core

    @property
    def names(self) -> BipedNames:
        """The names the biped's parts were found by."""
        return self._core.names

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

    def _CalcContactSums(self, context: Context, value: AbstractValue) -> None:
        """The core's ContactSums of the connected contact results (None if none)."""
        port = self._contact_results_port
        value.set_value(self._core.ContactSums(
            port.Eval(context) if port.HasValue(context) else None))

    def _CalcComState(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._core.ComState(
            self._PlantContext(context), self._contact_sums_entry.Eval(context)[0]))

    def _CalcTrunkState(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._core.TrunkState(self._PlantContext(context)))

    def _CalcFeetState(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._core.FeetState(
            self._PlantContext(context), self._contact_sums_entry.Eval(context)[1]))

    def _CalcComHeight(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._core.ComHeight(self._PlantContext(context)))
