"""`RecoveryOverlay`: the CoM, the CoP and the push drawn in Meshcat beside a biped."""

from __future__ import annotations

import math
from typing import List, Optional

import numpy as np
from pydrake.geometry import Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context, EventStatus, InputPort, LeafSystem

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.systems.push_source import PushSource
from balance_mpc.systems.whole_body.ground_reaction import GR_COP


class RecoveryOverlay(LeafSystem):
    """Draws the CoM, the CoP (a vertical marker standing on the ground beside the
    feet) and the push (an arrow ending at its application point, while it acts; the
    first acting one of `pushes`, applied at the trunk points `p_TQs`), every
    `period_s`, under the Meshcat path "overlay/".

    Input ports:
        state: the plant's [q; v].
        ground_reaction (6): GroundReaction's output (its CoP x is drawn).

    Args:
        meshcat: the Meshcat to draw in.
        plant: the finalized plant holding the biped.
        pushes: the push sources whose forces are drawn.
        p_TQs: each push's application point in the trunk frame (m).
        period_s: the drawing period (s).
        names: the name of the trunk; None means BipedNames(), the humanoid's.
    """

    def __init__(self, meshcat, plant: MultibodyPlant, pushes: List[PushSource],
                 p_TQs: List[np.ndarray], period_s: float,
                 names: Optional[BipedNames] = None):
        super().__init__()
        names = BipedNames() if names is None else names
        self._meshcat = meshcat
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._instance = plant.GetBodyByName(names.trunk).model_instance()
        self._trunk = plant.GetBodyByName(names.trunk)
        self._pushes = list(pushes)
        self._p_TQs = [np.asarray(p, float) for p in p_TQs]
        self._state_port = self.DeclareVectorInputPort("state",
                                                       plant.num_multibody_states())
        self._ground_port = self.DeclareVectorInputPort("ground_reaction", 6)
        self.DeclarePeriodicPublishEvent(period_s, 0.0, self._Draw)
        meshcat.SetObject("overlay/com", Sphere(0.03), Rgba(0.1, 0.1, 0.1, 1.0))
        meshcat.SetObject("overlay/cop", Cylinder(0.008, 0.12), Rgba(0.1, 0.3, 0.9, 1.0))
        meshcat.SetObject("overlay/push", Cylinder(0.015, 0.3), Rgba(0.9, 0.1, 0.1, 1.0))
        meshcat.SetProperty("overlay/push", "visible", False)

    def get_state_input_port(self) -> InputPort:
        """The `state` input port: the plant's [q; v]."""
        return self._state_port

    def get_ground_reaction_input_port(self) -> InputPort:
        """The `ground_reaction` input port (GroundReaction's output)."""
        return self._ground_port

    def _Draw(self, context: Context) -> EventStatus:
        m, plant, pc = self._meshcat, self._plant, self._plant_context
        plant.SetPositionsAndVelocities(pc, self._state_port.Eval(context))
        c = plant.CalcCenterOfMassPositionInWorld(pc, [self._instance])
        # Drawn in front of the humanoid's plane (y = 0.15) so that the body hides none.
        m.SetTransform("overlay/com", RigidTransform([c[0], 0.15, c[2]]))
        cop = self._ground_port.Eval(context)[GR_COP]
        if math.isfinite(cop):
            m.SetTransform("overlay/cop", RigidTransform([cop, 0.15, 0.06]))
        t = context.get_time()
        acting = [(f, p_TQ) for f, p_TQ in ((s.force_W(t), p_TQ) for s, p_TQ in
                                             zip(self._pushes, self._p_TQs))
                  if np.linalg.norm(f) > 0]
        active = bool(acting)
        m.SetProperty("overlay/push", "visible", active)
        if active:
            f, p_TQ = acting[0]
            p_WQ = self._trunk.EvalPoseInWorld(pc) @ p_TQ
            d = f / np.linalg.norm(f)
            # Cylinder's axis (z) along the push, its far end at the application point.
            R = RotationMatrix.MakeFromOneVector(d, 2)
            m.SetTransform("overlay/push", RigidTransform(R, p_WQ - 0.15 * d))
        return EventStatus.Succeeded()
