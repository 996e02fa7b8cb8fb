"""Re-render existing scenes from their ``scene.json`` (``jacquard render``).

The object comes from the dataset's object store (a version-1 scene: from its original source);
a scene written into another root takes its store entry along.

At the scene's own resolution only the RGB image and stereo depth are rewritten in place (or the
whole scene is written into another root). At another resolution a complete scene is written into
another root: perfect depth and mask ray cast again, grasp rectangles rescaled, the scene record's
camera changed accordingly; the 3D grasps
and every simulation setting stay as they were. SGT runs on such a scene, but its labels were found
at the original resolution: a rescaled rectangle lands on a slightly different depth pixel, so a
marginal grasp may not succeed again bit for bit.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from jacquard.errors import DataError
from jacquard.formats.jacquard import open_scene, write_scene
from jacquard.grasp import Grasp
from jacquard.objects.types import PreparedObject
from jacquard.render.images import render_images
from jacquard.scene import Scene, SceneRecord
from jacquard.store import copy_object


def rerender_scene(scene_json: str | Path, settings, out_root: str | Path | None = None,
                   resolution: int | None = None, *,
                   obj: PreparedObject | tuple[PreparedObject, ...] | None = None,
                   timing: dict[str, float] | None = None) -> Path:
    """Render one scene again; returns the prefix of the written scene. ``settings``: RenderSettings.

    ``obj`` is the scene's object (or objects) when the caller has it prepared already (generation
    completing a geometry-only dataset); else it is rebuilt from the scene record. ``timing`` receives the
    seconds of the render stages.
    """

    files = open_scene(scene_json)
    record = SceneRecord.from_dict(files.scene_info, str(files.path("scene")))
    source_root = files.folder.parent
    if obj is None:
        obj = record.rebuild_objects(source_root, str(files.path("scene")))
    width = record.camera.width
    resolution = resolution or width
    same_size = resolution == width
    if not same_size and out_root is None:
        raise DataError(files.path("scene"), f"rendering at {resolution} px instead of {width} px "
                                             "changes every file: give an output root (--out)")
    root = Path(out_root) if out_root is not None else source_root
    if same_size:
        scene = Scene.from_record(record, obj, files.perfect_depth, files.mask)
        grasps = files.grasps
    else:
        record = replace(record, camera=record.camera.with_resolution(resolution))
        scene = Scene.from_record(record, obj)  # depth and mask ray cast at the new resolution
        factor = resolution / width
        grasps = [Grasp(*np.round(g.resized(factor).as_tuple(), 5)) for g in files.grasps]
    images = render_images(scene, settings, {} if timing is None else timing)
    if same_size and root.resolve() == files.folder.parent.resolve():  # in place: the rest is unchanged
        return write_scene(root, files.obj_id, files.k, **images).prefix
    instances = scene.instances if record.clutter else None
    for stored in record.stored_objects:  # the other root gets the objects too: it stays self-contained
        copy_object(source_root, stored, root)
    written = write_scene(root, files.obj_id, files.k, perfect_depth=scene.depth, mask=scene.mask,
                          grasps=grasps, instances=instances,
                          scene_info=json.loads(json.dumps(record.to_dict())), **images)
    return written.prefix
