"""The scene record (``<k>_<objid>_scene.json``): everything needed to rebuild a scene exactly.

The renderer and the simulator never talk to each other: both read this record. SGT rebuilds the
object from ``object.ref`` with the recorded ``longest_side``, checks that the collision hulls hash
to ``object.hull_hash`` (so it simulates the very geometry the labels were made with), puts it at
``pose`` and runs the recorded ``physics``/``gripper``/``trial`` script.

Schema version 1, keys:

``schema``, ``version``, ``name`` (``<k>_<objid>``), ``object`` (``id``, ``ref``, ``source``,
``hull_hash``, ``longest_side``, ``size`` (the size law, redraws, whether it fits the gripper),
``graspable_width_m``, ``decomposition`` (method, fallback), ``scale``, ``mass``, ``inertia``),
``pose`` (com position and quaternion w, x, y, z), ``camera`` (``Camera.to_dict``), ``physics``,
``gripper``, ``trial``, ``settle``, ``annotation`` (configurations as dicts), ``plane_texture``
(rotation in degrees and offset in metres of the table texture, for the renderer), ``settling``
(how the drop came to rest: simulated time, steps, whether damping was needed and from when), ``seeds``,
``versions`` (package versions), ``grasps`` (per row of ``grasps.txt``: the 3D pose and jaw size it
was tried with) and ``stats`` (candidates, trials, rejections, successes).
"""

from __future__ import annotations

import platform
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jacquard.camera import Camera
from jacquard.errors import DataError
from jacquard.objects.source import ObjectConfig, ObjectRef, prepare_object
from jacquard.objects.types import PreparedObject
from jacquard.sim.config import GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.sim.settle import ObjectPose

SCHEMA = "jacquard.scene"
SCHEMA_VERSION = 1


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
    """In-memory form of ``scene.json`` (see the module docstring for the keys)."""

    name: str
    object: dict[str, Any]
    pose: ObjectPose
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

    @staticmethod
    def object_entry(obj: PreparedObject, config: ObjectConfig) -> dict[str, Any]:
        return {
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
        return {
            "schema": SCHEMA,
            "version": SCHEMA_VERSION,
            "name": self.name,
            "object": self.object,
            "pose": self.pose.to_dict(),
            "camera": self.camera.to_dict(),
            "physics": self.physics.to_dict(),
            "gripper": self.gripper.to_dict(),
            "trial": self.trial.to_dict(),
            "settle": self.settle.to_dict(),
            "annotation": self.annotation,
            "plane_texture": self.plane_texture,
            "settling": self.settling,
            "seeds": self.seeds,
            "versions": self.versions,
            "grasps": self.grasps,
            "stats": self.stats,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: str = "<scene>") -> SceneRecord:
        if d.get("schema") != SCHEMA:
            raise DataError(path, f"not a jacquard scene file (schema {d.get('schema')!r})")
        if d.get("version") != SCHEMA_VERSION:
            raise DataError(path, f"scene schema version {d.get('version')!r} is not supported "
                                  f"(this jacquard reads version {SCHEMA_VERSION})")
        try:
            return cls(
                name=d["name"],
                object=d["object"],
                pose=ObjectPose.from_dict(d["pose"]),
                camera=Camera.from_dict(d["camera"]),
                physics=PhysicsConfig.from_dict(d["physics"]),
                gripper=GripperConfig.from_dict(d["gripper"]),
                trial=TrialConfig.from_dict(d["trial"]),
                settle=SettleConfig.from_dict(d["settle"]),
                annotation=d.get("annotation", {}),
                plane_texture=d.get("plane_texture", {}),
                settling=d.get("settling", {}),
                seeds=d.get("seeds", {}),
                versions=d.get("versions", {}),
                grasps=d.get("grasps", []),
                stats=d.get("stats", {}),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(path, f"invalid scene file ({type(e).__name__}: {e})") from None

    def rebuild_object(self, cache_dir: str | None = None, path: str = "<scene>") -> PreparedObject:
        """The recorded object, rebuilt from its source and checked against the recorded hulls."""
        ref = ObjectRef.from_dict(self.object["ref"])
        config = ObjectConfig.model_validate({**self.object.get("config", {}), "cache_dir": cache_dir})
        obj = prepare_object(ref, config=config, longest_side=float(self.object["longest_side"]))
        if obj.hull_hash != self.object["hull_hash"]:
            raise DataError(path, f"object {ref.source} no longer has the collision hulls the scene was "
                                  "made with (hash differs): the mesh or the decomposition changed")
        return obj
