"""Kinematic rejection of a grasp before any dynamics: part of the label definition.

About 90% of random candidates put a finger inside the object at the grasp pose; simulating them is
both wasted time and chaotic (the contact solver ejects the finger somewhere). So the gripper is
placed, without dynamics, with the jaws at the pre-grasp opening. Two trial definitions
(``TrialConfig.guarded_approach``, docs/trial.md):

**Guarded approach** (definition 2, the default), as a real arm moves in with a force threshold: the
open gripper starts ``approach_distance`` back along the approach and comes in until a finger or the
palm meets the object or the plane (``_guarded_stop``), or reaches the grasp pose; the trial runs
from where it stopped. The grasp is

* ``rejected_collision`` only if the gripper would start inside something (beyond
  ``collision_tolerance``);
* ``rejected_empty`` if, where it stopped, no hull enters the region the pads sweep when closing (a
  box of the pads' size between the inner faces) by at least ``min_overlap``: a finger that lands on
  a ledge closes on what is between the pads there, or on nothing.

**Reject on touch** (definition 1, the records written before): the gripper is placed at the grasp
pose and the grasp is

* ``rejected_collision`` if a finger or the palm penetrates an object hull or the plane by more than
  ``collision_tolerance``;
* ``rejected_empty`` as above, at the grasp pose;
* ``rejected_collision`` too if the open gripper touches something on its way in: for a simulated
  approach, at the pre-grasp pose where the trial starts (``approach_distance`` back along the
  approach; on the way the dynamics decide); for a kinematic approach, anywhere on the path, swept by
  conservative advancement (a rigid translation shorter than the gripper's clearance cannot make it
  penetrate, so each step goes as far as the clearance plus the tolerance allows: exact, and a few
  steps in free space).

Distances are MuJoCo's own convex distances (``mj_geomDistance``, native CCD) between the model's
geoms after ``mj_kinematics``, so the check sees exactly the shapes the dynamics collides. The check
works on a private copy of the model, because the sweep box is resized to each grasp's opening.
A pair whose bounding spheres are farther apart than the distance asked for is not handed to
MuJoCo (:meth:`Precheck._near`): its distance is beyond that bound, which is what MuJoCo would
answer, so the result is the same while a pile of scanned objects (hundreds of hulls) costs a few
calls per placement instead of hundreds.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Sequence

import mujoco
import numpy as np

from jacquard.config.sim import TrialConfig
from jacquard.sim.gripper import GripperGeometry
from jacquard.sim.model import Layout
from jacquard.sim.script import Outcome, Plan
from jacquard.sim.settle import ScenePoses, poses_qpos

MIN_SWEEP_STEP = 0.0005  # m: the sweep's shortest step, for a zero collision tolerance
GUARD_PROBE = 0.0005  # m: the guarded approach's step once it touches something (its stop resolution)
FACE_AHEAD = 0.9  # a probe step that deepens the contact by this share of itself meets a face head-on
SPHERE_SLACK = 1e-6  # m: pairs are left out only when their bounding spheres are this much beyond the bound
FEW_HULLS = 16  # up to this many hulls every pair goes to MuJoCo (the sphere test would cost more)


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
        self.hulls = np.asarray(layout.hull_geoms, dtype=int)

    def __call__(self, scene: ScenePoses, plan: Plan) -> Outcome | None:
        """The rejection outcome for this grasp, or None when it may be simulated."""
        return self.admit(scene, plan)[0]

    def admit(self, scene: ScenePoses, plan: Plan) -> tuple[Outcome | None, Plan]:
        """The rejection outcome (or None) and the plan the trial runs: for a guarded approach, the
        gripper placed where it stopped on its way in."""
        m, d, lay = self.model, self.data, self.layout
        objects = poses_qpos(scene)
        d.qpos[: len(objects)] = objects
        d.mocap_pos[lay.mocap] = plan.mocap_pos
        d.mocap_quat[lay.mocap] = plan.mocap_quat
        d.qpos[lay.palm_qpos : lay.palm_qpos + 3] = 0.0
        d.qpos[lay.finger_qpos : lay.finger_qpos + 2] = plan.half_opening
        half = self.geometry.between_half(plan.half_opening)
        m.geom_size[lay.between_geom] = half
        m.geom_rbound[lay.between_geom] = float(np.linalg.norm(half))
        if self.config.guarded_approach:
            short = self._guarded_stop()
            if short is None:
                return Outcome.REJECTED_COLLISION, plan
            plan = plan.stopped_short(short)
            d.mocap_pos[lay.mocap] = plan.mocap_pos
            d.qpos[lay.palm_qpos + 2] = 0.0
            mujoco.mj_kinematics(m, d)
            return (None if self._holds_something() else Outcome.REJECTED_EMPTY), plan
        mujoco.mj_kinematics(m, d)
        if self._collides():
            return Outcome.REJECTED_COLLISION, plan
        if not self._holds_something():
            return Outcome.REJECTED_EMPTY, plan
        if self.config.kinematic_approach:
            return (Outcome.REJECTED_COLLISION if self._path_collides() else None), plan
        d.qpos[lay.palm_qpos + 2] = -self.config.approach_distance  # where the trial starts
        mujoco.mj_kinematics(m, d)
        return (Outcome.REJECTED_COLLISION if self._collides() else None), plan

    def explain(self, scene: ScenePoses, plan: Plan) -> dict[str, object]:
        """Why this grasp is rejected, for diagnostics (``benchmarks/bench_label_robustness.py``):
        ``outcome``, the ``stage`` (``start``, ``approach`` or ``grasp pose``), the deepest pair there
        (``gripper``: finger or palm; ``other``: object or plane) and its ``penetration`` (m)."""
        outcome, admitted = self.admit(scene, plan)
        if outcome is None:
            return {"outcome": None}
        self.data.mocap_pos[self.layout.mocap] = admitted.mocap_pos
        if outcome is Outcome.REJECTED_EMPTY:
            stage, offset = "grasp pose", 0.0
        elif self.config.guarded_approach or self.config.approach_time > 0:
            stage, offset = ("grasp pose", 0.0) if self._at(0.0) else ("start", self.config.approach_distance)
        else:
            offsets = np.arange(0.0, self.config.approach_distance + 1e-9, 0.001)
            offset = next(float(o) for o in offsets if self._at(float(o)) or o == offsets[-1])
            stage = "grasp pose" if offset == 0.0 else "approach"
        self._at(offset)
        gripper, other, distance = self._deepest_pair()
        return {"outcome": outcome.value, "stage": stage, "gripper": gripper, "other": other,
                "penetration": max(0.0, -distance)}

    def _at(self, offset: float) -> bool:
        """Place the open gripper ``offset`` back along its approach; does it penetrate there?"""
        self.data.qpos[self.layout.palm_qpos + 2] = -offset
        mujoco.mj_kinematics(self.model, self.data)
        return self._collides()

    def _deepest_pair(self) -> tuple[str, str, float]:
        m, d, lay = self.model, self.data, self.layout
        pairs = [(mujoco.mj_geomDistance(m, d, g, o, 0.01, None), g, o)
                 for g in lay.gripper_geoms for o in (lay.plane_geom, *lay.hull_geoms)]
        distance, g, o = min(pairs)
        gripper = "palm" if g == lay.gripper_geoms[2] else "finger"
        return gripper, "plane" if o == lay.plane_geom else "object", float(distance)

    def _holds_something(self) -> bool:
        """Does a hull enter the region the pads sweep when closing by at least ``min_overlap``?"""
        m, d, lay = self.model, self.data, self.layout
        need = -self.config.min_overlap
        return any(mujoco.mj_geomDistance(m, d, lay.between_geom, h, 0.0, None) < need
                   for h in self._near(lay.between_geom, 0.0))

    def _penetration(self) -> float:
        """The deepest penetration of a finger or the palm into the plane or a hull (0 when free), m."""
        return max(0.0, -min(self._distances(0.0)))

    def _guarded_stop(self) -> float | None:
        """How far short of the planned grasp pose the open gripper stops, coming in along the
        approach from ``approach_distance`` back; None when it starts inside something.

        It stops where going on would push into the object or the plane: a probe step
        (``GUARD_PROBE``) that deepens the contact by nearly the whole probe (``FACE_AHEAD``: a face
        ahead), or past ``collision_tolerance`` (a wall grazed ever deeper). A finger sliding past a
        wall it touches, deepening nothing, goes on, as it would on a real gripper. In free space it
        moves by conservative advancement (steps as long as the clearance): it never jumps a surface.
        """
        m, d, lay = self.model, self.data, self.layout
        tol = self.config.collision_tolerance
        to_go = self.config.approach_distance

        def place(offset: float) -> None:
            d.qpos[lay.palm_qpos + 2] = -offset
            mujoco.mj_kinematics(m, d)

        place(to_go)
        now = self._penetration()
        if now > tol:
            return None
        while to_go > 0:
            clearance = min(self._distances(to_go))
            if clearance >= GUARD_PROBE:
                to_go, now = max(0.0, to_go - clearance), 0.0
                place(to_go)
                continue
            nxt = max(0.0, to_go - GUARD_PROBE)
            place(nxt)
            deeper = self._penetration()
            if deeper > tol or deeper - now > FACE_AHEAD * GUARD_PROBE:
                return to_go
            to_go, now = nxt, deeper
        return 0.0

    def _distances(self, distmax: float) -> Iterator[float]:
        """Signed distances (at most ``distmax``) from each finger and the palm to the plane and each
        hull, lazily, so that a penetration found early ends the check."""
        m, d, lay = self.model, self.data, self.layout
        for g in lay.gripper_geoms:
            yield mujoco.mj_geomDistance(m, d, g, lay.plane_geom, distmax, None)
            near = self._near(g, distmax)
            for o in near:
                yield mujoco.mj_geomDistance(m, d, g, o, distmax, None)
            if len(near) < len(self.hulls):
                yield distmax  # what MuJoCo answers for the pairs left out

    def _near(self, geom: int, distmax: float) -> Sequence[int]:
        """The hulls whose bounding spheres come within ``distmax`` of ``geom``'s (after
        ``mj_kinematics``): the only ones that can be nearer than ``distmax``."""
        if len(self.hulls) <= FEW_HULLS:
            return self.layout.hull_geoms
        m, d = self.model, self.data
        gaps = (np.linalg.norm(d.geom_xpos[self.hulls] - d.geom_xpos[geom], axis=1)
                - m.geom_rbound[self.hulls] - m.geom_rbound[geom])
        return self.hulls[gaps <= distmax + SPHERE_SLACK].tolist()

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
