"""Kinematic rejection of a grasp before any dynamics: part of the label definition.

About 90% of random candidates put a finger inside the object at the grasp pose; simulating them is
both wasted time and chaotic (the contact solver ejects the finger somewhere). So the gripper is
placed, without dynamics, at the grasp pose with the jaws at the pre-grasp opening, and the grasp is

* ``rejected_collision`` if a finger or the palm penetrates an object hull or the plane by more than
  ``collision_tolerance``;
* ``rejected_empty`` if no hull enters the region the pads sweep when closing (a box of the pads'
  size between the inner faces) by at least ``min_overlap``;
* ``rejected_collision`` too if the open gripper already penetrates something at the pre-grasp pose
  where the trial starts (``approach_distance`` back along the approach).

Distances are MuJoCo's own convex distances (``mj_geomDistance``, native CCD) between the model's
geoms after ``mj_kinematics``, so the check sees exactly the shapes the dynamics collides. The check
works on a private copy of the model, because the sweep box is resized to each grasp's opening.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from jacquard.config import TrialConfig
from jacquard.sim.gripper import GripperGeometry
from jacquard.sim.model import Layout
from jacquard.sim.script import Outcome, Plan
from jacquard.sim.settle import ObjectPose


class Precheck:
    """Rejects grasp poses kinematically; one per simulation model."""

    def __init__(
        self, model: mujoco.MjModel, layout: Layout, geometry: GripperGeometry, config: TrialConfig
    ) -> None:
        self.model = copy.deepcopy(model)
        self.data = mujoco.MjData(self.model)
        self.layout = layout
        self.geometry = geometry
        self.config = config

    def __call__(self, scene: ObjectPose, plan: Plan) -> Outcome | None:
        """The rejection outcome for this grasp, or None when it may be simulated."""
        m, d, lay = self.model, self.data, self.layout
        d.qpos[:7] = scene.qpos
        d.mocap_pos[lay.mocap] = plan.mocap_pos
        d.mocap_quat[lay.mocap] = plan.mocap_quat
        d.qpos[lay.palm_qpos : lay.palm_qpos + 3] = 0.0
        d.qpos[lay.finger_qpos : lay.finger_qpos + 2] = plan.half_opening
        half = self.geometry.between_half(plan.half_opening)
        m.geom_size[lay.between_geom] = half
        m.geom_rbound[lay.between_geom] = float(np.linalg.norm(half))
        mujoco.mj_kinematics(m, d)
        if self._collides():
            return Outcome.REJECTED_COLLISION
        need = -self.config.min_overlap
        if not any(
            mujoco.mj_geomDistance(m, d, lay.between_geom, h, 0.0, None) < need for h in lay.hull_geoms
        ):
            return Outcome.REJECTED_EMPTY
        d.qpos[lay.palm_qpos + 2] = -self.config.approach_distance  # where the trial starts
        mujoco.mj_kinematics(m, d)
        return Outcome.REJECTED_COLLISION if self._collides() else None

    def _collides(self) -> bool:
        """Does a finger or the palm penetrate the plane or a hull (beyond the tolerance)?"""
        m, d, lay = self.model, self.data, self.layout
        tol = -self.config.collision_tolerance
        others = (lay.plane_geom, *lay.hull_geoms)
        return any(
            mujoco.mj_geomDistance(m, d, g, o, 0.0, None) < tol for g in lay.gripper_geoms for o in others
        )
