"""An object's visual surface: its own UVs, textures and colours, in the prepared object's frame.

It belongs to the object (the object store keeps it beside the geometry), and the renderer draws it.
The simulator and the ray caster only need geometry, so ``objects.mesh`` drops materials. Here the
source file is read again with its UVs, texture images, vertex colours and material colours, and its
vertices are brought into the prepared object's frame (``p = scale * p_source + translation``, after
ShapeNet's unit and alignment), so the rendered surface is the ray-cast one.

Textures that a mesh names but that cannot be read (a missing file, broken bytes) are not fatal:
those materials fall back to the renderer's drawn material and a warning says which file is at
fault. An OBJ's diffuse maps are found here rather than by trimesh, which drops what it cannot
find silently and misses maps that are there: its ``map_Kd`` takes options (``-s 1 1 1 tex.png``)
for part of the file name, Windows paths (``textures\\tex.png``) and names whose case differs from
the file's are not found; and a path that leaves the OBJ's folder (``../../textures/tex.png``, as
written on the machine that exported it) must be found by its file name beside the MTL. See
:func:`find_texture` for where a map is looked for.
"""

from __future__ import annotations

import logging
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from jacquard.objects.shapenet import alignment_rotation
from jacquard.objects.source import ObjectRef
from jacquard.objects.types import PreparedObject

log = logging.getLogger(__name__)

SMOOTH_ANGLE_DEG = 30.0  # faces meeting at a sharper angle than this keep a crisp shading edge
_PAIR_CHUNK = 4_000_000  # corner pairs compared at once by corner_normals
_FRAME_TOLERANCE = 1e-4  # relative bounding-box mismatch above which the visual mesh is not trusted


class TextureWarning(UserWarning):
    """A texture could not be used; the surface renders with a fallback material."""


@dataclass
class SurfaceMaterial:
    """One material of the source mesh; ``fallback`` means: use the renderer's drawn material."""

    name: str
    base_color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)  # linear RGBA; tints the image
    image: np.ndarray | None = None  # uint8 (H, W, 4), row 0 at the top, sRGB
    roughness: float = 0.5
    metallic: float = 0.0
    use_colors: bool = False  # colour from the mesh's per-corner colours
    fallback: bool = False


@dataclass
class VisualMesh:
    """Triangles in the object frame (metres) with per-corner attributes, ready for a renderer."""

    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int
    materials: list[SurfaceMaterial] = field(default_factory=list)
    face_material: np.ndarray | None = None  # (m,) index into materials
    corner_uv: np.ndarray | None = None  # (m, 3, 2)
    corner_color: np.ndarray | None = None  # (m, 3, 4) linear RGBA
    corner_normals: np.ndarray | None = None  # (m, 3, 3) unit shading normals

    @property
    def has_own_look(self) -> bool:
        """True when some material comes from the source (not only fallbacks)."""
        return self.corner_color is not None or any(not m.fallback for m in self.materials)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def visual_mesh(ref: ObjectRef, obj: PreparedObject) -> VisualMesh:
    """The object's surface with the source's visuals when it has any, else bare geometry.

    An object read from a dataset's object store brings its surface along (``obj.visual``) and its
    source is not read. Bare geometry (built-ins, meshes without visuals, a source that no longer
    matches the prepared frame) has one material marked ``fallback``.
    """
    if obj.visual is not None:
        return obj.visual
    return with_normals(source_visuals(ref, obj) or geometry_visual(obj))


def source_visuals(ref: ObjectRef, obj: PreparedObject) -> VisualMesh | None:
    """The source file's surface with its visuals in the object frame (no shading normals), or
    None where it brings nothing beyond the geometry (built-ins, unreadable visuals)."""
    if ref.kind == "builtin" or ref.path is None:
        return None
    try:
        return _load_source_visuals(ref, obj)
    except Exception as exc:  # visuals are optional: geometry still renders
        _warn(f"{ref.source}: cannot read the mesh's materials ({type(exc).__name__}: {exc}); "
              "rendering with a fallback material")
    return None


def geometry_visual(obj: PreparedObject) -> VisualMesh:
    """The prepared geometry with the renderer's drawn material (no shading normals)."""
    return VisualMesh(np.asarray(obj.mesh_vertices, float), np.asarray(obj.mesh_faces),
                      [SurfaceMaterial("fallback", fallback=True)])


def with_normals(visual: VisualMesh) -> VisualMesh:
    """``visual`` with its per-corner shading normals computed (:func:`corner_normals`)."""
    visual.corner_normals = corner_normals(visual.vertices, visual.faces)
    return visual


def _warn(message: str) -> None:
    log.warning(message)
    warnings.warn(message, TextureWarning, stacklevel=3)


def _load_source_visuals(ref: ObjectRef, obj: PreparedObject) -> VisualMesh | None:
    path = Path(ref.path)  # type: ignore[arg-type]
    maps = obj_diffuse_maps(path) if path.suffix.lower() == ".obj" else {}
    scene = trimesh.load(path, force="scene", process=False)
    parts = []
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        geom = scene.geometry[name]
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
            parts.append((geom, transform))
    if not parts:
        return None
    out = _without_stray_faces(_assemble(parts, _source_to_object(ref, obj), maps, ref.source),
                               np.asarray(obj.mesh_vertices, float))
    if not _same_frame(out.vertices[np.unique(out.faces)], obj.mesh_vertices):
        _warn(f"{ref.source}: the mesh's visual surface does not match its prepared geometry; "
              "rendering the geometry with a fallback material")
        return None
    return out


def _source_to_object(ref: ObjectRef, obj: PreparedObject) -> np.ndarray:
    """4×4 from the file's coordinates to the prepared object frame."""
    t = np.eye(4)
    if ref.kind == "shapenet":  # as load_shapenet_mesh: metres, upright
        t[:3, :3] = ref.unit * alignment_rotation(ref.up, ref.front)
    s = np.eye(4)
    s[:3, :3] *= obj.scale
    s[:3, 3] = np.asarray(obj.extra["translation"], float)
    return s @ t


def _without_stray_faces(visual: VisualMesh, vertices: np.ndarray) -> VisualMesh:
    """The visual mesh less the faces wholly apart from the prepared geometry's bounding box: the
    stray flat parts the loader dropped (``objects.mesh.drop_stray_sheets``)."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    tol = _FRAME_TOLERANCE * float(np.max(hi - lo))
    tri = visual.vertices[visual.faces]
    apart = np.any((tri.min(axis=1) > hi + tol) | (tri.max(axis=1) < lo - tol), axis=1)
    if not apart.any():
        return visual
    keep = ~apart
    materials, face_material = visual.materials, visual.face_material
    if face_material is not None:  # only the materials the remaining faces use
        used, face_material = np.unique(face_material[keep], return_inverse=True)
        materials = [materials[i] for i in used]
    return VisualMesh(
        vertices=visual.vertices,
        faces=visual.faces[keep],
        materials=materials,
        face_material=face_material,
        corner_uv=None if visual.corner_uv is None else visual.corner_uv[keep],
        corner_color=None if visual.corner_color is None else visual.corner_color[keep],
    )


def _same_frame(a: np.ndarray, b: np.ndarray) -> bool:
    lo_a, hi_a = a.min(axis=0), a.max(axis=0)
    lo_b, hi_b = b.min(axis=0), b.max(axis=0)
    size = float(np.max(hi_b - lo_b))
    return bool(np.all(np.abs(lo_a - lo_b) <= _FRAME_TOLERANCE * size)
                and np.all(np.abs(hi_a - hi_b) <= _FRAME_TOLERANCE * size))


def _assemble(parts: list, source_to_object: np.ndarray, maps: dict[str, Path | str],
              source: str) -> VisualMesh:
    """Concatenate the scene's meshes, one material per part (equal materials shared)."""
    vertices, faces, uvs, colors, face_mat = [], [], [], [], []
    materials: list[SurfaceMaterial] = []
    keys: dict[int, int] = {}
    any_uv = any_color = False
    offset = 0
    for geom, transform in parts:
        v = trimesh.transformations.transform_points(geom.vertices, source_to_object @ transform)
        f = np.asarray(geom.faces, dtype=np.int64)
        mat, uv, color = _part_visuals(geom, maps, source)
        key = id(getattr(geom.visual, "material", None)) if mat is not None else -1
        if key not in keys:
            keys[key] = len(materials)
            materials.append(mat or SurfaceMaterial("fallback", fallback=True))
        vertices.append(v)
        faces.append(f + offset)
        face_mat.append(np.full(len(f), keys[key]))
        uvs.append(uv if uv is not None else np.zeros((len(f), 3, 2)))
        colors.append(color if color is not None else np.ones((len(f), 3, 4)))
        any_uv |= uv is not None
        any_color |= color is not None
        offset += len(v)
    return VisualMesh(
        vertices=np.vstack(vertices),
        faces=np.vstack(faces),
        materials=materials,
        face_material=np.concatenate(face_mat),
        corner_uv=np.concatenate(uvs) if any_uv else None,
        corner_color=np.concatenate(colors) if any_color else None,
    )


def _part_visuals(geom: trimesh.Trimesh, maps: dict[str, Path | str],
                  source: str) -> tuple[SurfaceMaterial | None, np.ndarray | None, np.ndarray | None]:
    """(material, corner UVs (m, 3, 2), corner linear RGBA (m, 3, 4)) of one part; None where absent."""
    visual = geom.visual
    faces = np.asarray(geom.faces, dtype=np.int64)
    if isinstance(visual, trimesh.visual.ColorVisuals):
        if visual.kind == "vertex":
            rgba = (np.asarray(visual.vertex_colors, float) / 255.0)[faces]
        elif visual.kind == "face":
            rgba = np.repeat((np.asarray(visual.face_colors, float) / 255.0)[:, None], 3, axis=1)
        else:
            return None, None, None
        rgba[..., :3] = srgb_to_linear(rgba[..., :3])
        return SurfaceMaterial("colours", use_colors=True), None, rgba
    if not isinstance(visual, trimesh.visual.TextureVisuals):
        return None, None, None
    material = _surface_material(visual.material, maps, source)
    if visual.uv is None or material.image is None:
        material.image = None
        return material, None, None
    return material, np.asarray(visual.uv, float)[faces], None


def _surface_material(material: object, maps: dict[str, Path | str], source: str) -> SurfaceMaterial:
    """A trimesh material (OBJ ``SimpleMaterial`` or glTF ``PBRMaterial``) as a SurfaceMaterial.

    ``maps`` are an OBJ's diffuse maps by material name (:func:`obj_diffuse_maps`): a file, loaded
    here in place of whatever trimesh made of it, or what is wrong with it.
    """
    name = str(getattr(material, "name", None) or "material")
    found = maps.get(name)
    if isinstance(found, str):
        _warn(f"{source}: material {name!r}: texture {found}; rendering it with a fallback material")
        return SurfaceMaterial(name, fallback=True)
    if isinstance(material, trimesh.visual.material.PBRMaterial):
        factor = np.ones(4) if material.baseColorFactor is None else np.asarray(material.baseColorFactor)
        base = factor / 255.0 if np.issubdtype(factor.dtype, np.integer) else factor.astype(float)
        return SurfaceMaterial(
            name,
            base_color=(*map(float, srgb_to_linear(base[:3])), 1.0),
            image=_rgba_image(material.baseColorTexture, name, source),
            roughness=float(material.roughnessFactor if material.roughnessFactor is not None else 0.5),
            metallic=float(material.metallicFactor if material.metallicFactor is not None else 0.0),
        )
    diffuse = np.asarray(getattr(material, "diffuse", (204, 204, 204, 255)), float) / 255.0
    glossiness = float(getattr(material, "glossiness", None) or 0.0)
    # As Blender's OBJ importer: Ns in 0..1000 → roughness 1 - sqrt(Ns / 1000).
    roughness = float(np.clip(1.0 - np.sqrt(np.clip(glossiness, 0, 1000) / 1000.0), 0.2, 1.0))
    if isinstance(found, Path):
        image = _rgba_image(_open_image(found), name, source)
    else:
        image = _rgba_image(getattr(material, "image", None), name, source)
    # As Blender's OBJ importer: a diffuse map replaces Kd (glTF's factor, above, multiplies its map).
    color = (1.0, 1.0, 1.0) if image is not None else tuple(map(float, srgb_to_linear(diffuse[:3])))
    return SurfaceMaterial(name, base_color=(*color, 1.0), image=image, roughness=roughness)


def _open_image(path: Path) -> Image.Image:
    with Image.open(path) as im:
        im.load()
        return im.copy()


def _rgba_image(image: object, name: str, source: str) -> np.ndarray | None:
    if image is None:
        return None
    try:
        mode = getattr(image, "mode", "")
        if mode == "F" or mode.startswith("I"):  # 16-bit, 32-bit or float greys: Pillow would clip them
            grey = np.asarray(image, dtype=np.float64)
            top = 1.0 if mode == "F" else 65535.0 if grey.max() > 255 else 255.0
            image = Image.fromarray(np.clip(grey / top * 255.0 + 0.5, 0, 255).astype(np.uint8))
        return np.asarray(image.convert("RGBA"), dtype=np.uint8)  # type: ignore[attr-defined]
    except Exception as exc:
        _warn(f"{source}: texture of material {name!r} is unreadable ({exc}); using its base colour")
        return None


_MTLLIB = re.compile(r"^\s*mtllib\s+(.+?)\s*$", re.IGNORECASE | re.MULTILINE)
# map_Kd options and how many values each takes (-o, -s, -t: one to three numbers)
_MAP_OPTIONS = {"-blendu": 1, "-blendv": 1, "-bm": 1, "-boost": 1, "-cc": 1, "-clamp": 1, "-imfchan": 1,
                "-mm": 2, "-texres": 1, "-type": 1, "-o": 3, "-s": 3, "-t": 3}


def map_file_name(statement: str) -> str:
    """The file name of a ``map_Kd`` statement's arguments, options skipped (spaces in it kept)."""
    words = statement.split()
    i = 0
    while i < len(words) and words[i].lower() in _MAP_OPTIONS:
        count = _MAP_OPTIONS[words[i].lower()]
        i += 1
        if count == 3:  # up to three numbers
            taken = 0
            while taken < 3 and i < len(words) - 1 and _is_number(words[i]):
                i, taken = i + 1, taken + 1
        else:
            i += min(count, max(0, len(words) - 1 - i))
    return " ".join(words[i:]).strip().strip('"')


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def find_texture(name: str, folders: list[Path]) -> Path | None:
    """The file an MTL's ``name`` refers to, looked for as Blender and trimesh would and more.

    In each folder (the MTL's, then the OBJ's): the path as written (``\\`` read as ``/``), then its
    base name (exporters write paths of the machine they ran on), each first exactly, then ignoring
    case (a model from a case-insensitive file system). An absolute path is tried as it is first.
    """
    written = name.replace("\\", "/")
    base = written.rsplit("/", 1)[-1]
    if not base:
        return None
    candidates: list[Path] = []
    if Path(written).is_absolute():
        candidates.append(Path(written))
    for folder in folders:
        candidates += [folder / written.lstrip("/"), folder / base]
    for c in candidates:
        if c.is_file():
            return c
    for c in candidates:  # the same places, ignoring the case of the file name
        folder = c.parent
        if folder.is_dir():
            lower = c.name.lower()
            for entry in sorted(folder.iterdir()):
                if entry.name.lower() == lower and entry.is_file():
                    return entry
    return None


def obj_diffuse_maps(path: Path) -> dict[str, Path | str]:
    """Material name → its diffuse map's file, or what is wrong with it, for an OBJ's material libraries."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return {}
    maps: dict[str, Path | str] = {}
    for lib in _MTLLIB.findall(text):
        mtl = find_texture(lib.strip().strip('"'), [path.parent])
        if mtl is None:
            continue  # no library: trimesh gives plain geometry, nothing to fall back from
        current = None
        for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
            words = line.split(maxsplit=1)
            if not words:
                continue
            key = words[0].lower()
            if key == "newmtl" and len(words) > 1:
                current = " ".join(words[1].split())
            elif key == "map_kd" and current is not None and len(words) > 1:
                name = map_file_name(words[1])
                found = find_texture(name, [mtl.parent, path.parent]) if name else None
                if found is None:
                    maps[current] = (f"{name!r} named in {mtl} is missing (looked for as written and by its "
                                     "file name beside the MTL and the OBJ, in any case)")
                else:
                    problem = _texture_problem(found)
                    maps[current] = problem if problem else found
    return maps


def _texture_problem(path: Path) -> str | None:
    try:
        with Image.open(path) as im:
            im.load()
    except Exception as exc:
        return f"{path} is unreadable ({type(exc).__name__})"
    return None


def corner_normals(vertices: np.ndarray, faces: np.ndarray,
                   angle_deg: float = SMOOTH_ANGLE_DEG) -> np.ndarray:
    """Per-corner shading normals (m, 3, 3): smooth across gentle edges, crisp across sharp ones.

    A corner averages the (area-weighted) normals of the faces around its vertex position whose
    normal is within ``angle_deg`` of its own face's, so a cylinder looks round and a box keeps its
    edges. Vertices are matched by position, so UV seams do not show as shading seams.
    """
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    tri = vertices[faces]
    weighted = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 · area
    length = np.linalg.norm(weighted, axis=1, keepdims=True)
    unit = np.divide(weighted, length, out=np.zeros_like(weighted), where=length > 0)

    # Merge vertices by position, then list, for every corner, the corners sharing its position.
    key = np.round(vertices / (1e-9 + 1e-6 * np.ptp(vertices, axis=0).max()))
    _, position = np.unique(key, axis=0, return_inverse=True)
    corner_pos = position.reshape(-1)[faces.reshape(-1)]
    corner_face = np.repeat(np.arange(m), 3)
    order = np.argsort(corner_pos, kind="stable")
    sorted_pos = corner_pos[order]
    starts = np.flatnonzero(np.r_[True, sorted_pos[1:] != sorted_pos[:-1]])
    sizes = np.diff(np.r_[starts, len(order)])
    group_of = np.repeat(np.arange(len(starts)), sizes)
    group_start = starts[group_of]  # for each sorted corner, where its group starts
    reps = sizes[group_of]  # each corner pairs with every corner of its group (itself included)
    ends = np.cumsum(reps)
    cos_min = np.cos(np.radians(angle_deg))
    out = np.zeros((3 * m, 3))
    lo = 0
    while lo < len(order):  # in chunks of about _PAIR_CHUNK pairs, to bound memory on big meshes
        hi = max(lo + 1, int(np.searchsorted(ends, ends[lo] - reps[lo] + _PAIR_CHUNK, side="right")))
        r = reps[lo:hi]
        first = np.repeat(np.arange(lo, hi), r)
        second = group_start[first] + np.arange(len(first)) - np.repeat(np.cumsum(r) - r, r)
        a, b = order[first], order[second]
        fb = corner_face[b]
        keep = np.einsum("ij,ij->i", unit[corner_face[a]], unit[fb]) >= cos_min
        for axis in range(3):
            out[:, axis] += np.bincount(a[keep], weights=weighted[fb[keep], axis], minlength=3 * m)
        lo = hi
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    fallback = np.repeat(unit, 3, axis=0)
    out = np.where(norm > 0, out / np.maximum(norm, 1e-300), fallback)
    return out.reshape(m, 3, 3)
