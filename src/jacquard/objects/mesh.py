"""Loading mesh files into one clean triangle mesh, and refusing the ones no simulation can use.

Every format trimesh reads as a scene (GLB/GLTF, multi-object OBJ) is flattened into one mesh with
the scene graph's transforms applied, because an object is one rigid body. Materials and textures
are dropped: geometry is all the simulator and the ray caster need (the renderer reads the source).

Meshes as exported are often messy, and most of it is harmless: open surfaces, several bodies,
non-manifold edges, zero-area and repeated faces, unused vertices (the last three are removed
here; decomposition and mass properties cope with the rest). One kind is not: a flat stray part
far from the object (a lone triangle or a construction plane left in the export) has no volume, so
nothing could collide with it, yet it would set the object's size, shrinking the real object to
a speck and floating in the rendered images. Such parts are dropped with a warning
(:func:`drop_stray_sheets`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import trimesh

from jacquard.errors import JacquardError

MESH_SUFFIXES: tuple[str, ...] = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")

# A mesh whose longest side (in file units, after any unit conversion) falls outside these bounds is
# taken for a broken export rather than a real object; everything inside is rescaled anyway.
MIN_EXTENT = 1e-5
MAX_EXTENT = 1e5
# Thinner than this fraction of the longest side is a flat sheet: zero volume, no mass, no collision.
MIN_THICKNESS_RATIO = 1e-4
# A flat part is stray when its bounding box stays this fraction of the solid parts' size away from theirs.
STRAY_MARGIN = 0.05

log = logging.getLogger(__name__)


class ObjectError(JacquardError):
    """An object that cannot be used: an unreadable or degenerate mesh, or one that cannot be sized."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Read a mesh file (OBJ, STL, PLY, OFF, GLB, GLTF) into one validated triangle mesh."""
    path = Path(path)
    if not path.is_file():
        raise ObjectError(path, "no such file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ObjectError(path, f"unsupported mesh format {path.suffix!r} (use one of {MESH_SUFFIXES})")
    if path.stat().st_size == 0:
        raise ObjectError(path, "empty file")
    try:
        loaded = trimesh.load(path, force="scene", process=False)
    except Exception as exc:  # trimesh raises anything from ValueError to struct.error on bad bytes
        raise ObjectError(path, f"unreadable mesh ({type(exc).__name__}: {exc})") from exc
    return clean_mesh(_to_single_mesh(loaded, path), path)


def _to_single_mesh(loaded: object, path: Path) -> trimesh.Trimesh:
    """Concatenate every triangle mesh of a scene (transforms applied); points and lines are ignored."""
    if isinstance(loaded, trimesh.Trimesh):
        return loaded
    if not isinstance(loaded, trimesh.Scene):
        raise ObjectError(path, f"not a triangle mesh ({type(loaded).__name__})")
    parts = []
    for node in loaded.graph.nodes_geometry:
        transform, name = loaded.graph[node]
        geom = loaded.geometry[name]
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
            parts.append(trimesh.Trimesh(geom.vertices, geom.faces, process=False).apply_transform(transform))
    if not parts:
        raise ObjectError(path, "empty mesh (no triangles)")
    return trimesh.util.concatenate(parts)


def clean_mesh(mesh: trimesh.Trimesh, path: str | Path) -> trimesh.Trimesh:
    """Validate and tidy a mesh: finite vertices, a sane size, some area, some thickness.

    Merges duplicate vertices and drops degenerate faces, so that watertightness is judged on the
    geometry and not on how the exporter split vertices along UV seams.
    """
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces)
    if len(vertices) == 0 or len(faces) == 0:
        raise ObjectError(path, "empty mesh (no triangles)")
    if not np.all(np.isfinite(vertices)):
        raise ObjectError(path, "mesh has NaN or infinite vertex coordinates")
    check_scale(vertices[np.unique(faces)], path)  # before merging, which would collapse a tiny mesh
    mesh = trimesh.Trimesh(vertices, faces, process=True, validate=True)
    if len(mesh.faces) == 0 or mesh.area <= 0:
        raise ObjectError(path, "degenerate mesh (all triangles have zero area)")
    mesh = drop_stray_sheets(mesh, path)
    check_solid(mesh.vertices, path)
    return mesh


def drop_stray_sheets(mesh: trimesh.Trimesh, path: str | Path) -> trimesh.Trimesh:
    """``mesh`` without its flat bodies (no volume) that lie apart from its solid ones.

    A body is a set of faces joined by edges. It is stray when it is flat or linear (as in
    :func:`check_solid`) and its bounding box does not come within :data:`STRAY_MARGIN` of the
    solid bodies' longest side of their bounding box. Flat parts on or near the object (a label, a
    leaf) stay.
    """
    if mesh.body_count < 2:
        return mesh
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    bodies = [np.flatnonzero(labels == i) for i in range(int(labels.max()) + 1)]
    corners = [mesh.vertices[np.unique(mesh.faces[b])] for b in bodies]
    flat = [not has_volume(c) for c in corners]
    if all(flat) or not any(flat):
        return mesh
    solid = np.vstack([c for c, f in zip(corners, flat, strict=True) if not f])
    lo, hi = solid.min(axis=0), solid.max(axis=0)
    margin = STRAY_MARGIN * float((hi - lo).max())
    stray = [f and bool(np.any((c.min(axis=0) > hi + margin) | (c.max(axis=0) < lo - margin)))
             for c, f in zip(corners, flat, strict=True)]
    if not any(stray):
        return mesh
    keep = np.concatenate([b for b, s in zip(bodies, stray, strict=True) if not s])
    log.warning("%s: dropped %d flat stray part(s) (%d triangles) lying apart from the object", path,
                sum(stray), len(mesh.faces) - len(keep))
    out = trimesh.Trimesh(mesh.vertices, mesh.faces[np.sort(keep)], process=False)
    out.remove_unreferenced_vertices()
    return out


def has_volume(vertices: np.ndarray) -> bool:
    """Whether points spread in all three directions (not coplanar or collinear, as check_solid)."""
    if len(vertices) < 4:
        return False
    singular = np.linalg.svd(vertices - vertices.mean(axis=0), compute_uv=False)
    return bool(singular[-1] > MIN_THICKNESS_RATIO * singular[0])


def check_shape(vertices: np.ndarray, path: str | Path) -> None:
    """Both checks below, for a mesh that has been transformed after loading."""
    check_scale(vertices, path)
    check_solid(vertices, path)


def check_scale(vertices: np.ndarray, path: str | Path) -> None:
    """Refuse absurd sizes: almost surely a broken export or a wrong unit."""
    longest = float(np.ptp(vertices, axis=0).max())
    if not MIN_EXTENT <= longest <= MAX_EXTENT:
        raise ObjectError(
            path, f"absurd scale: longest side {longest:.3g} units (expected {MIN_EXTENT:g}–{MAX_EXTENT:g})"
        )


def check_solid(vertices: np.ndarray, path: str | Path) -> None:
    """Refuse flat or linear point sets: they have no volume to simulate."""
    # Spread along the thinnest principal direction, so a tilted sheet is caught too.
    singular = np.linalg.svd(vertices - vertices.mean(axis=0), compute_uv=False)
    if singular[-1] <= MIN_THICKNESS_RATIO * singular[0]:
        kind = "collinear" if singular[1] <= MIN_THICKNESS_RATIO * singular[0] else "coplanar"
        raise ObjectError(path, f"degenerate mesh: all vertices are {kind}, the object has no volume")
