"""The IR stereo pair by ray casting: the fast alternative to rendering it with Cycles.

Each IR pixel sees the first surface along its ray (the posed object mesh, or the table plane). The
surface is lit by the dot projector as a Lambertian reflector in the units Cycles uses for a spot
light with an image texture (radiant intensity ``power / 4π`` times the pattern value), so both
renderers give the same brightness for the same :class:`~jacquard.render.rig.StereoConfig`::

    value = albedo · (pattern(p) · power / (4π²) · cos θ / r² · lit(p) + ambient) + noise

``pattern(p)`` is the pattern sampled bilinearly where ``p`` projects into the projector image,
``θ`` the angle between the surface normal and the direction to the projector, ``r`` the distance to
it, ``lit(p)`` zero where a shadow ray from ``p`` to the projector hits the object first. The noise is
Gaussian, seeded, added per sensor pixel after supersampling; values are clipped to [0, 1].

Speed: the plane is intersected analytically; object rays are cast (Embree) only inside the
object's bounding rectangle in each view, and shadow rays only for points whose projector-image
position falls inside the object's rectangle in the projector image, since no other point can be
shadowed by it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from jacquard.camera import Camera
from jacquard.config.render import StereoConfig
from jacquard.raycast import MeshRaycaster, pose_matrix
from jacquard.render.rig import dot_pattern, ir_cameras, projector_intrinsics, projector_pose

Pose = np.ndarray | tuple[np.ndarray, np.ndarray] | None
_SHADOW_EPS_M = 2e-4  # shadow-ray origins leave the surface by this much (Embree works in float32)
_PATTERNS: dict[tuple, np.ndarray] = {}


def projector_pattern(config: StereoConfig, seed: int = 0) -> np.ndarray:
    """:func:`~jacquard.render.rig.dot_pattern`, cached: drawing it costs ~0.4 s and it rarely changes."""
    key = (config.pattern_resolution, config.dots, config.dot_radius_px, config.pattern_seed(seed))
    if key not in _PATTERNS:
        if len(_PATTERNS) >= 4:
            _PATTERNS.pop(next(iter(_PATTERNS)))
        pattern = dot_pattern(config, seed)
        pattern.setflags(write=False)
        _PATTERNS[key] = pattern
    return _PATTERNS[key]


def first_hits(
    raycaster: MeshRaycaster, origins: np.ndarray, directions: np.ndarray, transform: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """First hit of world rays ``origins + t · directions`` on the mesh placed by ``transform``.

    Returns ``t`` (in units of each direction's length, ``inf`` where missed) and the triangle index
    (-1 where missed), as :meth:`MeshRaycaster.intersect` does in the object's frame.
    """
    rotation, translation = transform[:3, :3], transform[:3, 3]
    o = (np.asarray(origins, float) - translation) @ rotation  # world → object frame
    d = np.asarray(directions, float) @ rotation
    return raycaster.intersect(o, d)


@dataclass(frozen=True)
class Projector:
    """The dot projector: a pinhole light source that casts ``pattern`` (y down, as images)."""

    camera: Camera  # its pose and intrinsics over the pattern image
    pattern: np.ndarray
    power_w: float

    @classmethod
    def from_rig(cls, rgb_camera: Camera, config: StereoConfig, seed: int = 0) -> Projector:
        position, rotation = projector_pose(rgb_camera, config)
        camera = Camera(projector_intrinsics(config), rotation, position)
        return cls(camera, projector_pattern(config, seed), config.projector_power_w)

    def seen_by(self, camera: Camera) -> Projector:
        """This projector with its pattern box-filtered over the footprint of one of ``camera``'s pixels.

        With the rig's cameras and projector sharing one orientation, a camera pixel maps to a
        square of ``f_projector / f_camera`` pattern pixels wherever the surface is (up to the
        shear on steep surfaces), so filtering the pattern once integrates each pixel's area, as a
        sensor does, and one ray per pixel no longer aliases the dots.
        """
        width = self.camera.intrinsics.fx / camera.intrinsics.fx
        kernel = _box_kernel(width)
        if len(kernel) == 1:
            return self
        pattern = cv2.sepFilter2D(self.pattern, cv2.CV_32F, kernel, kernel, borderType=cv2.BORDER_CONSTANT)
        return Projector(self.camera, pattern, self.power_w)

    def irradiance(self, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Projected light ``pattern · power/(4π²) · cos θ / r²`` at (H, W, 3) world points, and the
        (H, W, 2) pattern-image coordinates of the points (used to find candidate shadows)."""
        uv, z = _project(self.camera, points)
        uv[~(z > 0)] = -1e6  # behind the projector: outside the pattern
        value = cv2.remap(self.pattern, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        to_light = (self.camera.position - points).astype(np.float32)
        r2 = np.einsum("...i,...i->...", to_light, to_light)
        cos = np.einsum("...i,...i->...", normals, to_light) / np.sqrt(r2)
        scale = self.power_w / (4.0 * math.pi**2)
        return value * np.maximum(cos, 0.0) * (scale / r2), uv


@dataclass
class _Surfaces:
    """What each ray of one view hits: world points, unit normals facing the viewer, albedo."""

    points: np.ndarray  # (H, W, 3) float32; the viewer's position where nothing is hit
    normals: np.ndarray  # (H, W, 3) float32; zero where nothing is hit
    albedo: np.ndarray  # (H, W) float32, 0 where nothing is hit


class IRScene:
    """The object (optional) at its pose on the table plane, as the IR renderer sees it."""

    def __init__(self, raycaster: MeshRaycaster | None = None, pose: Pose = None,
                 plane_height: float | None = 0.0, config: StereoConfig | None = None) -> None:
        config = config or StereoConfig()
        self.raycaster = raycaster
        self.transform = pose_matrix(pose)
        self.plane_height = plane_height
        self.plane_albedo = config.plane_albedo
        self.object_albedo = config.object_albedo
        if raycaster is not None:
            v = raycaster.mesh.vertices
            self.vertices = v @ self.transform[:3, :3].T + self.transform[:3, 3]

    def _object_rect(self, camera: Camera) -> tuple[slice, slice] | None:
        """Pixel rows and columns that can see the object (None: none can)."""
        if self.raycaster is None:
            return None
        uv, z = camera.project(self.vertices)
        if np.any(z <= 0):  # the object reaches behind the camera: its projection is unbounded
            return slice(0, camera.height), slice(0, camera.width)
        lo = np.maximum(np.floor(uv.min(axis=0)).astype(int) - 1, 0)
        hi = np.minimum(np.ceil(uv.max(axis=0)).astype(int) + 2, (camera.width, camera.height))
        if np.any(lo >= hi):
            return None
        return slice(lo[1], hi[1]), slice(lo[0], hi[0])

    def surfaces(self, camera: Camera) -> _Surfaces:
        h, w = camera.height, camera.width
        dirs = _world_directions(camera)  # z_cam = 1, so the ray parameter is planar depth
        normals = np.zeros((h, w, 3), np.float32)
        if self.plane_height is None:
            t = np.full((h, w), np.inf, np.float32)
            albedo = np.zeros((h, w), np.float32)
        else:
            with np.errstate(divide="ignore"):
                t = np.float32(self.plane_height - camera.position[2]) / dirs[..., 2]
            on_plane = t > 0
            t = np.where(on_plane, t, np.float32(np.inf))
            normals[..., 2] = on_plane
            albedo = on_plane * np.float32(self.plane_albedo)
        rect = self._object_rect(camera)
        if rect is not None:  # the views below write through into t, normals and albedo
            d = dirs[rect]
            to, tri = first_hits(self.raycaster, np.broadcast_to(camera.position, (d.size // 3, 3)),
                                 d.reshape(-1, 3), self.transform)
            to, tri = to.reshape(d.shape[:2]), tri.reshape(d.shape[:2])
            front = to < t[rect]
            n = self.raycaster.triangle_normals(tri[front]) @ self.transform[:3, :3].T
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            n[np.einsum("ij,ij->i", n, d[front]) > 0] *= -1  # face the viewer
            t[rect][front] = to[front]
            normals[rect][front] = n
            albedo[rect][front] = self.object_albedo
        t = np.where(np.isfinite(t), t, np.float32(0.0))
        points = camera.position.astype(np.float32) + dirs * t[..., None]
        return _Surfaces(points, normals, albedo)

    def shadowed(self, points: np.ndarray, normals: np.ndarray, candidates: np.ndarray,
                 light: np.ndarray) -> np.ndarray:
        """Which ``candidates`` (a mask over the points) see the object between them and ``light``."""
        out = np.zeros(candidates.shape, bool)
        if self.raycaster is None or not candidates.any():
            return out
        p = points[candidates].astype(float) + _SHADOW_EPS_M * normals[candidates]
        t, _ = first_hits(self.raycaster, p, light - p, self.transform)
        out[candidates] = t < 1.0  # the projector sits at t = 1
        return out

    def shadow_candidates(self, projector: Projector, uv: np.ndarray, lit: np.ndarray) -> np.ndarray:
        """Lit points whose pattern coordinates fall inside the object's rectangle in the projector."""
        rect = self._object_rect(projector.camera)
        if rect is None:
            return np.zeros(lit.shape, bool)
        rows, cols = rect
        u, v = uv[..., 0], uv[..., 1]
        return lit & (u >= cols.start - 1) & (u < cols.stop) & (v >= rows.start - 1) & (v < rows.stop)


def _box_kernel(width: float) -> np.ndarray:
    """Taps of a box filter ``width`` pixels wide (fractional end taps), summing to 1."""
    if width <= 1.0:
        return np.ones(1, np.float32)
    inner = 2 * math.ceil((width - 1.0) / 2.0) - 1  # odd count of whole taps inside the box
    edge = (width - inner) / 2.0
    taps = np.concatenate([[edge], np.ones(inner), [edge]]) if edge > 0 else np.ones(inner)
    return (taps / width).astype(np.float32)


def _world_directions(camera: Camera) -> np.ndarray:
    """(H, W, 3) float32 world ray directions with camera-frame z = 1, built by broadcasting."""
    k, r = camera.intrinsics, camera.rotation.astype(np.float32)
    x = ((np.arange(k.width, dtype=np.float32) - np.float32(k.cx)) / np.float32(k.fx))[None, :, None]
    y = ((np.arange(k.height, dtype=np.float32) - np.float32(k.cy)) / np.float32(k.fy))[:, None, None]
    return x * r[:, 0] + y * r[:, 1] + r[:, 2]


def _project(camera: Camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Float32 :meth:`Camera.project` for large point images."""
    k = camera.intrinsics
    pc = (points - camera.position.astype(np.float32)) @ camera.rotation.astype(np.float32)
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.float32(1.0) / z
        uv = np.stack([pc[..., 0] * inv * np.float32(k.fx) + np.float32(k.cx),
                       pc[..., 1] * inv * np.float32(k.fy) + np.float32(k.cy)], axis=-1)
    return uv, z


def render_ir(camera: Camera, scene: IRScene, projector: Projector, config: StereoConfig,
              rng: np.random.Generator) -> np.ndarray:
    """One IR image (H, W) float32 in [0, 1] from ``camera``."""
    s = config.ray_supersampling
    fine = camera.with_resolution(camera.width * s, camera.height * s) if s > 1 else camera
    surf = scene.surfaces(fine)
    light, uv = projector.irradiance(surf.points, surf.normals)
    lit = light > 0
    shadow = scene.shadowed(surf.points, surf.normals, scene.shadow_candidates(projector, uv, lit),
                            projector.camera.position)
    light[shadow] = 0.0
    radiance = surf.albedo * (light + np.float32(config.ambient))
    if s > 1:
        radiance = cv2.resize(radiance, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    if config.noise_sigma > 0:
        radiance += np.float32(config.noise_sigma) * rng.standard_normal(radiance.shape, np.float32)
    return np.clip(radiance, 0.0, 1.0)


def render_ir_pair(rgb_camera: Camera, config: StereoConfig | None = None,
                   raycaster: MeshRaycaster | None = None, pose: Pose = None, *, seed: int = 0,
                   plane_height: float | None = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Left and right IR images (rectified, :func:`~jacquard.render.rig.ir_cameras`) of the object
    (``raycaster`` at ``pose``; None for the bare table) under the dot projector.

    ``seed`` draws the sensor noise (and the pattern when ``config.fixed_pattern_seed`` is None):
    the same seed gives identical images.
    """
    config = config or StereoConfig()
    scene = IRScene(raycaster, pose, plane_height, config)
    left, right = ir_cameras(rgb_camera, config)
    s = config.ray_supersampling
    fine = left.with_resolution(left.width * s, left.height * s)  # the pixel a ray stands for
    projector = Projector.from_rig(rgb_camera, config, seed).seen_by(fine)
    rng = np.random.default_rng(seed)
    return render_ir(left, scene, projector, config, rng), render_ir(right, scene, projector, config, rng)
