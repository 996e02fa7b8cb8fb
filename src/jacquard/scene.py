"""The scene record (``<k>_<objid>_scene.json``): everything needed to rebuild a scene exactly.

The renderer and the simulator never talk to each other: both read this record. SGT reads the
object from the dataset's object store (``object.store``: ``path`` relative to the dataset root and
``hash``, :mod:`jacquard.store`), checks that its collision hulls hash to ``object.hull_hash`` (so it
simulates the very geometry the labels were made with), puts it at ``pose`` and runs the recorded
``physics``/``gripper``/``trial`` script. Nothing outside the dataset folder is needed.

Schema version 2, keys:

``schema``, ``version``, ``name`` (``<k>_<objid>``), ``object`` (``store``, ``id``, ``ref`` and
``source`` (where the object came from: provenance, not needed to rebuild it), ``config``,
``hull_hash``, ``longest_side``, ``size`` (the size law, redraws, whether it fits the gripper),
``graspable_width_m``, ``decomposition`` (method, fallback), ``scale``, ``mass``, ``inertia``),
``pose`` (com position and quaternion w, x, y, z), ``camera`` (``Camera.to_dict``), ``physics``,
``gripper``, ``trial``, ``settle``, ``annotation`` (configurations as dicts; a ``trial`` written
before a setting existed is read with the value it ran with, ``TrialConfig.from_record``),
``trial_definition`` (1 or 2, what ``trial`` amounts to: docs/trial.md; informative), ``plane_texture``
(rotation in degrees and offset in metres of the table texture, for the renderer), ``settling``
(how the drop came to rest: simulated time, steps, whether damping was needed and from when),
``framing`` (where the settled object was moved in the table plane to be framed as in real Jacquard:
``shift_m``, the drawn ``target_offset`` and the share of it ``kept``, :mod:`jacquard.framing`;
absent in records made before framing, or with it off: ``pose`` is then where it settled), ``seeds``,
``versions`` (package versions), ``grasps`` (per row of ``grasps.txt``: the 3D pose and jaw size it
was tried with) and ``stats`` (candidates, trials, rejections, successes).

Version 3 is a cluttered scene (several objects, ``jacquard generate --objects-per-scene``): in
place of ``object`` and ``pose`` it has ``objects``, one ``{"id", "object", "pose"}`` per object,
``id`` its value in ``_instances.png`` (1, 2, ...; 0 is the table), ``object`` an entry as above; each
record of ``grasps`` carries ``object``, the id of the object the trial lifted.

Version 1 had no ``object.store``: its object is rebuilt from ``object.ref`` (the original mesh,
decomposed through the user's hull cache), so it only loads where that source still is;
``jacquard upgrade ROOT`` (:mod:`jacquard.upgrade`) rewrites such scenes to version 2.

:class:`Scene` is the scene itself as the stages hand it on: the settled object (or objects) at its
pose, the camera, the simulation it lives in, its record once it has one, and its perfect depth,
mask and instance ids (ray cast on first use, or as read from its files). Settling makes it;
annotation, rendering, writing and SGT take it.
"""

from __future__ import annotations

import platform
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from jacquard.camera import Camera
from jacquard.config.objects import ObjectConfig
from jacquard.config.sim import GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.errors import DataError, JacquardError, SceneRebuildError
from jacquard.objects.source import ObjectRef, prepare_object
from jacquard.objects.types import PreparedObject, as_objects
from jacquard.raycast import MeshRaycaster
from jacquard.sim.settle import ObjectPose, as_poses
from jacquard.sim.trial import SceneState
from jacquard.store import StoredObject, load_object

SCHEMA = "jacquard.scene"
SCHEMA_VERSION = 2
CLUTTER_SCHEMA_VERSION = 3  # a scene of several objects (``objects``)
READABLE_VERSIONS = (1, 2, 3)


def package_versions() -> dict[str, str]:
    """Versions that can change a label, recorded with every scene."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("jacquard", "mujoco", "numpy", "trimesh", "coacd", "opencv-python-headless", "bpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


@dataclass
class SceneRecord:
    """In-memory form of ``scene.json`` (see the module docstring for the keys).

    ``objects`` and ``poses``: each object's entry (:meth:`object_entry`) and settled pose, in the
    order of their instance ids; one of each for a one-object scene, whose file has them as
    ``object`` and ``pose`` (version 2). A ``clutter`` record is written with ``objects`` (version 3),
    even when it drew a single object.
    """

    name: str
    objects: list[dict[str, Any]]
    poses: list[ObjectPose]
    camera: Camera
    physics: PhysicsConfig
    gripper: GripperConfig
    trial: TrialConfig
    settle: SettleConfig
    annotation: dict[str, Any] = field(default_factory=dict)
    plane_texture: dict[str, Any] = field(default_factory=dict)
    settling: dict[str, Any] = field(default_factory=dict)
    seeds: dict[str, int] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=package_versions)
    grasps: list[dict[str, Any]] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)
    framing: dict[str, Any] | None = None
    clutter: bool = False
    version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if self.clutter:
            self.version = CLUTTER_SCHEMA_VERSION

    @property
    def object(self) -> dict[str, Any]:
        """The object entry of a one-object scene."""
        return self._only(self.objects)

    @property
    def pose(self) -> ObjectPose:
        """The settled pose of a one-object scene's object."""
        return self._only(self.poses)

    def _only(self, items: list) -> Any:
        if len(items) != 1 or self.clutter:
            raise ValueError(f"{self.name} is a scene of {len(items)} objects: read `objects` and `poses`")
        return items[0]

    @staticmethod
    def object_entry(obj: PreparedObject, config: ObjectConfig, stored: StoredObject) -> dict[str, Any]:
        return {
            "store": stored.to_dict(),
            "config": config.model_dump(mode="json", exclude={"cache_dir"}),
            "id": obj.name,
            "ref": obj.extra["ref"],
            "source": obj.source,
            "hull_hash": obj.hull_hash,
            "longest_side": obj.extra["longest_side"],
            "size": obj.extra.get("size"),
            "graspable_width_m": obj.extra.get("graspable_width_m"),
            "decomposition": obj.extra.get("decomposition"),
            "scale": obj.scale,
            "mass": obj.mass,
            "inertia": np.asarray(obj.inertia).tolist(),
        }

    def to_dict(self) -> dict[str, Any]:
        if self.clutter:
            pairs = enumerate(zip(self.objects, self.poses, strict=True))
            placed = {"objects": [{"id": i + 1, "object": entry, "pose": pose.to_dict()}
                                  for i, (entry, pose) in pairs]}
        else:
            placed = {"object": self.object, "pose": self.pose.to_dict()}
        return {
            "schema": SCHEMA,
            "version": self.version,
            "name": self.name,
            **placed,
            "camera": self.camera.to_dict(),
            "physics": self.physics.to_dict(),
            "gripper": self.gripper.to_dict(),
            "trial": self.trial.to_dict(),
            "trial_definition": self.trial.definition,
            "settle": self.settle.to_dict(),
            "annotation": self.annotation,
            "plane_texture": self.plane_texture,
            "settling": self.settling,
            "seeds": self.seeds,
            "versions": self.versions,
            "grasps": self.grasps,
            "stats": self.stats,
            **({} if self.framing is None else {"framing": self.framing}),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: str = "<scene>") -> SceneRecord:
        if d.get("schema") != SCHEMA:
            raise DataError(path, f"not a jacquard scene file (schema {d.get('schema')!r})")
        version = d.get("version")
        if version not in READABLE_VERSIONS:
            raise DataError(path, f"scene schema version {version!r} is not supported "
                                  f"(this jacquard reads versions {', '.join(map(str, READABLE_VERSIONS))})")
        try:
            clutter = version >= CLUTTER_SCHEMA_VERSION
            if clutter:
                placed = sorted(d["objects"], key=lambda o: int(o["id"]))
                if [int(o["id"]) for o in placed] != list(range(1, len(placed) + 1)) or not placed:
                    raise ValueError("objects must have the ids 1, 2, ... N")
                objects = [o["object"] for o in placed]
                poses = [ObjectPose.from_dict(o["pose"]) for o in placed]
            else:
                objects, poses = [d["object"]], [ObjectPose.from_dict(d["pose"])]
            if version >= 2:
                for entry in objects:
                    StoredObject.from_dict(entry["store"])
            return cls(
                version=version,
                name=d["name"],
                objects=objects,
                poses=poses,
                camera=Camera.from_dict(d["camera"]),
                physics=PhysicsConfig.from_record(d["physics"]),
                gripper=GripperConfig.from_dict(d["gripper"]),
                trial=TrialConfig.from_record(d["trial"]),
                settle=SettleConfig.from_dict(d["settle"]),
                annotation=d.get("annotation", {}),
                plane_texture=d.get("plane_texture", {}),
                settling=d.get("settling", {}),
                seeds=d.get("seeds", {}),
                versions=d.get("versions", {}),
                grasps=d.get("grasps", []),
                stats=d.get("stats", {}),
                framing=d.get("framing"),
                clutter=clutter,
            )
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(path, f"invalid scene file ({type(e).__name__}: {e})") from None

    @property
    def stored(self) -> StoredObject | None:
        """The object's store entry (None for a version-1 record)."""
        return StoredObject.from_dict(self.object["store"]) if "store" in self.object else None

    @property
    def stored_objects(self) -> list[StoredObject]:
        """Every object's store entry (none for a version-1 record)."""
        return [StoredObject.from_dict(e["store"]) for e in self.objects if "store" in e]

    def rebuild_objects(self, root: str | Path, path: str = "<scene>") -> tuple[PreparedObject, ...]:
        """The recorded objects, in order: :meth:`rebuild_object` for each."""
        if not self.clutter:
            return (self.rebuild_object(root, path),)
        return tuple(self._from_store(root, entry, path) for entry in self.objects)

    def rebuild_object(self, root: str | Path, path: str = "<scene>") -> PreparedObject:
        """The recorded object, from the object store of the dataset at ``root``.

        A version-1 record has no store entry: its object is rebuilt from its original source
        (:meth:`rebuild_from_source`). Raises :class:`SceneRebuildError` when it cannot be.
        """
        if self.stored is None:
            try:
                return self.rebuild_from_source(path=path)
            except JacquardError as e:
                raise SceneRebuildError(path, f"version-1 scene: its object is rebuilt from its original "
                                              f"source, which failed ({e}); once the source is reachable, "
                                              f"`jacquard upgrade {root}` makes the dataset "
                                              "self-contained") from e
        return self._from_store(root, self.object, path)

    @staticmethod
    def _from_store(root: str | Path, entry: dict[str, Any], path: str) -> PreparedObject:
        stored = StoredObject.from_dict(entry["store"])
        obj = load_object(root, stored, path)
        if obj.hull_hash != entry["hull_hash"]:
            raise SceneRebuildError(path, f"the object store entry {stored.path} does not have the collision "
                                          "hulls the scene was made with (hash differs)")
        return obj

    def rebuild_from_source(self, cache_dir: str | None = None, path: str = "<scene>") -> PreparedObject:
        """The recorded object rebuilt from its original source (through the hull cache), checked
        against the recorded hulls: what a version-1 record needs, and what upgrading it reads."""
        ref = ObjectRef.from_dict(self.object["ref"])
        config = ObjectConfig.model_validate({**self.object.get("config", {}), "cache_dir": cache_dir})
        obj = prepare_object(ref, config=config, longest_side=float(self.object["longest_side"]))
        if obj.hull_hash != self.object["hull_hash"]:
            raise SceneRebuildError(path, f"object {ref.source} no longer has the collision hulls the scene "
                                          "was made with (hash differs): the mesh or its decomposition "
                                          "changed")
        if self.object.get("size") is not None:  # how the size was drawn, not "given" as here
            obj.extra["size"] = self.object["size"]
        return obj


@dataclass(eq=False)
class Scene:
    """One scene: the settled objects at their ``poses`` seen by ``camera``, in the simulation given
    by ``physics``, ``gripper`` and ``trial``. One object (``Scene(obj, pose, camera)``), or several
    in a cluttered scene (``Scene(objects, poses, camera)``, in the order of their instance ids).

    ``record`` is its scene.json once it has one (generation makes it after annotation, SGT and
    rendering read it). ``depth`` (float32, the image that is written), ``mask`` (the union of the
    objects) and ``instances`` (0 on the table, ``i + 1`` where object ``i`` is nearest) are ray cast
    from the exact geometry on first use, unless given (read from the scene's files).
    """

    objects: tuple[PreparedObject, ...]
    poses: tuple[ObjectPose, ...]
    camera: Camera
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    record: SceneRecord | None = None
    given_depth: np.ndarray | None = field(default=None, repr=False)
    given_mask: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.objects, self.poses = as_objects(self.objects), as_poses(self.poses)
        if len(self.objects) != len(self.poses) or not self.objects:
            raise ValueError(f"a scene needs one pose per object ({len(self.objects)} objects, "
                             f"{len(self.poses)} poses)")

    @classmethod
    def from_record(cls, record: SceneRecord, obj: PreparedObject | Sequence[PreparedObject],
                    depth: np.ndarray | None = None, mask: np.ndarray | None = None) -> Scene:
        """The scene a record describes, with its objects (``record.rebuild_objects``) and, where
        read from its files, its depth and mask."""
        return cls(as_objects(obj), record.poses, record.camera, record.physics, record.gripper,
                   record.trial, record, depth, mask)

    @property
    def cluttered(self) -> bool:
        """Whether the scene has several objects."""
        return len(self.objects) > 1

    @property
    def obj(self) -> PreparedObject:
        """The object of a one-object scene."""
        return self.state.obj

    @property
    def pose(self) -> ObjectPose:
        """The pose of a one-object scene's object."""
        return self.state.pose

    @property
    def state(self) -> SceneState:
        """What the simulator needs of it: the objects and their poses."""
        return SceneState(self.objects, self.poses)

    @cached_property
    def raycasters(self) -> tuple[MeshRaycaster, ...]:
        """Each object's ray caster (its BVH is built once per scene)."""
        return tuple(MeshRaycaster(o.mesh_vertices, o.mesh_faces) for o in self.objects)

    @property
    def raycaster(self) -> MeshRaycaster:
        """The ray caster of a one-object scene's object."""
        if self.cluttered:
            raise ValueError(f"the scene has {len(self.objects)} objects, not one")
        return self.raycasters[0]

    @cached_property
    def _cast(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth, mask and instances ray cast from the geometry (the nearest object or the table)."""
        objects = np.stack([r.object_depth(self.camera, (p.position, p.quaternion))
                            for r, p in zip(self.raycasters, self.poses, strict=True)])
        plane = self.camera.plane_depth(0.0)
        nearest = objects.min(axis=0)
        seen = nearest < plane
        instances = np.where(seen, objects.argmin(axis=0) + 1, 0).astype(np.uint16)
        return np.where(seen, nearest, plane).astype(np.float32), seen, instances

    @cached_property
    def depth(self) -> np.ndarray:
        """Perfect depth, float32 metres (ray cast on first use unless given)."""
        given = self.given_depth
        return self._cast[0] if given is None else np.asarray(given, dtype=np.float32)

    @property
    def mask(self) -> np.ndarray:
        """The objects' mask, their union (ray cast on first use unless given)."""
        return self._cast[1] if self.given_mask is None else self.given_mask

    @property
    def instances(self) -> np.ndarray:
        """uint16 object ids: 0 on the table, ``i + 1`` where object ``i`` is the nearest (ray cast)."""
        return self._cast[2]
