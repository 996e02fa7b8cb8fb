"""Pinhole camera: world ↔ camera ↔ pixel, depth images ↔ point clouds, normals from depth.

Conventions (the same everywhere in jacquard):

* World frame: the table plane is ``z = 0``, ``z`` points up, lengths in metres.
* Camera frame: OpenCV style, ``x`` right, ``y`` down, ``z`` forward along the optical axis.
* Pixels: ``u`` column, ``v`` row, pixel centres at integer coordinates, so the centre of a
  1024-px image is at 511.5.
* Depth images hold *planar* z-depth (the camera-frame ``z`` of the surface seen), as real Jacquard does.

The default camera (:func:`jacquard_camera`) reproduces the geometry of the real Jacquard dataset. Its
values were fitted on the real samples (see ``tests/test_camera_fit.py``, which re-derives them):

* focal length: median over all 1,293 grasp positions of ``jaw_px(2 cm) · z / 0.02 m`` where ``z`` is
  the perfect depth at the grasp centre → 1900 px;
* distance and pitch: for a plane seen by a camera without roll, ``1 / z`` is linear in the row ``v``:
  ``1/z = 1/D + tan(pitch) / (D f) · (v - cy)``. A least-squares line through the background's
  ``1/z`` gives ``D = 1.49997 m`` (optical centre to plane along the optical axis) and
  ``pitch = 9.944°``. With these values the model reproduces the samples' background depth to
  within 0.1 mm on every pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Fitted on ../shared/jacquard-samples; re-derived by tests/test_camera_fit.py.
JACQUARD_FOCAL_PX = 1900.0
JACQUARD_DISTANCE_M = 1.49997
JACQUARD_PITCH_DEG = 9.944
JACQUARD_RESOLUTION = 1024


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``cx, cy`` default to the image centre."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def centred(cls, width: int, height: int, focal_px: float) -> Intrinsics:
        return cls(width, height, focal_px, focal_px, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same field of view at another resolution (pixel centres stay consistent)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            width,
            height,
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
        )


def _look_at_rotation(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world rotation whose columns are the camera x (right), y (down), z (forward) axes."""
    forward = target - position
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("camera 'up' is parallel to the viewing direction")
    right = right / np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera placed in the world.

    ``rotation`` maps camera-frame vectors to world-frame vectors (columns = camera axes in world);
    ``position`` is the optical centre in world coordinates.
    """

    intrinsics: Intrinsics
    rotation: np.ndarray = field(repr=False)
    position: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotation", np.asarray(self.rotation, dtype=float).reshape(3, 3))
        object.__setattr__(self, "position", np.asarray(self.position, dtype=float).reshape(3))

    @classmethod
    def look_at(
        cls,
        intrinsics: Intrinsics,
        position: np.ndarray,
        target: np.ndarray = (0.0, 0.0, 0.0),
        up: np.ndarray = (0.0, 0.0, 1.0),
    ) -> Camera:
        position = np.asarray(position, dtype=float)
        rotation = _look_at_rotation(position, np.asarray(target, dtype=float), np.asarray(up, dtype=float))
        return cls(intrinsics, rotation, position)

    # --- sizes -----------------------------------------------------------------------------------
    @property
    def width(self) -> int:
        return self.intrinsics.width

    @property
    def height(self) -> int:
        return self.intrinsics.height

    def with_resolution(self, width: int, height: int | None = None) -> Camera:
        height = width if height is None else height
        return Camera(self.intrinsics.scaled(width, height), self.rotation, self.position)

    # --- transforms ------------------------------------------------------------------------------
    @property
    def world_to_camera(self) -> np.ndarray:
        """4×4 homogeneous transform from world to camera coordinates."""
        t = np.eye(4)
        t[:3, :3] = self.rotation.T
        t[:3, 3] = -self.rotation.T @ self.position
        return t

    @property
    def camera_to_world(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.position
        return t

    def world_to_cam(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=float)
        return (points - self.position) @ self.rotation

    def cam_to_world(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=float)
        return points @ self.rotation.T + self.position

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points (…, 3) → pixel coordinates (…, 2) and planar depth (…)."""
        pc = self.world_to_cam(points_world)
        k = self.intrinsics
        z = pc[..., 2]
        uv = np.stack([k.fx * pc[..., 0] / z + k.cx, k.fy * pc[..., 1] / z + k.cy], axis=-1)
        return uv, z

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Camera-frame ray directions with z = 1 for pixel coordinates (…, 2)."""
        uv = np.asarray(uv, dtype=float)
        k = self.intrinsics
        return np.stack(
            [(uv[..., 0] - k.cx) / k.fx, (uv[..., 1] - k.cy) / k.fy, np.ones(uv.shape[:-1])], axis=-1
        )

    def unproject(self, uv: np.ndarray, depth: np.ndarray | float) -> np.ndarray:
        """Pixel coordinates (…, 2) with planar depth (…) → world points (…, 3)."""
        pc = self.rays(uv) * np.asarray(depth, dtype=float)[..., None]
        return self.cam_to_world(pc)

    def pixel_grid(self) -> np.ndarray:
        """(H, W, 2) array of (u, v) pixel-centre coordinates."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(float)
        return np.stack([u, v], axis=-1)

    # --- depth images ----------------------------------------------------------------------------
    def _check_depth(self, depth: np.ndarray) -> np.ndarray:
        depth = np.asarray(depth, dtype=float)
        if depth.shape != (self.height, self.width):
            raise ValueError(f"depth image is {depth.shape}, camera is {(self.height, self.width)}")
        return depth

    def depth_to_points(self, depth: np.ndarray, frame: str = "world") -> np.ndarray:
        """Planar depth image (H, W) → point cloud (H, W, 3) in the world or camera frame.

        Pixels with non-positive or non-finite depth (for example stereo's -1.0) become NaN.
        """
        depth = self._check_depth(depth)
        valid = np.isfinite(depth) & (depth > 0)
        pc = self.rays(self.pixel_grid()) * np.where(valid, depth, np.nan)[..., None]
        if frame == "camera":
            return pc
        if frame != "world":
            raise ValueError(f"frame must be 'world' or 'camera', not {frame!r}")
        return self.cam_to_world(pc)

    def normals_from_depth(self, depth: np.ndarray, frame: str = "world") -> np.ndarray:
        """Unit surface normals (H, W, 3) from a depth image, oriented towards the camera.

        Central differences of the back-projected points (one-sided at borders and beside invalid
        pixels); NaN where no neighbour pair is valid.
        """
        pts = self.depth_to_points(depth, frame="camera")
        du = _central_difference(pts, axis=1)
        dv = _central_difference(pts, axis=0)
        n = np.cross(du, dv)
        norm = np.linalg.norm(n, axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            n = n / norm
        # Orient towards the camera: normal · (point → camera) > 0, i.e. n · (-p) > 0.
        flip = np.einsum("...i,...i->...", n, pts) > 0
        n[flip] *= -1
        if frame == "camera":
            return n
        return n @ self.rotation.T

    def plane_depth(self, plane_height: float = 0.0) -> np.ndarray:
        """Planar depth image of the horizontal plane ``z = plane_height`` (inf where not seen)."""
        d = self.rays(self.pixel_grid()) @ self.rotation.T  # world directions per pixel (z_cam = 1)
        with np.errstate(divide="ignore"):
            t = (plane_height - self.position[2]) / d[..., 2]
        return np.where(t > 0, t, np.inf)

    # --- serialisation ---------------------------------------------------------------------------
    def to_dict(self) -> dict:
        k = self.intrinsics
        return {
            "width": k.width,
            "height": k.height,
            "fx": k.fx,
            "fy": k.fy,
            "cx": k.cx,
            "cy": k.cy,
            "rotation": self.rotation.tolist(),
            "position": self.position.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        k = Intrinsics(int(d["width"]), int(d["height"]), d["fx"], d["fy"], d["cx"], d["cy"])
        return cls(k, np.array(d["rotation"]), np.array(d["position"]))


def _central_difference(a: np.ndarray, axis: int) -> np.ndarray:
    """Derivative along ``axis``; falls back to one-sided differences where a neighbour is NaN."""
    fwd = np.full_like(a, np.nan)
    bwd = np.full_like(a, np.nan)
    sl = [slice(None)] * a.ndim
    sl_lo, sl_hi = list(sl), list(sl)
    sl_lo[axis], sl_hi[axis] = slice(0, -1), slice(1, None)
    diff = a[tuple(sl_hi)] - a[tuple(sl_lo)]
    fwd[tuple(sl_lo)] = diff
    bwd[tuple(sl_hi)] = diff
    central = 0.5 * (fwd + bwd)
    return np.where(np.isnan(central), np.where(np.isnan(fwd), bwd, fwd), central)


def jacquard_camera(
    resolution: int = JACQUARD_RESOLUTION,
    focal_px: float = JACQUARD_FOCAL_PX,
    distance: float = JACQUARD_DISTANCE_M,
    pitch_deg: float = JACQUARD_PITCH_DEG,
    target: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Camera:
    """The camera of the real Jacquard dataset, optionally at another resolution.

    The optical axis meets the plane at ``target`` after ``distance`` metres, tilted ``pitch_deg``
    from the vertical. Image right is world +x; image up leans towards world +y, so the top of
    the image sees farther than the bottom, as in the samples. ``focal_px`` is given for 1024 px
    and scaled with the resolution.
    """
    pitch = math.radians(pitch_deg)
    t = np.asarray(target, dtype=float)
    position = t + distance * np.array([0.0, -math.sin(pitch), math.cos(pitch)])
    k = Intrinsics.centred(JACQUARD_RESOLUTION, JACQUARD_RESOLUTION, focal_px)
    if resolution != JACQUARD_RESOLUTION:
        k = k.scaled(resolution, resolution)
    # `up` = world +y keeps image-x = world +x and makes image-up point away from the camera.
    return Camera.look_at(k, position, t, up=np.array([0.0, 1.0, 0.0]))
