"""One scene of a dataset: settle → frame → ray cast → annotate → render → write.

Perfect depth and mask are ray cast from the exact geometry (``jacquard.raycast``): annotation uses
them and SGT reads them back, so labels and their re-simulation see the very same images. The
Blender render of the same scene gives the RGB image; its own depth and mask are only used to check
that it shows the object where the geometry is (a misaligned render fails the scene). Stereo depth
comes from the IR pair of the active-stereo rig (ray-cast by default, or rendered by Cycles) matched
by SGM. A scene that got no grasp is not rendered.

Each scene's randomness is derived from (seed, object id, scene index) alone, so a scene does not
depend on which other objects or scenes are generated, nor on their order or worker.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jacquard.annotate.annotate import annotate_scene
from jacquard.camera import Camera, jacquard_camera
from jacquard.config.generate import GenerateConfig
from jacquard.formats.jacquard import SCENE_FILES, scene_name, write_scene
from jacquard.framing import Framing, frame_pose, view_fit
from jacquard.objects.source import ObjectRef, prepare_object
from jacquard.objects.types import PreparedObject, as_objects
from jacquard.pipeline.outcome import SceneOutcome, outcome_from_scene_json
from jacquard.render.images import render_images
from jacquard.render.rerender import rerender_scene
from jacquard.scene import Scene, SceneRecord
from jacquard.seeds import derive_seed
from jacquard.sim.settle import ObjectPose, SettleResult, settle
from jacquard.store import StoredObject, put_object


def plane_texture(rng: np.random.Generator) -> dict:
    """Random rotation and offset of the table texture (used by the renderer)."""
    return {"rotation_deg": float(rng.uniform(0, 360)), "offset_m": rng.uniform(-0.5, 0.5, 2).tolist()}


def prepare_scene_object(ref: ObjectRef, config: GenerateConfig) -> PreparedObject:
    """An object as generation prepares it (its size and mass drawn from (seed, object); with
    framing, a size at which it could not be framed whole is redrawn)."""
    framing = config.framing
    fits_view = view_fit(jacquard_camera(config.resolution), framing) if framing.enabled else None
    return prepare_object(ref, derive_seed(config.seed, ref.name, "object"), config.objects,
                          fits_view=fits_view)


def settle_scene(obj: PreparedObject, k: int, config: GenerateConfig) -> tuple[int, SettleResult]:
    """Scene ``k`` of an object dropped and settled as generation does: (its settle seed, the result)."""
    seed = derive_seed(config.seed, obj.name, k, "settle")
    return seed, settle(obj, seed, config.physics, config.settle)


def frame_scene(obj: PreparedObject, k: int, pose: ObjectPose, config: GenerateConfig) -> Framing | None:
    """Scene ``k``'s settled pose framed as real Jacquard's (None with framing off), from its own seed."""
    if not config.framing.enabled:
        return None
    rng = np.random.default_rng(derive_seed(config.seed, obj.name, k, "framing"))
    return frame_pose(obj, pose, jacquard_camera(config.resolution), config.framing, rng)


def scene_at_rest(obj: PreparedObject, pose: ObjectPose, config: GenerateConfig) -> Scene:
    """The settled scene as generation sees it: the object at ``pose``, the Jacquard camera at the
    configured resolution, the configured simulation."""
    return Scene(obj, pose, jacquard_camera(config.resolution), config.physics, config.gripper, config.trial)


def make_scene_record(obj: PreparedObject, k: int, pose: ObjectPose, camera: Camera, config: GenerateConfig,
                      seeds: dict[str, int], stored: StoredObject, **fields: Any) -> SceneRecord:
    """The record of scene ``k`` of ``obj`` (stored at ``stored``) settled at ``pose``, with its
    seeded table texture.

    ``fields`` adds what only some callers have (annotation settings, grasps, stats).
    """
    return record_of(obj.name, k, [obj], [pose], camera, config, seeds, [stored], **fields)


def record_of(folder: str, k: int, objects: Sequence[PreparedObject], poses: Sequence[ObjectPose],
              camera: Camera, config: GenerateConfig, seeds: dict[str, int], stored: Sequence[StoredObject],
              **fields: Any) -> SceneRecord:
    """The record of scene ``k`` named by ``folder`` (the object's id, or the clutter folder), its
    objects (stored at ``stored``) at ``poses``, with its table texture seeded by that name."""
    texture_rng = np.random.default_rng(derive_seed(config.seed, folder, k, "texture"))
    entries = [SceneRecord.object_entry(o, config.objects, s) for o, s in zip(objects, stored, strict=True)]
    return SceneRecord(name=scene_name(k, folder), objects=entries, poses=list(poses), camera=camera,
                       physics=config.physics, gripper=config.gripper, trial=config.trial,
                       settle=config.settle, plane_texture=plane_texture(texture_rng), seeds=seeds, **fields)


def object_size_record(obj: PreparedObject) -> dict:
    """The object's drawn size and how thin it is somewhere, for the manifest and the yield figures."""
    return {**obj.extra.get("size", {}), "graspable_width_m": obj.extra.get("graspable_width_m")}


def generate_scene(obj: PreparedObject, k: int, out: Path, config: GenerateConfig) -> SceneOutcome:
    """Settle, ray-cast, annotate and write one scene (only when it has grasps)."""
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    settle_seed, settled = settle_scene(obj, k, config)
    result = settled.require()
    timing["settle"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    framing = frame_scene(obj, k, result.pose, config)
    timing["frame"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    scene = scene_at_rest(obj, result.pose if framing is None else framing.pose, config)
    scene.depth  # noqa: B018  (ray cast now, timed as its own stage)
    timing["raycast"] = time.perf_counter() - t0

    seeds = {"global": config.seed, "settle": settle_seed}
    return label_and_write(scene, obj.name, k, out, config, timing, seeds, object_size_record(obj),
                           framing=None if framing is None else framing.record(), settling=result.to_dict())


def label_and_write(scene: Scene, folder: str, k: int, out: Path, config: GenerateConfig,
                    timing: dict[str, float], seeds: dict[str, int], size: dict,
                    **fields: Any) -> SceneOutcome:
    """Annotate a settled scene (named by ``folder`` and ``k``) and, when it got grasps, store its
    objects, render it if the settings ask, and write it; ``fields`` go into its record."""
    t0 = time.perf_counter()
    seeds = {**seeds, "annotate": derive_seed(config.seed, folder, k, "annotate")}
    ann = annotate_scene(scene, np.random.default_rng(seeds["annotate"]), config.annotation)
    timing["annotate"] = time.perf_counter() - t0
    outcome = SceneOutcome(folder, k, "ok" if ann.grasps else "no_grasps", len(ann.grasps),
                           ann.stats["positions"], timing, stats=ann.stats, size=size)
    if not ann.grasps:
        outcome.error = "no successful grasp"
        return outcome

    # The objects go into the dataset's store before any scene names them (each once).
    t0 = time.perf_counter()
    stored_by_id = {id(obj): put_object(out, obj) for obj in scene.objects}
    timing["store"] = time.perf_counter() - t0
    stored = [stored_by_id[id(obj)] for obj in scene.objects]
    clutter = config.clutter.enabled
    scene.record = record_of(folder, k, scene.objects, scene.poses, scene.camera, config, seeds, stored,
                             annotation=config.annotation.model_dump(mode="json"), grasps=ann.pose_records(),
                             stats=ann.stats, clutter=clutter, **fields)
    images: dict[str, np.ndarray] = {}
    if config.render.enabled:
        images = render_images(scene, config.render, timing)
    t0 = time.perf_counter()
    # write_scene writes grasps.txt last: the scene becomes visible only once complete.
    write_scene(out, folder, k, perfect_depth=scene.depth, mask=scene.mask, grasps=ann.grasps,
                instances=scene.instances if clutter else None, scene_info=scene.record.to_dict(), **images)
    timing["write"] = time.perf_counter() - t0
    return outcome


def render_scene(obj: PreparedObject | tuple[PreparedObject, ...], k: int, out: Path, config: GenerateConfig,
                 folder: str | None = None) -> SceneOutcome:
    """Add RGB and stereo depth to scene ``k`` (of ``obj``, or of the objects of the cluttered scene
    in ``folder``), labelled in ``out`` by a geometry-only run.

    What a geometry-only dataset generated again with rendering on does to its existing scenes:
    the in-place path of ``jacquard render`` (:func:`jacquard.render.rerender.rerender_scene`) with
    this run's objects and render settings; grasps, depth, mask and scene.json stay as they are.
    """
    folder = folder or as_objects(obj)[0].name
    scene_json = out / folder / f"{scene_name(k, folder)}_{SCENE_FILES['scene']}"
    timing: dict[str, float] = {}
    rerender_scene(scene_json, config.render, obj=obj, timing=timing)
    return outcome_from_scene_json(folder, k, scene_json, seconds=timing)
