"""One scene of several objects: drop them one after another → check the view → ray cast → annotate → write.

The objects (drawn per scene by :func:`jacquard.pipeline.jobs.clutter_objects`, each prepared and
sized as for a scene of its own) fall one after another over a disc around the optical axis
(``clutter.drop_xy_radius``), each coming to rest with those already down
(:func:`jacquard.sim.settle.settle_objects`). Every object must come to rest wholly in view,
``framing.margin`` inside the border. A pile that did not is slid in the table plane as a whole
(which changes nothing physical: the table is an infinite uniform plane) to put the middle of its
footprint under the optical axis, and kept if that frames it; a drop still out of view, or one that
did not come to rest, is made again with new poses, at most ``clutter.redraws`` times. The record
counts the redraws and says how far the pile was slid (``settling.shift_m``).

Everything after settling is the single-object path (:func:`jacquard.pipeline.stages.label_and_write`):
the union of the objects is the mask, ``_instances.png`` says which object each pixel shows, and the
trials run with every object in the simulation.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from jacquard.camera import Camera, jacquard_camera
from jacquard.config.generate import GenerateConfig
from jacquard.framing import in_view
from jacquard.objects.types import PreparedObject
from jacquard.pipeline.jobs import CLUTTER_FOLDER
from jacquard.pipeline.outcome import SceneOutcome
from jacquard.pipeline.stages import label_and_write
from jacquard.scene import Scene
from jacquard.seeds import derive_seed
from jacquard.sim.settle import ObjectPose, PileResult, SettleError, settle_objects


def wholly_in_view(objects: Sequence[PreparedObject], pile: PileResult, camera: Camera,
                   margin: float) -> bool:
    """Does every object, at its settled pose, project ``margin`` of the image size inside the border?"""
    return all(in_view(camera, o.mesh_vertices @ p.rotation.T + p.position, margin)
               for o, p in zip(objects, pile.poses, strict=True))


def centred(objects: Sequence[PreparedObject], pile: PileResult) -> tuple[PileResult, np.ndarray]:
    """The pile slid in the table plane so that the middle of its footprint (the box around its
    vertices) lies on the optical axis's foot, the world origin: (moved pile, the shift in m)."""
    points = np.concatenate([o.mesh_vertices @ p.rotation.T + p.position
                             for o, p in zip(objects, pile.poses, strict=True)])
    shift = np.zeros(3)
    shift[:2] = -(points[:, :2].min(axis=0) + points[:, :2].max(axis=0)) / 2
    poses = tuple(ObjectPose(p.position + shift, p.quaternion) for p in pile.poses)
    return replace(pile, poses=poses), shift[:2]


def settle_clutter(objects: Sequence[PreparedObject], k: int, config: GenerateConfig
                   ) -> tuple[PileResult, list[int], int, list[float]]:
    """Cluttered scene ``k``'s objects at rest wholly in view: (the pile, its drop seeds, redraws,
    the shift that framed it, m).

    Raises :class:`SettleError` when no drop of ``1 + clutter.redraws`` came to rest in view."""
    camera = jacquard_camera(config.resolution)
    why = ""
    for attempt in range(config.clutter.redraws + 1):
        seeds = [derive_seed(config.seed, CLUTTER_FOLDER, k, attempt, i, "settle")
                 for i in range(len(objects))]
        pile = settle_objects(objects, seeds, config.physics, config.settle, config.clutter.drop_xy_radius)
        if not pile.settled:
            why = f"did not come to rest ({pile.reason})"
            continue
        if wholly_in_view(objects, pile, camera, config.framing.margin):
            return pile, seeds, attempt, [0.0, 0.0]
        moved, shift = centred(objects, pile)
        if wholly_in_view(objects, moved, camera, config.framing.margin):
            return moved, seeds, attempt, shift.tolist()
        why = "came to rest wider than the view"
    names = ", ".join(o.name for o in objects)
    raise SettleError(f"the objects of scene {k} ({names}) {why} in each of "
                      f"{config.clutter.redraws + 1} drops")


def generate_clutter_scene(objects: Sequence[PreparedObject], k: int, out: Path,
                           config: GenerateConfig) -> SceneOutcome:
    """Settle, ray-cast, annotate and write one scene of several objects (only when it has grasps)."""
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    pile, seeds, redraws, shift = settle_clutter(objects, k, config)
    timing["settle"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    scene = Scene(tuple(objects), pile.poses, jacquard_camera(config.resolution), config.physics,
                  config.gripper, config.trial)
    scene.depth  # noqa: B018  (ray cast now, timed as its own stage)
    timing["raycast"] = time.perf_counter() - t0
    settling = {**pile.to_dict(), "seeds": seeds, "redraws": redraws, "shift_m": shift}
    return label_and_write(scene, CLUTTER_FOLDER, k, Path(out), config, timing, {"global": config.seed}, {},
                           settling=settling)
