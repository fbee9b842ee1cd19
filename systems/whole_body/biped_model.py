"""`ControlledBiped`: what the whole-body controller reads off the plant once, at
construction: the frames, the soles' points, the actuators and their joints, the
joints' limits, the mass and the nominal posture's CoM height.

Frames: W, x forward, z up. SI units.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from numpy.typing import ArrayLike
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import require
from balance_mpc.models.humanoid import StandingPosition


class ControlledBiped:
    """A biped of a finalized plant as the whole-body controller sees it.

    Attributes (read-only by convention):
        plant, context: the plant and a context of its own (the nominal model).
        names, instance: the names the parts were found by, the model instance.
        nq, nv, nu: the plant's numbers of positions, velocities and actuators.
        q_nominal: the nominal positions q; h_target: their CoM height (m).
        W, trunk, ankles: the world frame, the trunk's body frame, the ankle joints'
            child frames (left, right).
        soles: per side (left, right), (foot body frame, 3 x 2 positions of its heel
            and toe in it (m)).
        trunk_drop_m: m_T |p_TTcm| / m (m); mg: the biped's weight (N).
        actuated, unactuated: the velocity indices with and without an actuator.
        Ba: the actuated rows of the actuation matrix (tau_actuated = Ba u).
        effort: the actuators' effort limits (N m; 1e4 for an infinite one).
        joint_q, joint_names: each actuated joint's position index and name.
        leg_joints: per leg, a mask of the actuated joints that move it.
        q_lower, q_upper: the actuated joints' position limits (rad).

    Args:
        plant: the finalized plant holding the biped.
        names: the biped's names; None means BipedNames(), the humanoid's.
        model_instance: the biped's model instance; None means the one whose body is
            named `names.trunk`.
        nominal_positions: the plant's q of the nominal posture; None means
            StandingPosition(plant).

    Raises:
        ParameterError: a name of `names` that is not in the plant (the error names the
            field), a heel and toe on different bodies, nominal positions of the wrong
            size, or actuators that do not each drive one 1-dof joint.
    """

    def __init__(self, plant: MultibodyPlant, *, names: Optional[BipedNames] = None,
                 model_instance: Optional[ModelInstanceIndex] = None,
                 nominal_positions: Optional[ArrayLike] = None):
        names = BipedNames() if names is None else names
        require(isinstance(names, BipedNames), "names", names, "a BipedNames or None")
        model_instance = names.FindModelInstance(plant, model_instance)
        self.names = names
        self.plant = plant
        self.instance = model_instance
        self.context = plant.CreateDefaultContext()
        nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
        self.nq, self.nv, self.nu = nq, nv, nu
        q0 = StandingPosition(plant) if nominal_positions is None \
            else np.asarray(nominal_positions, float)
        require(q0.shape == (nq,) and bool(np.all(np.isfinite(q0))), "nominal_positions",
                nominal_positions, f"{nq} finite numbers (the plant's q)")
        self.q_nominal = q0.copy()
        plant.SetPositions(self.context, q0)
        self.h_target = float(plant.CalcCenterOfMassPositionInWorld(
            self.context, [model_instance])[2])

        self.W = plant.world_frame()
        self.trunk = plant.GetBodyByName(names.trunk, model_instance).body_frame()
        self.ankles = [plant.GetJointByName(n, model_instance).frame_on_child()
                        for n in names.ankles]
        # Heel then toe of each sole (left, then right): each sole's two points as
        # positions in its foot's body frame, so that one query gives both.
        self.soles = []
        for side in range(2):
            heel, toe = (plant.GetFrameByName(n, model_instance)
                         for n in (names.heels[side], names.toes[side]))
            require(heel.body().index() == toe.body().index(), "names", names,
                    f"a heel and a toe on one body (side {side}: {heel.name()} is on "
                    f"{heel.body().name()}, {toe.name()} on {toe.body().name()})")
            self.soles.append((heel.body().body_frame(), np.column_stack(
                [f.GetFixedPoseInBodyFrame().translation() for f in (heel, toe)])))
        mass = plant.CalcTotalMass(self.context, [model_instance])
        trunk_body = plant.GetBodyByName(names.trunk, model_instance)
        # m_T |p_TTcm| / m: how far the whole-body CoM drops per unit of 1 - cos(theta)
        # when the trunk bends about its frame's origin (the hips) (m).
        self.trunk_drop_m = float(trunk_body.default_mass() * np.linalg.norm(
            trunk_body.CalcCenterOfMassInBodyFrame(self.context)) / mass)
        self.mg = mass * float(-plant.gravity_field().gravity_vector()[2])

        B = plant.MakeActuationMatrix()
        self.actuated = np.nonzero(np.abs(B).sum(axis=1) > 0)[0]
        self.unactuated = np.nonzero(np.abs(B).sum(axis=1) == 0)[0]
        require(len(self.actuated) == nu
                and np.allclose(np.abs(B[self.actuated]).sum(axis=0), 1.0)
                and np.allclose(B[self.actuated].T @ B[self.actuated], np.eye(nu)),
                "plant", plant, "a plant whose actuators each drive one joint, one-to-one")
        self.Ba = B[self.actuated]          # tau_actuated = Ba u, u = Ba^T tau
        effort = np.array([plant.get_joint_actuator(i).effort_limit()
                           for i in plant.GetJointActuatorIndices()])
        self.effort = np.where(np.isfinite(effort), effort, 1e4)
        # The joints are the actuated rows: their position indices for the limits.
        joint_of_v = {}
        for i in plant.GetJointIndices(model_instance):
            joint = plant.get_joint(i)
            if joint.num_velocities() == 1 and joint.num_positions() == 1:
                joint_of_v[joint.velocity_start()] = joint
        require(all(int(v) in joint_of_v for v in self.actuated), "plant", plant,
                "a plant whose actuated velocities are those of 1-dof joints")
        joints = [joint_of_v[int(v)] for v in self.actuated]
        self.joint_q = np.array([j.position_start() for j in joints], int)
        self.joint_names = [j.name() for j in joints]
        # Per leg (left, right), which actuated joints move it: its hip, knee and
        # ankle (the support joints that braking watches).
        self.leg_joints = [np.array([j.name() in names.leg_joints[side] for j in joints])
                            for side in range(2)]
        self.q_lower = plant.GetPositionLowerLimits()[self.joint_q]
        self.q_upper = plant.GetPositionUpperLimits()[self.joint_q]
