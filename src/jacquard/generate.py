"""Dataset generation: objects → settled scenes → labelled grasps → Jacquard files.

This first generator is sequential and geometry-only: perfect depth and mask come from ray casting
(``jacquard.raycast``) and there is no RGB or stereo depth yet. Each scene's randomness is derived
from (seed, object id, scene index) alone, so a scene does not depend on which other objects or
scenes are generated, nor on their order.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from jacquard.annotate.annotate import AnnotationConfig, annotate_scene
from jacquard.camera import jacquard_camera
from jacquard.errors import DataError, JacquardError
from jacquard.formats.jacquard import scene_name, write_scene
from jacquard.objects.source import ObjectConfig
from jacquard.objects.types import PreparedObject
from jacquard.raycast import MeshRaycaster
from jacquard.scene import SceneRecord
from jacquard.sim.config import GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.sim.settle import settle


class GenerateConfig(BaseModel):
    """Every setting of every stage; saved with the dataset."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = 0
    scenes_per_object: int = Field(5, ge=1)
    resolution: int = Field(1024, ge=16, description="image width and height, px")
    objects: ObjectConfig = Field(default_factory=ObjectConfig)
    physics: PhysicsConfig = Field(default_factory=PhysicsConfig)
    settle: SettleConfig = Field(default_factory=SettleConfig)
    gripper: GripperConfig = Field(default_factory=GripperConfig)
    trial: TrialConfig = Field(default_factory=TrialConfig)
    annotation: AnnotationConfig = Field(default_factory=AnnotationConfig)

    @classmethod
    def load(cls, path: str | Path | None = None, overrides: dict | None = None) -> GenerateConfig:
        """Settings from a TOML file (any subset, nested by stage), then non-None ``overrides``."""
        import tomllib

        data: dict = {}
        if path is not None:
            try:
                data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
            except FileNotFoundError:
                raise DataError(path, "file is missing") from None
            except tomllib.TOMLDecodeError as e:
                raise DataError(path, f"invalid TOML ({e})") from None
        merged = _merge(data, overrides or {})
        try:
            return cls.model_validate(merged)
        except ValidationError as e:
            where = path if path is not None else "<options>"
            first = e.errors()[0]
            loc = ".".join(str(x) for x in first["loc"])
            raise DataError(where, f"bad setting {loc}: {first['msg']}") from None


def _merge(base: dict, overrides: dict) -> dict:
    """Deep-merge ``overrides`` into ``base``, skipping None values (options not given)."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict):
            sub = _merge(out.get(key, {}) if isinstance(out.get(key), dict) else {}, value)
            if sub:
                out[key] = sub
        elif value is not None:
            out[key] = value
    return out


def derive_seed(seed: int, *parts: object) -> int:
    """A 63-bit seed from the global seed and names (stable across runs, processes and platforms)."""
    text = "\x1f".join([str(seed), *map(str, parts)])
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


@dataclass
class SceneOutcome:
    object: str
    k: int
    status: str  # "ok", "no_grasps" or "failed"
    grasps: int = 0
    positions: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    stats: dict = field(default_factory=dict)
    skipped: bool = False  # finished by an earlier run (resume)


@dataclass
class GenerateSummary:
    """Every scene of the run, including those an earlier run finished (``skipped``)."""

    scenes: list[SceneOutcome]
    wall_seconds: float = 0.0

    @property
    def ok(self) -> int:
        return sum(s.status == "ok" for s in self.scenes)

    @property
    def failed(self) -> list[SceneOutcome]:
        return [s for s in self.scenes if s.status != "ok"]

    @property
    def ran(self) -> list[SceneOutcome]:
        return [s for s in self.scenes if not s.skipped]


def describe_error(error: Exception, source: str) -> str:
    """One line for the summary; unexpected errors get their type and the object's source."""
    if isinstance(error, JacquardError):
        text = str(error)
        return text if source in text else f"{source}: {text}"
    return f"{source}: {type(error).__name__}: {error}"


def plane_texture(rng: np.random.Generator) -> dict:
    """Random rotation and offset of the table texture (used by the renderer)."""
    return {"rotation_deg": float(rng.uniform(0, 360)), "offset_m": rng.uniform(-0.5, 0.5, 2).tolist()}


def generate_scene(obj: PreparedObject, k: int, out: Path, config: GenerateConfig) -> SceneOutcome:
    """Settle, ray-cast, annotate and write one scene (only when it has grasps)."""
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    settle_seed = derive_seed(config.seed, obj.name, k, "settle")
    result = settle(obj, settle_seed, config.physics, config.settle).require()
    timing["settle"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    camera = jacquard_camera(config.resolution)
    depth, mask = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces).render(
        camera, (result.pose.position, result.pose.quaternion)
    )
    depth = depth.astype(np.float32)
    timing["raycast"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    annotate_seed = derive_seed(config.seed, obj.name, k, "annotate")
    ann = annotate_scene(obj, result.pose, camera, depth, mask, np.random.default_rng(annotate_seed),
                         config.annotation, config.physics, config.gripper, config.trial)
    timing["annotate"] = time.perf_counter() - t0
    outcome = SceneOutcome(obj.name, k, "ok" if ann.grasps else "no_grasps", len(ann.grasps),
                           ann.stats["positions"], timing, stats=ann.stats)
    if not ann.grasps:
        outcome.error = "no successful grasp"
        return outcome

    t0 = time.perf_counter()
    record = SceneRecord(
        name=scene_name(k, obj.name),
        object=SceneRecord.object_entry(obj, config.objects),
        pose=result.pose,
        camera=camera,
        physics=config.physics,
        gripper=config.gripper,
        trial=config.trial,
        settle=config.settle,
        annotation=config.annotation.model_dump(mode="json"),
        plane_texture=plane_texture(np.random.default_rng(derive_seed(config.seed, obj.name, k, "texture"))),
        seeds={"global": config.seed, "settle": settle_seed, "annotate": annotate_seed},
        grasps=ann.pose_records(),
        stats=ann.stats,
    )
    # The scene file goes last: a scene whose scene.json exists is complete.
    write_scene(out, obj.name, k, perfect_depth=depth, mask=mask, grasps=ann.grasps)
    write_scene(out, obj.name, k, scene_info=record.to_dict())
    timing["write"] = time.perf_counter() - t0
    return outcome


def generate(spec: str, out: str | Path, config: GenerateConfig | None = None,
             progress: Callable[[SceneOutcome], None] | None = None, **run_options) -> GenerateSummary:
    """Generate a dataset (or finish one): see :func:`jacquard.pipeline.run.generate_dataset`."""
    from jacquard.pipeline.run import generate_dataset

    return generate_dataset(spec, out, config, progress, **run_options)
