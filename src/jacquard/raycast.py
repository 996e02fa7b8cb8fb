"""Depth and object mask of a scene by ray casting: the geometry-only view, no renderer needed.

One ray per pixel centre through the pinhole, against the object's visual mesh (Embree via trimesh)
and the infinite table plane ``z = plane_height``. Depth is planar camera-z (as in Jacquard); a pixel
belongs to the object when the object is hit nearer than the plane. Pixels that see neither are
``inf``.

The BVH is built once per mesh in the object frame; a pose moves the rays, not the mesh, so one
:class:`MeshRaycaster` serves every scene of an object. Embree finds the triangle; the hit depth is
then recomputed in float64 from that triangle's plane, so it does not carry Embree's float32 error.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from jacquard.camera import Camera

try:  # Embree is an optional speed-up (embreex); trimesh's pure-numpy caster is the fallback.
    from trimesh.ray.ray_pyembree import RayMeshIntersector as _Intersector
except ImportError:  # pragma: no cover - embreex is a dependency here
    from trimesh.ray.ray_triangle import RayMeshIntersector as _Intersector


def quaternion_matrix(quaternion_wxyz: np.ndarray) -> np.ndarray:
    """3×3 rotation of a (not necessarily unit) quaternion in MuJoCo's w, x, y, z order."""
    w, x, y, z = np.asarray(quaternion_wxyz, dtype=float) / np.linalg.norm(quaternion_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_matrix(
    pose: np.ndarray | tuple[np.ndarray, np.ndarray] | None,
) -> np.ndarray:
    """A 4×4 object-to-world transform from a 4×4, a (position, quaternion wxyz) pair, or None."""
    if pose is None:
        return np.eye(4)
    if isinstance(pose, tuple | list) and len(pose) == 2:
        position, quaternion = pose
        t = np.eye(4)
        t[:3, :3] = quaternion_matrix(quaternion)
        t[:3, 3] = np.asarray(position, dtype=float)
        return t
    t = np.asarray(pose, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"pose must be a 4×4 matrix or (position, quaternion), got shape {t.shape}")
    return t


class MeshRaycaster:
    """Casts camera rays against one mesh (object frame) and the table plane."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.mesh = trimesh.Trimesh(np.asarray(vertices, dtype=float), np.asarray(faces), process=False)
        self._intersector = _Intersector(self.mesh)
        tri = self.mesh.triangles
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self._normals = normals
        self._offsets = np.einsum("ij,ij->i", normals, tri[:, 0])

    def render(
        self,
        camera: Camera,
        pose: np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
        plane_height: float | None = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Planar depth (H×W float32, metres, inf where nothing is hit) and object mask (H×W bool).

        ``plane_height=None`` leaves the table out.
        """
        object_depth = self.object_depth(camera, pose)
        if plane_height is None:
            plane = np.full(object_depth.shape, np.inf)
        else:
            plane = camera.plane_depth(plane_height)
        mask = object_depth < plane
        depth = np.where(mask, object_depth, plane)
        return depth.astype(np.float32), mask

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First hit of rays ``origins + t · directions`` in the mesh's own frame.

        Returns ``t`` (in units of each direction's length, ``inf`` where missed) and the triangle
        index (-1 where missed). Embree finds the triangle; ``t`` is then recomputed in float64 from
        the triangle's plane, since Embree works in float32.
        ``origins`` may be one point for all rays.
        """
        d = np.ascontiguousarray(directions, dtype=float)
        o = np.ascontiguousarray(np.broadcast_to(np.asarray(origins, dtype=float), d.shape))
        tri = self._intersector.intersects_first(o, d)
        t = np.full(len(d), np.inf)
        hit = np.flatnonzero(tri >= 0)
        n = self._normals[tri[hit]]
        with np.errstate(divide="ignore", invalid="ignore"):
            th = (self._offsets[tri[hit]] - np.einsum("ij,ij->i", n, o[hit])) / np.einsum(
                "ij,ij->i", n, d[hit])
        t[hit] = np.where(np.isfinite(th) & (th > 0), th, np.inf)
        return t, np.where(np.isfinite(t), tri, -1)

    def triangle_normals(self, triangles: np.ndarray) -> np.ndarray:
        """Normals (object frame, not unit length, outward for a consistently wound mesh)."""
        return self._normals[triangles]

    def object_depth(
        self, camera: Camera, pose: np.ndarray | tuple[np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray:
        """Planar depth of the mesh alone (float64, inf where missed)."""
        transform = pose_matrix(pose)
        rotation, translation = transform[:3, :3], transform[:3, 3]
        rays_cam = camera.rays(camera.pixel_grid()).reshape(-1, 3)  # z_cam = 1: ray parameter = depth
        # World ray: position + t · R_cam d; into the object frame with the inverse pose.
        directions = rays_cam @ (rotation.T @ camera.rotation).T
        origin = rotation.T @ (camera.position - translation)
        depth, _ = self.intersect(origin, directions)
        return depth.reshape(camera.height, camera.width)


def world_mesh(parts: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray | tuple[np.ndarray, np.ndarray]]]
               ) -> tuple[np.ndarray, np.ndarray]:
    """One mesh in the world frame from several ``(vertices, faces, pose)`` (a cluttered scene's
    objects, for what casts rays at all of them at once: the IR pair)."""
    vertices, faces, offset = [], [], 0
    for v, f, pose in parts:
        t = pose_matrix(pose)
        vertices.append(np.asarray(v, dtype=float) @ t[:3, :3].T + t[:3, 3])
        faces.append(np.asarray(f) + offset)
        offset += len(v)
    return np.concatenate(vertices), np.concatenate(faces)


def raycast_depth_mask(
    camera: Camera,
    vertices: np.ndarray,
    faces: np.ndarray,
    pose: np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
    plane_height: float | None = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """One-shot :meth:`MeshRaycaster.render`; build a :class:`MeshRaycaster` to reuse the BVH."""
    return MeshRaycaster(vertices, faces).render(camera, pose, plane_height)
