"""Framing a settled scene as real Jacquard frames it: the object whole, near the centre of the image.

Real Jacquard's objects lie wholly inside the image, their mask's centroid a little right of the
centre: over the 48 samples the centroid sits at ``dx = +5.40% ± 0.96%`` of the image width and
``dy = −1.08% ± 2.41%`` of its height from the centre (mean ± standard deviation; no sample touches
the border, the nearest is 61 px from it). An object dropped on our table rolls where it rolls, so
after settling it is moved in the table plane, which changes nothing physical (the table is an
infinite uniform plane and its texture is drawn per scene anyway): :func:`frame_pose` draws a target
offset from those two normal laws and slides the object so that its mask's centroid lands there.
Where that would push a part of it out of the view (all its vertices must project at least
``margin`` of the image size inside the border), the offset is shortened towards the centre, and
the share kept is recorded.

An object too large to be framed whole never gets that far: its size is redrawn from the size law
(:func:`view_fit`, the size draw's ``fits_view``). Everything downstream (candidates, trials,
renders, SGT) reads the framed pose from ``scene.json``, whose ``framing`` records the shift; a
record without one was made before framing existed and is read as it was made.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from jacquard.camera import Camera
from jacquard.config.sim import FramingConfig
from jacquard.grasp import DOWN, ray_on_plane
from jacquard.masks import image_offset
from jacquard.objects.mesh import ObjectError
from jacquard.objects.types import PreparedObject
from jacquard.raycast import MeshRaycaster
from jacquard.sim.settle import ObjectPose

LOOK_PX = 128  # width of the low-resolution ray cast that locates the mask's centroid
SHRINK_STEPS = 12  # bisection steps on the share of the drawn offset that keeps the object in view


@dataclass(frozen=True)
class Framing:
    """Where a settled object was moved to be framed (recorded in ``scene.json`` as ``framing``).

    ``target``: the drawn centroid offset (fractions of the image width and height from its centre);
    ``kept``: the share of it applied (1 unless the object would have left the view);
    ``shift_m``: the move in the table plane (world x, y); ``pose``: the framed pose.
    """

    pose: ObjectPose
    shift_m: tuple[float, float]
    target: tuple[float, float]
    kept: float

    def record(self) -> dict[str, Any]:
        return {"shift_m": list(self.shift_m), "target_offset": list(self.target), "kept": self.kept}


def in_view(camera: Camera, points: np.ndarray, margin: float | np.ndarray) -> bool:
    """Do all world ``points`` project in front of the camera, at least ``margin`` × the image size
    inside its border (one share, or one per axis x, y)? (A mesh whose vertices all do lies wholly
    in view: the image is convex.)"""
    uv, z = camera.project(points)
    size = np.array([camera.width, camera.height], dtype=float)
    lo = np.broadcast_to(np.asarray(margin, dtype=float), (2,)) * size
    return bool(np.all(z > 0) and np.all(uv >= lo) and np.all(uv <= size - 1 - lo))


def _point_at_height(camera: Camera, uv: np.ndarray, height: float) -> np.ndarray | None:
    """Where the camera ray of pixel ``uv`` meets the horizontal plane ``z = height``."""
    return ray_on_plane(camera, np.asarray(uv, dtype=float), np.array([0.0, 0.0, height]), DOWN)


def frame_pose(obj: PreparedObject, pose: ObjectPose, camera: Camera, config: FramingConfig,
               rng: np.random.Generator, raycaster: MeshRaycaster | None = None) -> Framing:
    """The settled ``pose`` moved in the table plane so that the object's mask centroid lands at an
    offset drawn from ``config`` (see the module docstring), shortened where the object would leave
    the view. Raises :class:`~jacquard.objects.mesh.ObjectError` where no move frames it whole (an object
    larger than the view: the size draw's view fit keeps those out)."""
    target = rng.normal(config.offset_mean, config.offset_std)
    raycaster = raycaster or MeshRaycaster(obj.mesh_vertices, obj.mesh_faces)
    size = np.array([camera.width, camera.height], dtype=float)
    centre = (size - 1) / 2
    vertices = obj.mesh_vertices @ pose.rotation.T + pose.position

    def aim(moved: np.ndarray) -> Callable[[np.ndarray], np.ndarray | None]:
        """The move (from the settled pose) that puts the mask centroid at an offset, as seen with the
        object moved by ``moved``. The visible surface's mean point stands for the object; its
        projection is off the mask's centroid by an amount the move keeps."""
        anchor, lag = _locate(raycaster, camera, ObjectPose(pose.position + moved, pose.quaternion))

        def shift_for(offset: np.ndarray) -> np.ndarray | None:
            goal = _point_at_height(camera, centre + offset * size - lag, float(anchor[2]))
            return None if goal is None else moved + [goal[0] - anchor[0], goal[1] - anchor[1], 0.0]

        return shift_for

    # Twice: an object cut by the border as it settled shows only part of itself the first time.
    first = aim(np.zeros(3))(target)
    shift_for = aim(np.zeros(3) if first is None else first)

    def fits(shift: np.ndarray | None) -> bool:
        return shift is not None and in_view(camera, vertices + shift, config.margin)

    kept, shift = 1.0, shift_for(target)
    if not fits(shift):
        lo, hi = 0.0, 1.0
        if not fits(shift_for(target * lo)):
            raise ObjectError(obj.source, f"larger than the camera's view at its size "
                                          f"({obj.extra.get('longest_side', float('nan')):.3f} m): "
                                          "no move in the table plane frames it whole")
        for _ in range(SHRINK_STEPS):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if fits(shift_for(target * mid)) else (lo, mid)
        kept, shift = lo, shift_for(target * lo)
    assert shift is not None
    framed = ObjectPose(pose.position + shift, pose.quaternion)
    return Framing(framed, (float(shift[0]), float(shift[1])), (float(target[0]), float(target[1])),
                   float(kept))


def _locate(raycaster: MeshRaycaster, camera: Camera, pose: ObjectPose) -> tuple[np.ndarray, np.ndarray]:
    """The mean visible point of the object at ``pose`` (world) and the offset, in ``camera`` pixels,
    from its projection to the mask's centroid, from a low-resolution ray cast (the centre of mass
    and no offset where it is out of view)."""
    look = camera.with_resolution(LOOK_PX, max(1, round(LOOK_PX * camera.height / camera.width)))
    depth, mask = raycaster.render(look, (pose.position, pose.quaternion), plane_height=None)
    if not mask.any():
        return pose.position.copy(), np.zeros(2)
    anchor = look.depth_to_points(np.where(mask, depth, np.nan))[mask].mean(axis=0)
    size = np.array([camera.width, camera.height], dtype=float)
    seen = np.array(image_offset(mask)) * size + (size - 1) / 2  # in the camera's pixels
    return anchor, seen - camera.project(anchor)[0]


def view_fit(camera: Camera, config: FramingConfig, samples: int = 90) -> Callable[[float, float], bool]:
    """``fits(footprint, height)``: may an object of this footprint diagonal and height (m) be framed
    whole by ``camera``?

    Its size is drawn before it settles, so the test takes the pose it most often settles in: on its
    flattest side, any way round, inside the upright cylinder of that diameter and height. The
    cylinder stands where the optical axis meets the table and must project ``margin`` plus the mean
    offset inside each border, so any yaw fits at the centre and most at the drawn offset. The size
    draw redraws a size that does not fit (``prepare_object``'s ``fits_view``); a scene whose object
    still cannot be framed (it settled on end) fails with a message, never cut off.
    """
    ring = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    circle = np.stack([np.cos(ring), np.sin(ring), np.zeros_like(ring)], axis=1)
    ground = _point_at_height(camera, (np.array([camera.width, camera.height], float) - 1) / 2, 0.0)
    assert ground is not None
    room = config.margin + np.abs(np.asarray(config.offset_mean, dtype=float))

    def fits(footprint: float, height: float) -> bool:
        rims = [ground + circle * footprint / 2, ground + circle * footprint / 2 + [0.0, 0.0, height]]
        return in_view(camera, np.concatenate(rims), room)

    return fits
