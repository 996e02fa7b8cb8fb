"""One MuJoCo model per scene's objects (and jaw size): plane, each object a free body, the gripper.

An object body's frame is the ``PreparedObject`` frame (origin at the centre of mass); its collision
geometry is one mesh geom per convex hull (MuJoCo collides the convex hull of each mesh), its mass and
inertia are given explicitly from the ``PreparedObject`` rather than recomputed from the hulls. Hulls
without volume are dropped (MuJoCo refuses to compile them). All numbers are written with ``repr``,
so the same inputs give the same MJCF text and a bit-identical model in any process.

The objects are the first bodies and their free joints the first joints, in the scene's order, so
object ``i``'s pose is ``qpos[7i:7i+7]`` (position, quaternion wxyz) and its velocity
``qvel[6i:6i+6]`` (linear world, angular local). The first object's body is named ``object`` and its
hulls ``hull_<j>``, the others' ``object_<i>`` and ``object_<i>_hull_<j>``: a one-object scene is
the very model it always was.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from jacquard.config.sim import GripperConfig, PhysicsConfig
from jacquard.errors import JacquardError
from jacquard.objects.types import PreparedObject, as_objects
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


def body_name(index: int) -> str:
    """The body (and free joint) name of a scene's ``index``-th object."""
    return "object" if index == 0 else f"object_{index}"


def _object_mjcf(index: int, obj: PreparedObject) -> tuple[str, str]:
    """The object's mesh assets and its body (free joint, inertia, one geom per hull)."""
    hulls = usable_hulls(obj.hulls)
    if not hulls:
        raise ModelError(f"{obj.name}: no convex hull with volume to collide with")
    prefix = "" if index == 0 else f"{body_name(index)}_"
    meshes = "\n".join(
        f'    <mesh name="{prefix}hull_{i}" vertex="{mjcf_floats(h.ravel())}"/>' for i, h in enumerate(hulls)
    )
    geoms = "\n".join(
        f'      <geom name="{prefix}hull_{i}" type="mesh" mesh="{prefix}hull_{i}" mass="0" '
        'rgba="0.8 0.6 0.3 1"/>'
        for i in range(len(hulls))
    )
    inertia = np.asarray(obj.inertia, dtype=float)
    full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    name = body_name(index)
    body = f"""
    <body name="{name}" pos="0 0 {1 + index}">
      <freejoint name="{name}"/>
      <inertial pos="{mjcf_floats(obj.com)}" mass="{float(obj.mass)!r}" fullinertia="{mjcf_floats(full)}"/>
{geoms}
    </body>"""
    return meshes, body


def sleeps(objects: int, physics: PhysicsConfig, gripper: GripperConfig | None) -> bool:
    """Whether a model lets resting objects sleep: a trial model of several objects with
    ``physics.sleep``. Sleeping skips the contacts of a pile's untouched objects, the bulk of a
    cluttered trial's cost; a one-object model (the object is what the gripper touches) and the
    settling model (which must see every object come to rest) never sleep, so they are the models
    they always were. Sleeping needs MuJoCo's islands, so it switches them on."""
    return gripper is not None and physics.sleep and objects > 1


def build_mjcf(
    objects: PreparedObject | Sequence[PreparedObject],
    physics: PhysicsConfig,
    gripper: GripperConfig | None = None,
    jaw: float | None = None,
) -> str:
    """MJCF text of the scene; without ``gripper`` the model is only plane + objects (for settling)."""
    parts = [_object_mjcf(i, obj) for i, obj in enumerate(as_objects(objects))]
    if not parts:
        raise ModelError("a scene needs at least one object")
    p = physics
    sleep = sleeps(len(parts), physics, gripper)
    flags = (
        ('sleep="enable" ' if sleep else "")
        + f'multiccd="{"enable" if p.multiccd else "disable"}" '
        f'warmstart="{"enable" if p.warmstart else "disable"}" '
        f'island="{"enable" if p.islands or sleep else "disable"}"'
    )
    meshes = "\n".join(m for m, _ in parts)
    bodies = "".join(b for _, b in parts)
    body, equality, actuators = "", "", ""
    if gripper is not None:
        if jaw is None:
            raise ModelError("a gripper model needs a jaw size")
        geom = GripperGeometry(gripper, jaw)
        body, equality = geom.mjcf_body(never_sleeps=sleep), geom.mjcf_equality(p.solref)
        actuators = geom.mjcf_actuators()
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
    <geom name="plane" type="plane" size="0 0 0.05" friction="{mjcf_floats(p.plane_friction)}"/>{bodies}{body}
  </worldbody>
  <equality>{equality}
  </equality>
  <actuator>{actuators}
  </actuator>
</mujoco>
"""


def build_model(
    objects: PreparedObject | Sequence[PreparedObject],
    physics: PhysicsConfig,
    gripper: GripperConfig | None = None,
    jaw: float | None = None,
) -> mujoco.MjModel:
    """Compile :func:`build_mjcf`; MuJoCo's compile errors become a :class:`ModelError`."""
    try:
        return mujoco.MjModel.from_xml_string(build_mjcf(objects, physics, gripper, jaw))
    except ValueError as exc:
        names = ", ".join(o.name for o in as_objects(objects))
        raise ModelError(f"{names}: MuJoCo could not compile the model: {exc}") from exc


@dataclass(frozen=True)
class Layout:
    """Where things live in a model's arrays (resolved once, used every step)."""

    hull_geoms: tuple[int, ...]  # every object's hulls, in the objects' order
    plane_geom: int
    gripper_geoms: tuple[int, ...] = ()  # finger_a, finger_b, palm
    between_geom: int = -1
    palm_qpos: int = -1  # palm_x, palm_y, palm_z follow
    finger_qpos: int = -1  # finger_a, finger_b follow
    mocap: int = -1
    object_hulls: tuple[tuple[int, ...], ...] = ()  # per object (empty: one object, ``hull_geoms``)

    @property
    def objects(self) -> int:
        """How many objects the scene has."""
        return max(1, len(self.object_hulls))

    @classmethod
    def of(cls, model: mujoco.MjModel) -> Layout:
        def gid(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)

        def body(name: str) -> int:
            return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

        per_object, i = [], 0
        while (b := body(body_name(i))) >= 0:
            per_object.append(tuple(int(g) for g in np.flatnonzero(model.geom_bodyid == b)))
            i += 1
        hulls = tuple(g for object_hulls in per_object for g in object_hulls)
        object_hulls = tuple(per_object) if len(per_object) > 1 else ()
        base = body("gripper_base")
        if base < 0:
            return cls(hulls, gid("plane"), object_hulls=object_hulls)

        def qadr(name: str) -> int:
            return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])

        return cls(
            hull_geoms=hulls,
            plane_geom=gid("plane"),
            gripper_geoms=(gid("finger_a"), gid("finger_b"), gid("palm")),
            between_geom=gid("between"),
            palm_qpos=qadr("palm_x"),
            finger_qpos=qadr("finger_a"),
            mocap=int(model.body_mocapid[base]),
            object_hulls=object_hulls,
        )
