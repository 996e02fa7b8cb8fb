"""The grasp trial script: controls as a function of time, and the rules that judge the outcome.

The trial, after the kinematic pre-check (``sim.reject``) has accepted the grasp pose:

1. **approach**: the open gripper (pads ``opening + opening_margin`` apart, capped at
   ``max_opening``) comes ``approach_distance`` along the approach axis until the fingertips are
   ``grasp_depth`` past the surface point (less if the fingertips would come closer than
   ``plane_clearance`` to the plane). Simulated, it moves in over ``approach_time``; kinematic
   (``approach_time = 0``, the default), it starts at the grasp pose, at rest, once the pre-check
   has swept the open gripper along the whole path without touching anything (``sim.reject``). In
   free space the two agree: the simulated approach costs a fifth of a trial's steps and, once the
   path is known to be free, changes nothing but the gripper's sag under its servos;
2. **close** (``close_time``): both finger targets ramp over ``close_ramp · close_time`` from open to
   ``close_overshoot`` past closed; the force-limited servos then squeeze at ``grip_force`` each;
3. **lift** ``lift_height`` straight up (world z), 4. **move** ``move_distance`` along the world-xy
   ``move_direction``, 5. **hold** still (``hold_time``), 6. **release**: the jaws open fully (the
   pre-grasp opening could keep an object wedged diagonally), the object falls for ``release_time``.

Motions follow a smoothstep profile (zero velocity at both ends) so that the object is not jerked.
The script is open loop in time, so the controls of a batch are computed ahead of time; only the
early stop reads the state, at checkpoints every ``check_every`` steps from the start of the lift.

Outcome, decided on the object's centre of mass, always relative to its settled pose. In a scene of
several objects, the object judged is the one that rose most with the gripper at each checkpoint
(the *carried* one); the others may be pushed or moved:

* ``not_lifted`` / ``dropped``: during lift, move or hold the object's rise lagged the palm's by more
  than ``drop_lag`` (early stop), or at the end of hold it had risen less than ``min_lift``;
  ``dropped`` if it had been lifted ``min_lift`` at some checkpoint, else ``not_lifted``;
* ``double_pick``: at the end of hold more than one object had risen ``min_lift`` (a scene of
  several objects: the grasp took two at once);
* ``slipped``: lifted, but at the end of hold its horizontal displacement differs from the move vector
  by more than ``carry_tolerance`` (it swung or slid in the fingers);
* ``not_released``: within ``release_time`` of the jaws opening it never fell ``release_fall``;
* ``missed_target``: when it had fallen ``release_fall`` (it left the fingers) it was farther than
  ``target_radius`` (xy) from the target, the settled position plus the move vector;
* ``success``: lifted, carried and dropped at the target. The trial ends as soon as the object has
  fallen ``release_fall``: where it bounces and rolls after landing is chaotic and not part of the
  label.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from enum import StrEnum

import mujoco
import numpy as np

from jacquard.config.sim import TrialConfig
from jacquard.grasp import GraspPose
from jacquard.sim.gripper import GripperGeometry
from jacquard.sim.model import Layout
from jacquard.sim.settle import ScenePoses, as_poses, poses_qpos


class Outcome(StrEnum):
    """Why a trial ended the way it did (``success`` is the only success)."""

    SUCCESS = "success"
    REJECTED_COLLISION = "rejected_collision"
    REJECTED_EMPTY = "rejected_empty"
    NOT_LIFTED = "not_lifted"
    DROPPED = "dropped"
    SLIPPED = "slipped"
    NOT_RELEASED = "not_released"
    MISSED_TARGET = "missed_target"
    DOUBLE_PICK = "double_pick"

    @property
    def rejected(self) -> bool:
        return self in (Outcome.REJECTED_COLLISION, Outcome.REJECTED_EMPTY)


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class Schedule:
    """Phase boundaries in steps, and the scalar motion profiles shared by every trial.

    Profiles are indexed by step ``k`` (the control applied during step ``k``, at time ``k·dt``):
    ``approach`` 1 → 0 (fraction of the approach distance still to go), ``lift`` and ``move`` 0 → 1,
    ``close`` 0 → 1 (finger target from open to past closed), ``release`` 0 → 1 at the release.
    """

    bounds: tuple[int, ...]  # cumulative ends of approach, close, lift, move, hold, release
    approach: np.ndarray
    close: np.ndarray
    lift: np.ndarray
    move: np.ndarray
    release: np.ndarray

    @classmethod
    def of(cls, config: TrialConfig, dt: float) -> Schedule:
        times = [
            config.approach_time,
            config.close_time,
            config.lift_time,
            config.move_time,
            config.hold_time,
            config.release_time,
        ]
        steps = [round(t / dt) for t in times]
        steps[0] = 0 if config.kinematic_approach else max(1, steps[0])
        bounds = tuple(int(b) for b in np.cumsum(steps))
        k = np.arange(bounds[-1], dtype=float)

        def ramp(start: int, length: float) -> np.ndarray:
            return (k - start) / max(length, 1.0)

        a, c, lf, mv, hold, _ = bounds
        close_steps = (c - a) * config.close_ramp
        return cls(
            bounds=bounds,
            approach=1.0 - smoothstep(ramp(0, a)) if a else np.zeros_like(k),
            close=np.clip(ramp(a, close_steps), 0.0, 1.0),
            lift=smoothstep(ramp(c, lf - c)),
            move=smoothstep(ramp(lf, mv - lf)),
            release=(k >= hold).astype(float),
        )

    @property
    def lift_start(self) -> int:
        return self.bounds[1]

    @property
    def hold_end(self) -> int:
        return self.bounds[4]

    @property
    def total(self) -> int:
        return self.bounds[5]

    def checkpoints(self, every: int) -> list[int]:
        """Steps after which the state is inspected: from the lift start every ``every`` steps, the
        hold end, then every ``every`` steps of the release and its end."""
        pts = set(range(self.lift_start, self.hold_end, every)) | set(range(self.hold_end, self.total, every))
        return sorted(pts | {self.total})


@dataclass(frozen=True)
class Plan:
    """Everything one trial needs, fixed before it starts."""

    mocap_pos: np.ndarray  # TCP at the grasp (world)
    mocap_quat: np.ndarray  # gripper orientation (wxyz)
    rotation: np.ndarray  # gripper frame in world (columns x, y, z)
    half_opening: float  # pre-grasp half opening, m
    depth: float  # fingertip travel past the surface point, m

    def stopped_short(self, distance: float) -> Plan:
        """The same grasp with the gripper ``distance`` back along its approach (where a guarded
        approach stopped)."""
        if distance == 0.0:
            return self
        return replace(self, mocap_pos=self.mocap_pos - distance * self.rotation[:, 2],
                       depth=self.depth - distance)


class TrialScript:
    """Plans trials and judges them, for one gripper geometry and trial config."""

    def __init__(self, geometry: GripperGeometry, config: TrialConfig, dt: float,
                 com: np.ndarray | Sequence[np.ndarray]) -> None:
        """``com``: the object's centre of mass in its own frame, or one per object of the scene."""
        self.geometry = geometry
        self.config = config
        self.schedule = Schedule.of(config, dt)
        self.coms = np.atleast_2d(np.asarray(com, dtype=float))
        self.com = self.coms[0]
        c = config
        self.move_vector = np.array([c.move_direction[0], c.move_direction[1], 0.0]) * c.move_distance

    # --- planning --------------------------------------------------------------------------------
    def plan(self, grasp: GraspPose) -> Plan:
        rot = grasp.rotation
        half = self.geometry.pregrasp_half_opening(grasp.opening)
        depth = self.config.grasp_depth
        az = float(grasp.approach[2])
        if az < 0:  # approaching downwards: stop the fingertips plane_clearance above the plane
            low = self.geometry.lowest_z(grasp.center, rot, half)
            depth = float(np.clip((low - self.config.plane_clearance) / -az, 0.0, depth))
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        return Plan(grasp.center + depth * grasp.approach, quat, rot, half, depth)

    def controls(self, plans: list[Plan], start: int, stop: int) -> np.ndarray:
        """Control vectors (ctrl[5], mocap_pos[3], mocap_quat[4]) for steps ``start..stop-1``.

        Shape (len(plans), stop - start, 12). The palm target in the gripper frame is
        ``-approach·ẑ + lift·Rᵀẑ + move·Rᵀm``; the finger target is ``open + (closed - open)·close``
        until the release, then the maximum opening.
        """
        s, c = self.schedule, self.config
        n, steps = len(plans), stop - start
        rt = np.stack([p.rotation.T for p in plans])  # world → gripper frame
        up = rt[:, :, 2] * c.lift_height  # (n, 3)
        mv = rt @ self.move_vector  # (n, 3)
        out = np.empty((n, steps, 12))
        sl = slice(start, stop)
        out[:, :, 0:3] = s.lift[sl, None] * up[:, None, :] + s.move[sl, None] * mv[:, None, :]
        out[:, :, 2] -= s.approach[sl] * c.approach_distance
        half = np.array([p.half_opening for p in plans])[:, None]
        closed = -self.geometry.config.close_overshoot
        release = s.release[sl][None, :]
        grip = (half + (closed - half) * s.close[sl][None, :]) * (1.0 - release)
        grip += self.geometry.max_half_opening * release
        out[:, :, 3] = grip
        out[:, :, 4] = grip
        out[:, :, 5:8] = np.stack([p.mocap_pos for p in plans])[:, None, :]
        out[:, :, 8:12] = np.stack([p.mocap_quat for p in plans])[:, None, :]
        return out

    def initial_qpos(self, scene: ScenePoses, plan: Plan, layout: Layout, nq: int) -> np.ndarray:
        """Objects at their settled poses, palm at the pre-grasp offset (at the grasp pose for a
        kinematic approach), fingers open."""
        q = np.zeros(nq)
        objects = poses_qpos(scene)
        q[: len(objects)] = objects
        if not self.config.kinematic_approach:
            q[layout.palm_qpos + 2] = -self.config.approach_distance
        q[layout.finger_qpos : layout.finger_qpos + 2] = plan.half_opening
        return q

    # --- judging ---------------------------------------------------------------------------------
    def monitor(self, scene: ScenePoses, plan: Plan, layout: Layout) -> Monitor:
        return Monitor(self, scene, plan, layout.palm_qpos)

    def com_world(self, qpos: np.ndarray, index: int = 0) -> np.ndarray:
        """Object ``index``'s centre of mass in the world, from the model's ``qpos``."""
        q = qpos[7 * index : 7 * index + 7]
        r = np.empty(9)
        mujoco.mju_quat2Mat(r, q[3:7])
        return q[:3] + r.reshape(3, 3) @ self.coms[index]


class Monitor:
    """Follows one trial through its checkpoints; ``observe`` returns the outcome once decided.

    ``carried`` is the index of the object judged: the one that rose most at the last checkpoint
    up to the end of hold (always 0 in a one-object scene).
    """

    def __init__(self, script: TrialScript, scene: ScenePoses, plan: Plan, palm_qpos: int) -> None:
        self.script = script
        self.plan = plan
        self.palm_qpos = palm_qpos
        qpos = poses_qpos(scene)
        self.settled = [script.com_world(qpos, i) for i in range(len(as_poses(scene)))]
        self.ref_obj_z = [0.0] * len(self.settled)
        self.ref_palm_z = 0.0
        self.max_rise = -np.inf
        self.rise = 0.0
        self.release_z = 0.0
        self.carried = 0

    def _palm_z(self, qpos: np.ndarray) -> float:
        return float(
            self.plan.mocap_pos[2] + self.plan.rotation[2] @ qpos[self.palm_qpos : self.palm_qpos + 3]
        )

    def observe(self, step: int, qpos: np.ndarray) -> Outcome | None:
        """The outcome if the trial is decided after ``step`` steps, else None (keep going)."""
        sch, cfg = self.script.schedule, self.script.config
        coms = [self.script.com_world(qpos, i) for i in range(len(self.settled))]
        rises = [float(c[2] - s[2]) for c, s in zip(coms, self.settled, strict=True)]
        if step == sch.lift_start:
            self.ref_obj_z, self.ref_palm_z = [float(c[2]) for c in coms], self._palm_z(qpos)
            return None
        if step <= sch.hold_end:
            self.carried = int(np.argmax(rises))
        i = self.carried
        com, rise, settled = coms[i], rises[i], self.settled[i]
        if step <= sch.hold_end:
            self.rise = rise
            self.max_rise = max(self.max_rise, rise)
            lag = (self._palm_z(qpos) - self.ref_palm_z) - (float(com[2]) - self.ref_obj_z[i])
            if lag > cfg.drop_lag or (step == sch.hold_end and rise < cfg.min_lift):
                return Outcome.DROPPED if self.max_rise >= cfg.min_lift else Outcome.NOT_LIFTED
            if step == sch.hold_end:
                if sum(r >= cfg.min_lift for r in rises) > 1:
                    return Outcome.DOUBLE_PICK
                carried = com[:2] - settled[:2] - self.script.move_vector[:2]
                if float(np.hypot(*carried)) > cfg.carry_tolerance:
                    return Outcome.SLIPPED
                self.release_z = float(com[2])
            return None
        if self.release_z - float(com[2]) < cfg.release_fall:
            return Outcome.NOT_RELEASED if step == sch.total else None
        target = settled[:2] + self.script.move_vector[:2]
        if float(np.hypot(*(com[:2] - target))) > cfg.target_radius:
            return Outcome.MISSED_TARGET
        return Outcome.SUCCESS
