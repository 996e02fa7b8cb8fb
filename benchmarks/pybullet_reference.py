"""A compact PyBullet version of jacquard's gripper and grasp trial, for benchmarking only.

Same gripper geometry (``GripperGeometry``), same controls (``TrialScript.controls``) and same outcome
rules (``Monitor``) as the MuJoCo trial; only the engine differs. The gripper is one multibody: a static
base placed at the grasp pose, three prismatic joints moving the palm in the gripper frame, two
prismatic fingers coupled by a gear constraint, all under force-limited position motors. PyBullet's
own defaults are kept (50 solver iterations, default contact ERP), as a typical user would run it.
Single-hull objects only (PyBullet takes a vertex list for one convex mesh shape).
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

from jacquard.config.sim import GripperConfig, PhysicsConfig, TrialConfig
from jacquard.grasp import GraspPose
from jacquard.objects.types import PreparedObject
from jacquard.sim.gripper import GripperGeometry
from jacquard.sim.model import Layout
from jacquard.sim.script import Outcome, TrialScript
from jacquard.sim.settle import ObjectPose

PALM_FORCE = 2000.0  # N, force limit of the palm motors (they carry the whole gripper and the object)
LAYOUT = Layout(hull_geoms=(), plane_geom=-1, palm_qpos=7, finger_qpos=10)  # pseudo-qpos for Monitor


def _xyzw(wxyz: np.ndarray) -> list[float]:
    return [float(wxyz[1]), float(wxyz[2]), float(wxyz[3]), float(wxyz[0])]


class BulletTrial:
    """One PyBullet world (plane, object, gripper) reused across trials, reset per trial."""

    def __init__(
        self,
        obj: PreparedObject,
        jaw: float,
        physics: PhysicsConfig | None = None,
        gripper: GripperConfig | None = None,
        trial: TrialConfig | None = None,
    ) -> None:
        if len(obj.hulls) != 1:
            raise ValueError("the PyBullet reference supports single-hull objects only")
        self.physics = physics or PhysicsConfig()
        self.trial = trial or TrialConfig()
        self.geometry = GripperGeometry(gripper or GripperConfig(), jaw)
        self.script = TrialScript(self.geometry, self.trial, self.physics.timestep, obj.com)
        self.client = pb.connect(pb.DIRECT)
        c = self.client
        pb.setGravity(0, 0, self.physics.gravity, physicsClientId=c)
        pb.setTimeStep(self.physics.timestep, physicsClientId=c)
        pb.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        plane = pb.createMultiBody(
            0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c
        )
        pb.changeDynamics(plane, -1, lateralFriction=self.physics.plane_friction[0], physicsClientId=c)
        shape = pb.createCollisionShape(pb.GEOM_MESH, vertices=obj.hulls[0].tolist(), physicsClientId=c)
        self.object = pb.createMultiBody(
            obj.mass, shape, baseInertialFramePosition=list(obj.com), physicsClientId=c
        )
        f = self.physics.object_friction
        pb.changeDynamics(
            self.object,
            -1,
            lateralFriction=f[0],
            spinningFriction=f[1],
            localInertiaDiagonal=np.linalg.eigvalsh(obj.inertia).tolist(),
            physicsClientId=c,
        )
        self.gripper = self._build_gripper()

    def _build_gripper(self) -> int:
        c, g, cfg = self.client, self.geometry, self.geometry.config
        fz = -cfg.finger_length / 2
        offsets = [
            [0, 0, 0],
            [0, 0, 0],
            list(g.palm_center),
            [cfg.finger_thickness / 2, 0, fz],
            [-cfg.finger_thickness / 2, 0, fz],
        ]
        halves = [None, None, g.palm_half, g.finger_half, g.finger_half]
        shapes = [
            -1
            if h is None
            else pb.createCollisionShape(
                pb.GEOM_BOX, halfExtents=list(h), collisionFramePosition=o, physicsClientId=c
            )
            for h, o in zip(halves, offsets, strict=True)
        ]
        body = pb.createMultiBody(
            baseMass=0,
            linkMasses=[0.01, 0.01, cfg.palm_mass, cfg.finger_mass, cfg.finger_mass],
            linkCollisionShapeIndices=shapes,
            linkVisualShapeIndices=[-1] * 5,
            linkPositions=[[0, 0, 0]] * 5,
            linkOrientations=[[0, 0, 0, 1]] * 5,
            linkInertialFramePositions=offsets,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 5,
            linkParentIndices=[0, 1, 2, 3, 3],
            linkJointTypes=[pb.JOINT_PRISMATIC] * 5,
            linkJointAxis=[[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0], [-1, 0, 0]],
            physicsClientId=c,
        )
        for link in (3, 4):
            pb.changeDynamics(
                body,
                link,
                lateralFriction=cfg.finger_friction[0],
                spinningFriction=cfg.finger_friction[1],
                physicsClientId=c,
            )
        gear = pb.createConstraint(
            body, 3, body, 4, pb.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=c
        )
        pb.changeConstraint(gear, gearRatio=-1, maxForce=10 * cfg.grip_force, erp=0.2, physicsClientId=c)
        return body

    def run(self, scene: ObjectPose, grasp: GraspPose) -> tuple[Outcome, int]:
        """One full trial (no kinematic pre-check): the outcome and the steps simulated."""
        c, g = self.client, self.gripper
        plan = self.script.plan(grasp)
        pb.resetBasePositionAndOrientation(
            self.object, scene.position.tolist(), _xyzw(scene.quaternion), physicsClientId=c
        )
        pb.resetBaseVelocity(self.object, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        pb.resetBasePositionAndOrientation(
            g, plan.mocap_pos.tolist(), _xyzw(plan.mocap_quat), physicsClientId=c
        )
        q0 = self.script.initial_qpos(scene, plan, LAYOUT, 12)[LAYOUT.palm_qpos :]  # palm xyz, fingers
        for j, q in enumerate(q0):
            pb.resetJointState(g, j, q, 0.0, physicsClientId=c)
        grip = self.geometry.config.grip_force
        forces = [PALM_FORCE] * 3 + [grip, grip]
        joints = list(range(5))
        ctrl = self.script.controls([plan], 0, self.script.schedule.total)[0, :, :5]
        monitor = self.script.monitor(scene, plan, LAYOUT)
        step = 0
        for checkpoint in self.script.schedule.checkpoints(self.trial.check_every):
            while step < checkpoint:
                pb.setJointMotorControlArray(
                    g,
                    joints,
                    pb.POSITION_CONTROL,
                    targetPositions=ctrl[step].tolist(),
                    forces=forces,
                    physicsClientId=c,
                )
                pb.stepSimulation(physicsClientId=c)
                step += 1
            decided = monitor.observe(step, self._qpos())
            if decided is not None:
                return decided, step
        return Outcome.SUCCESS, step

    def _qpos(self) -> np.ndarray:
        c = self.client
        pos, quat = pb.getBasePositionAndOrientation(self.object, physicsClientId=c)
        joints = [s[0] for s in pb.getJointStates(self.gripper, list(range(5)), physicsClientId=c)]
        return np.array([*pos, quat[3], quat[0], quat[1], quat[2], *joints])

    def close(self) -> None:
        pb.disconnect(physicsClientId=self.client)
