"""One MuJoCo model per object (and jaw size): plane, the object as a free body, the gripper.

The object body's frame is the ``PreparedObject`` frame (origin at the centre of mass); its collision
geometry is one mesh geom per convex hull (MuJoCo collides the convex hull of each mesh), its mass and
inertia are given explicitly from the ``PreparedObject`` rather than recomputed from the hulls. Hulls
without volume are dropped (MuJoCo refuses to compile them). All numbers are written with ``repr``,
so the same inputs give the same MJCF text and a bit-identical model in any process.

The object is the first body and its free joint the first joint, so its pose is ``qpos[0:7]``
(position, quaternion wxyz) and its velocity ``qvel[0:6]`` (linear world, angular local).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from jacquard.config.sim import GripperConfig, PhysicsConfig
from jacquard.errors import JacquardError
from jacquard.objects.types import PreparedObject
from jacquard.sim.gripper import GripperGeometry, mjcf_floats

MIN_HULL_VOLUME = 1e-9  # m³ (1 mm³): below this a hull is a sliver with no usable contact normal


class ModelError(JacquardError):
    """The object cannot be turned into a simulation model."""


def usable_hulls(hulls: list[np.ndarray]) -> list[np.ndarray]:
    """The hulls that have volume (at least 4 non-coplanar points, volume >= 1 mm³)."""
    kept = []
    for h in hulls:
        h = np.asarray(h, dtype=float).reshape(-1, 3)
        if len(h) < 4 or not np.isfinite(h).all():
            continue
        try:
            if ConvexHull(h).volume >= MIN_HULL_VOLUME:
                kept.append(h)
        except QhullError:  # coplanar / degenerate
            continue
    return kept


def build_mjcf(
    obj: PreparedObject,
    physics: PhysicsConfig,
    gripper: GripperConfig | None = None,
    jaw: float | None = None,
) -> str:
    """MJCF text of the scene; without ``gripper`` the model is only plane + object (for settling)."""
    hulls = usable_hulls(obj.hulls)
    if not hulls:
        raise ModelError(f"{obj.name}: no convex hull with volume to collide with")
    p = physics
    flags = (
        f'multiccd="{"enable" if p.multiccd else "disable"}" '
        f'warmstart="{"enable" if p.warmstart else "disable"}" '
        f'island="{"enable" if p.islands else "disable"}"'
    )
    meshes = "\n".join(
        f'    <mesh name="hull_{i}" vertex="{mjcf_floats(h.ravel())}"/>' for i, h in enumerate(hulls)
    )
    geoms = "\n".join(
        f'      <geom name="hull_{i}" type="mesh" mesh="hull_{i}" mass="0" rgba="0.8 0.6 0.3 1"/>'
        for i in range(len(hulls))
    )
    inertia = np.asarray(obj.inertia, dtype=float)
    full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    body, equality, actuators = "", "", ""
    if gripper is not None:
        if jaw is None:
            raise ModelError("a gripper model needs a jaw size")
        geom = GripperGeometry(gripper, jaw)
        body, equality, actuators = geom.mjcf_body(), geom.mjcf_equality(p.solref), geom.mjcf_actuators()
    return f"""<mujoco model="jacquard">
  <compiler angle="radian" autolimits="true" balanceinertia="true"/>
  <option timestep="{p.timestep!r}" integrator="{p.integrator}" cone="{p.cone}" impratio="{p.impratio!r}"
          iterations="{p.solver_iterations}" tolerance="{p.solver_tolerance!r}" gravity="0 0 {p.gravity!r}">
    <flag {flags}/>
  </option>
  <default>
    <geom condim="{p.condim}" solref="{mjcf_floats(p.solref)}" solimp="{mjcf_floats(p.solimp)}"
          friction="{mjcf_floats(p.object_friction)}"/>
  </default>
  <asset>
{meshes}
  </asset>
  <worldbody>
    <geom name="plane" type="plane" size="0 0 0.05" friction="{mjcf_floats(p.plane_friction)}"/>
    <body name="object" pos="0 0 1">
      <freejoint name="object"/>
      <inertial pos="{mjcf_floats(obj.com)}" mass="{float(obj.mass)!r}" fullinertia="{mjcf_floats(full)}"/>
{geoms}
    </body>{body}
  </worldbody>
  <equality>{equality}
  </equality>
  <actuator>{actuators}
  </actuator>
</mujoco>
"""


def build_model(
    obj: PreparedObject,
    physics: PhysicsConfig,
    gripper: GripperConfig | None = None,
    jaw: float | None = None,
) -> mujoco.MjModel:
    """Compile :func:`build_mjcf`; MuJoCo's compile errors become a :class:`ModelError`."""
    try:
        return mujoco.MjModel.from_xml_string(build_mjcf(obj, physics, gripper, jaw))
    except ValueError as exc:
        raise ModelError(f"{obj.name}: MuJoCo could not compile the model: {exc}") from exc


@dataclass(frozen=True)
class Layout:
    """Where things live in a model's arrays (resolved once, used every step)."""

    hull_geoms: tuple[int, ...]
    plane_geom: int
    gripper_geoms: tuple[int, ...] = ()  # finger_a, finger_b, palm
    between_geom: int = -1
    palm_qpos: int = -1  # palm_x, palm_y, palm_z follow
    finger_qpos: int = -1  # finger_a, finger_b follow
    mocap: int = -1

    @classmethod
    def of(cls, model: mujoco.MjModel) -> Layout:
        def gid(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

        obj_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
        hulls = tuple(int(g) for g in np.flatnonzero(model.geom_bodyid == obj_body))
        if model.njnt == 1:
            return cls(hulls, gid("plane"))

        def qadr(name: str) -> int:
            return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])

        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "gripper_base")
        return cls(
            hull_geoms=hulls,
            plane_geom=gid("plane"),
            gripper_geoms=(gid("finger_a"), gid("finger_b"), gid("palm")),
            between_geom=gid("between"),
            palm_qpos=qadr("palm_x"),
            finger_qpos=qadr("finger_a"),
            mocap=int(model.body_mocapid[base]),
        )
