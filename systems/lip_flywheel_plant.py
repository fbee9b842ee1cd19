"""`LipFlywheelPlant`: the reduced model (1) as a continuous-time Drake system.

The paper's own simulation: a linear inverted pendulum of height h with a flywheel of
inertia j, driven by the CoP x z and the hip torque tau = j theta'', and pushed by a
horizontal force F at the CoM height. Moments about the CoP give

    m h c'' = m g (c - z) - tau + F h,        j theta'' = tau.

The model is linear, so Drake's error-controlled integrator with a tight accuracy
integrates it to round-off; that is what "integrated exactly" means here.

Input ports:
    cop (1): CoP x (m).
    trunk_torque (1): hip torque tau (N m), forward positive.
    push_force (3): external force at the CoM in W (N); only x is used. Optional:
        unconnected means no push.
Output ports:
    com_state (3): [c, c', c''] (m, m/s, m/s^2), where c'' is the part the ground and the
        trunk produce, m g (c - z) - tau over m h. The push's effect shows in c' (the
        planner treats it as a disturbance it does not measure directly).
    trunk_state (3): [theta, theta', theta''] (rad, rad/s, rad/s^2).
    ground_force (1): horizontal ground reaction m c'' - F (N), for momentum checks.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from pydrake.systems.framework import (BasicVector, Context, ContinuousState,
                                       InputPort, LeafSystem, OutputPort)

from balance_mpc.models.errors import require
from balance_mpc.models.parameters import BodyParameters


class LipFlywheelPlant(LeafSystem):
    """The LIP + flywheel of (1) (see the module docstring for ports and units).

    Args:
        body: body parameters; defaults to BodyParameters().
        initial_state: default [c, c', theta, theta'] (m, m/s, rad, rad/s).
    """

    def __init__(self, body: Optional[BodyParameters] = None,
                 initial_state: Sequence[float] = (0.0, 0.0, 0.0, 0.0)):
        super().__init__()
        self.body = body or BodyParameters()
        x0 = np.asarray(initial_state, float)
        require(x0.shape == (4,) and bool(np.all(np.isfinite(x0))),
                "LipFlywheelPlant.initial_state", initial_state, "four finite numbers")
        self.DeclareContinuousState(BasicVector(x0))  # [c, c', theta, theta']
        self._cop_port = self.DeclareVectorInputPort("cop", 1)
        self._torque_port = self.DeclareVectorInputPort("trunk_torque", 1)
        self._push_port = self.DeclareVectorInputPort("push_force", 3)
        self._com_port = self.DeclareVectorOutputPort("com_state", 3, self._CalcCom)
        self._trunk_port = self.DeclareVectorOutputPort("trunk_state", 3, self._CalcTrunk)
        self._ground_port = self.DeclareVectorOutputPort("ground_force", 1,
                                                         self._CalcGround)

    def get_cop_input_port(self) -> InputPort:
        return self._cop_port

    def get_trunk_torque_input_port(self) -> InputPort:
        return self._torque_port

    def get_push_force_input_port(self) -> InputPort:
        return self._push_port

    def get_com_state_output_port(self) -> OutputPort:
        return self._com_port

    def get_trunk_state_output_port(self) -> OutputPort:
        return self._trunk_port

    def get_ground_force_output_port(self) -> OutputPort:
        return self._ground_port

    def SetState(self, context: Context, state: Sequence[float]) -> None:
        """Sets [c, c', theta, theta'] in the plant's context."""
        context.SetContinuousState(np.asarray(state, float))

    def _accelerations(self, context: Context):
        b = self.body
        x = context.get_continuous_state_vector().CopyToVector()
        z = self._cop_port.Eval(context)[0]
        tau = self._torque_port.Eval(context)[0]
        push = self._push_port.Eval(context)[0] if self._push_port.HasValue(context) else 0.0
        m, h, g = b.mass_kg, b.com_height_m, b.gravity_mps2
        contact = (m * g * (x[0] - z) - tau) / (m * h)
        return x, contact, contact + push / m, tau / b.trunk_inertia_kgm2, push

    def DoCalcTimeDerivatives(self, context: Context, derivatives: ContinuousState) -> None:
        x, _, cdd, thdd, _ = self._accelerations(context)
        derivatives.get_mutable_vector().SetFromVector([x[1], cdd, x[3], thdd])

    def _CalcCom(self, context: Context, output: BasicVector) -> None:
        x, contact, _, _, _ = self._accelerations(context)
        output.SetFromVector([x[0], x[1], contact])

    def _CalcTrunk(self, context: Context, output: BasicVector) -> None:
        x, _, _, thdd, _ = self._accelerations(context)
        output.SetFromVector([x[2], x[3], thdd])

    def _CalcGround(self, context: Context, output: BasicVector) -> None:
        _, _, cdd, _, push = self._accelerations(context)
        output.SetAtIndex(0, self.body.mass_kg * cdd - push)
