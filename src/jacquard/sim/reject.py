"""Kinematic rejection of a grasp before any dynamics: part of the label definition.

About 90% of random candidates put a finger inside the object at the grasp pose; simulating them is
both wasted time and chaotic (the contact solver ejects the finger somewhere). So the gripper is
placed, without dynamics, at the grasp pose with the jaws at the pre-grasp opening, and the grasp is

* ``rejected_collision`` if a finger or the palm penetrates an object hull or the plane by more than
  ``collision_tolerance``;
* ``rejected_empty`` if no hull enters the region the pads sweep when closing (a box of the pads'
  size between the inner faces) by at least ``min_overlap``;
* ``rejected_collision`` too if the open gripper touches something on its way in: for a simulated
  approach, at the pre-grasp pose where the trial starts (``approach_distance`` back along the
  approach; on the way the dynamics decide); for a kinematic approach, anywhere on the path, swept by
  conservative advancement (a rigid translation shorter than the gripper's clearance cannot make it
  penetrate, so each step goes as far as the clearance plus the tolerance allows: exact, and a few
  steps in free space).

Distances are MuJoCo's own convex distances (``mj_geomDistance``, native CCD) between the model's
geoms after ``mj_kinematics``, so the check sees exactly the shapes the dynamics collides. The check
works on a private copy of the model, because the sweep box is resized to each grasp's opening.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator

import mujoco
import numpy as np

from jacquard.config import TrialConfig
from jacquard.sim.gripper import GripperGeometry
from jacquard.sim.model import Layout
from jacquard.sim.script import Outcome, Plan
from jacquard.sim.settle import ObjectPose

MIN_SWEEP_STEP = 0.0005  # m: the sweep's shortest step, for a zero collision tolerance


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
        if self.config.kinematic_approach:
            return Outcome.REJECTED_COLLISION if self._path_collides() else None
        d.qpos[lay.palm_qpos + 2] = -self.config.approach_distance  # where the trial starts
        mujoco.mj_kinematics(m, d)
        return Outcome.REJECTED_COLLISION if self._collides() else None

    def _distances(self, distmax: float) -> Iterator[float]:
        """Signed distances (at most ``distmax``) from each finger and the palm to the plane and each
        hull, lazily, so that a penetration found early ends the check."""
        m, d, lay = self.model, self.data, self.layout
        for g in lay.gripper_geoms:
            for o in (lay.plane_geom, *lay.hull_geoms):
                yield mujoco.mj_geomDistance(m, d, g, o, distmax, None)

    def _collides(self) -> bool:
        """Does a finger or the palm penetrate the plane or a hull (beyond the tolerance)?"""
        tol = -self.config.collision_tolerance
        return any(x < tol for x in self._distances(0.0))

    def _path_collides(self) -> bool:
        """Does the open gripper touch anything from ``approach_distance`` back to the grasp pose (which
        the caller has checked)?"""
        m, d, lay = self.model, self.data, self.layout
        tol = self.config.collision_tolerance
        to_go = self.config.approach_distance
        while to_go > 0:
            d.qpos[lay.palm_qpos + 2] = -to_go
            mujoco.mj_kinematics(m, d)
            clearance = min(self._distances(to_go))
            if clearance < -tol:
                return True
            to_go -= max(clearance + tol, MIN_SWEEP_STEP)
        return False
