"""`WholeBodyController`: the LeafSystem that runs `WholeBodyControllerCore` once per
control period (the QP, its tasks and rows: whole_body.controller)."""

from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import (Context, InputPort, LeafSystem, OutputPort,
                                       ValueProducer)

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import finite_number as _finite
from balance_mpc.models.errors import require
from balance_mpc.systems.whole_body.controller import WholeBodyControllerCore
from balance_mpc.systems.whole_body.controller_parameters import (
    QpTick, WholeBodyControllerParameters)


class WholeBodyController(LeafSystem):
    """Joint torques that realise the balance plan (see whole_body.controller).

    Input ports:
        state: the plant's [q; v] (plant.num_multibody_states()).
        com_reference (3): the plan's CoM [x, xdot, xddot] now (m, m/s, m/s^2).
        trunk_reference (3): the plan's trunk [theta, thetadot, thetaddot] (rad, ...).
        cop_reference (1): the plan's CoP x now (m).
        feet_state (8): the swing-foot interpolator's [x, xdot, xddot, in_contact] of the
            left then the right ankle (m, m/s, m/s^2, 1 or 0).
        feet_pose (6): the interpolator's [x, z, pitch] of the left then the right ankle
            (m, m, rad).
        desired_state (optional): a full plant state [q; v] whose joint coordinates are
            the posture reference (e.g. WholeBodyIk's desired_state).

    Output ports:
        actuation: the joint torques u (plant.num_actuators(), N m), in the plant's
            actuator order, within the effort limits: discrete state, computed by a
            periodic update every `update_period_s` (and at initialization) from the
            inputs at that time and held until the next one. The update's offset is
            half a period by default: with a discrete plant of the same period, the
            torques the plant applies at a step were computed from the state its last
            step made.

    Args:
        plant, parameters, nominal_positions, model_instance, names,
            trunk_pitch_limits_rad: those of WholeBodyControllerCore (the plant is read
            through a context of the core's own; the nominal positions are the posture
            reference when desired_state is not connected).
        update_period_s: the control period (s), e.g. the plant's time step or a
            multiple of it (the torques are held between updates).
        update_offset_s: the time of the first periodic update (s), in
            [0, update_period_s); None means half the period. Put it half a plant step
            off the plant's steps: an update at the time of a plant step reads the
            state before that step.

    Raises:
        ParameterError: for an unfinalized plant, a name of `names` that is not in
            the plant (the error names the field), bad parameters, bad trunk limits or
            nominal positions of the wrong size.
    """

    def __init__(self, plant: MultibodyPlant, *,
                 parameters: Optional[WholeBodyControllerParameters] = None,
                 nominal_positions: Optional[ArrayLike] = None,
                 model_instance: Optional[ModelInstanceIndex] = None,
                 names: Optional[BipedNames] = None,
                 update_period_s: float = 1e-3,
                 update_offset_s: Optional[float] = None,
                 trunk_pitch_limits_rad: Optional[Tuple[float, float]] = None):
        super().__init__()
        require(_finite(update_period_s) and update_period_s > 0, "update_period_s",
                update_period_s, "a finite number > 0")
        if update_offset_s is None:
            update_offset_s = 0.5 * update_period_s
        require(_finite(update_offset_s) and 0 <= update_offset_s < update_period_s,
                "update_offset_s", update_offset_s,
                "a finite number >= 0 and < update_period_s, or None")
        self._core = core = WholeBodyControllerCore(
            plant, parameters=parameters, nominal_positions=nominal_positions,
            model_instance=model_instance, names=names,
            trunk_pitch_limits_rad=trunk_pitch_limits_rad)
        nq, nv, nu = plant.num_positions(), plant.num_velocities(), core.num_actuators
        self._state_port = self.DeclareVectorInputPort("state", nq + nv)
        self._com_ref_port = self.DeclareVectorInputPort("com_reference", 3)
        self._trunk_ref_port = self.DeclareVectorInputPort("trunk_reference", 3)
        self._cop_ref_port = self.DeclareVectorInputPort("cop_reference", 1)
        self._feet_state_port = self.DeclareVectorInputPort("feet_state", 8)
        self._feet_pose_port = self.DeclareVectorInputPort("feet_pose", 6)
        self._desired_state_port = self.DeclareVectorInputPort("desired_state", nq + nv)
        # The torques are discrete state. By default the update comes half a period
        # after each step of a discrete plant of the same period, so that the plant
        # applies torques computed from its latest state (and not from the one before);
        # a slower controller over a 1 ms plant takes an offset of half a plant step.
        self._period = float(update_period_s)
        self._offset = float(update_offset_s)
        self._torque_index = self.DeclareDiscreteState(nu)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, self._offset,
                                                self._Update)
        self.DeclareInitializationDiscreteUpdateEvent(self._Update)
        self._actuation_port = self.DeclareStateOutputPort("actuation", self._torque_index)
        # The tick records: a cache entry that nothing invalidates, appended to by the
        # update (what Drake's VectorLogSink does), so that they live in each Context.
        self._ticks_entry = self.DeclareCacheEntry(
            "the controller's tick records", ValueProducer(
                allocate=lambda: AbstractValue.Make([]), calc=lambda context, value: None),
            prerequisites_of_calc={self.nothing_ticket()})

    # ---- ports ------------------------------------------------------------------------
    def get_state_input_port(self) -> InputPort:
        return self._state_port

    def get_com_reference_input_port(self) -> InputPort:
        return self._com_ref_port

    def get_trunk_reference_input_port(self) -> InputPort:
        return self._trunk_ref_port

    def get_cop_reference_input_port(self) -> InputPort:
        return self._cop_ref_port

    def get_feet_state_input_port(self) -> InputPort:
        return self._feet_state_port

    def get_feet_pose_input_port(self) -> InputPort:
        return self._feet_pose_port

    def get_desired_state_input_port(self) -> InputPort:
        return self._desired_state_port

    def get_actuation_output_port(self) -> OutputPort:
        return self._actuation_port
    @property
    def core(self) -> WholeBodyControllerCore:
        """The plain-Python controller this system calls each period."""
        return self._core

    @property
    def parameters(self) -> WholeBodyControllerParameters:
        return self._core.parameters

    @property
    def effort_limits(self) -> np.ndarray:
        """The actuators' effort limits (N m), in actuator order."""
        return self._core.effort_limits

    @property
    def com_height_target_m(self) -> float:
        """The CoM height h the controller keeps (m): the nominal posture's."""
        return self._core.com_height_target_m

    def com_height_target(self, trunk_pitch_rad: float) -> float:
        """The CoM height the controller keeps with the trunk at this pitch (m) (see
        WholeBodyControllerCore.com_height_target)."""
        return self._core.com_height_target(trunk_pitch_rad)

    def GetTicks(self, context: Context) -> List[QpTick]:
        """The tick records (QpTick) of this system's `context`, oldest first; a tick
        whose QP failed (and kept the last torques) has solver "failed"."""
        self.ValidateContext(context)
        return self._ticks_entry.get_mutable_cache_entry_value(
            context).GetMutableValueOrThrow()

    def FindTicks(self, root_context: Context) -> List[QpTick]:
        """The tick records of this system in a Diagram's root context."""
        return self.GetTicks(self.GetMyContextFromRoot(root_context))

    def Clear(self, context: Context) -> None:
        """Forgets the tick records of `context`."""
        self.GetTicks(context).clear()

    def _Update(self, context: Context, discrete_state) -> None:
        """One control tick: the core's torques from the inputs now, held until the
        next tick; its record appended to the context's tick log."""
        desired = self._desired_state_port
        u, tick = self._core.Solve(
            context.get_time(), self._state_port.Eval(context),
            self._com_ref_port.Eval(context), self._trunk_ref_port.Eval(context),
            float(self._cop_ref_port.Eval(context)[0]), self._feet_state_port.Eval(context),
            self._feet_pose_port.Eval(context),
            desired.Eval(context) if desired.HasValue(context) else None,
            context.get_discrete_state(self._torque_index).get_value())
        # The log's entry directly: GetTicks' context validation is for callers, not
        # for every control tick.
        self._ticks_entry.get_mutable_cache_entry_value(
            context).GetMutableValueOrThrow().append(tick)
        discrete_state.set_value(self._torque_index, u)
