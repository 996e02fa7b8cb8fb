"""A labelled scene's rendered images: Blender RGB checked against the geometry, and stereo depth.

Generation and ``jacquard render`` both make a scene's images here, with one long-lived Blender per
process (:func:`shared_renderer`).
"""

from __future__ import annotations

import time

import numpy as np

from jacquard.config.render import RenderConfig, RenderSettings
from jacquard.render.blender import BlenderRenderer, RenderError
from jacquard.render.stereo import render_stereo_depth
from jacquard.scene import Scene

_renderer = None


def shared_renderer(config: RenderConfig):
    """This process's long-lived Blender, recreated when the render settings change or another
    renderer of this process closed it."""
    global _renderer
    if _renderer is None or _renderer.closed or _renderer.config != config:
        _renderer = BlenderRenderer(config)
    return _renderer


def render_images(scene: Scene, settings: RenderSettings, timing: dict[str, float]) -> dict[str, np.ndarray]:
    """RGB from Blender (checked against the scene's ray-cast mask) and stereo depth, as write_scene
    parts. The scene needs its record (what the renderer reads)."""
    if scene.record is None:
        raise ValueError("render_images: the scene has no record yet")
    record, objects, mask = scene.record, scene.objects, scene.mask
    renderer = shared_renderer(settings.blender)
    t0 = time.perf_counter()
    result = renderer.render(record, objects)
    timing["render_rgb"] = time.perf_counter() - t0
    union = np.logical_or(result.mask, mask).sum()
    iou = np.logical_and(result.mask, mask).sum() / union if union else 1.0
    if iou < settings.min_mask_iou:
        raise RenderError(record.name, f"the render's object mask overlaps the geometry's by IoU {iou:.3f} "
                                       f"< {settings.min_mask_iou}")
    t0 = time.perf_counter()
    ir = "raycast" if settings.ir == "raycast" else (
        lambda rec, o, stereo: renderer.render_ir_pair(rec, o, stereo))
    stereo = render_stereo_depth(record, objects, settings.stereo, ir,
                                 raycaster=None if scene.cluttered else scene.raycaster)
    timing["stereo"] = time.perf_counter() - t0
    return {"rgb": result.rgb, "stereo_depth": stereo}
