"""`GroundReaction`: the ground's force on a biped, read off the plant's point contacts."""

from __future__ import annotations

import math
from typing import Optional

from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, InputPort, LeafSystem, OutputPort

from balance_mpc.models.biped_names import BipedNames

# Entries of the ground reaction meter's output.
GR_FX, GR_FZ, GR_COP, GR_LEFT_N, GR_RIGHT_N, GR_OTHER = range(6)



class GroundReaction(LeafSystem):
    """The ground's force on the humanoid, read off the plant's point contacts.

    Input port:
        contact_results: the plant's ContactResults (AbstractValue); its point
            contacts are read.

    Output port:
        ground_reaction (6): [f_x, f_z (N) of all contacts on the humanoid, CoP x
            (m) = sum x_i f_z,i / sum f_z,i of the contacts on the feet (NaN when they
            carry less than 1 N), normal force on the left foot, on the right foot (N),
            number of contacts on bodies other than the feet]; index it with GR_FX,
            GR_FZ, GR_COP, GR_LEFT_N, GR_RIGHT_N, GR_OTHER.

    Args:
        plant: the finalized plant holding the biped.
        names: the names of its trunk and feet; None means BipedNames(), the
            humanoid's.
    """

    def __init__(self, plant: MultibodyPlant, names: Optional[BipedNames] = None):
        super().__init__()
        names = BipedNames() if names is None else names
        instance = plant.GetBodyByName(names.trunk).model_instance()
        self._humanoid = {int(i) for i in plant.GetBodyIndices(instance)}
        self._feet = [int(plant.GetBodyByName(n, instance).index())
                      for n in names.feet]
        self._others = self._humanoid - set(self._feet)  # its bodies but the feet
        self._contact_port = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._output_port = self.DeclareVectorOutputPort("ground_reaction", 6, self._Calc)

    def get_contact_results_input_port(self) -> InputPort:
        """The `contact_results` input port (ContactResults)."""
        return self._contact_port

    def get_ground_reaction_output_port(self) -> OutputPort:
        """The `ground_reaction` output port (6, see the class docstring)."""
        return self._output_port

    def TouchesOtherBodies(self, results: ContactResults) -> bool:
        """Whether a contact of `results` is on a body of the humanoid other than the
        feet (the output's GR_OTHER > 0), read without the forces: the fall monitor
        asks this every plant step, the loggers want the whole output only every
        log period."""
        # _HumanoidBody's choice of body, inlined (this runs at every plant step).
        humanoid, others = self._humanoid, self._others
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            b = int(info.bodyB_index())
            if (b if b in humanoid else int(info.bodyA_index())) in others:
                return True
        return False

    def _HumanoidBody(self, info):
        """(the humanoid's body in the contact `info`, the sign that turns
        contact_force() into the force on it), or (None, 0) when the contact is not
        the humanoid's: contact_force() acts on body B, body A gets its opposite."""
        b = int(info.bodyB_index())
        if b in self._humanoid:
            return b, 1.0
        a = int(info.bodyA_index())
        return (a, -1.0) if a in self._humanoid else (None, 0.0)

    def _Calc(self, context: Context, output: BasicVector) -> None:
        # Plain floats (the same sums as with numpy vectors, without their overhead).
        results: ContactResults = self._contact_port.Eval(context)
        feet = self._feet
        fx = fz = moment = fz_feet = 0.0
        normals = [0.0, 0.0]
        others = 0
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            body, sign = self._HumanoidBody(info)
            if body is None:
                continue
            f_i = info.contact_force()
            fx_i, fz_i = sign * float(f_i[0]), sign * float(f_i[2])
            fx += fx_i
            fz += fz_i
            if body in feet:
                normals[feet.index(body)] += fz_i
                moment += float(info.contact_point()[0]) * fz_i
                fz_feet += fz_i
            else:
                others += 1
        cop = moment / fz_feet if fz_feet > 1.0 else math.nan
        output.SetFromVector([fx, fz, cop, normals[0], normals[1], float(others)])
