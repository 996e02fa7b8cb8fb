"""From an object source spec to simulation-ready objects: resolve, then load → normalise → hulls.

A spec is one of

* ``builtin`` (the first :data:`DEFAULT_BUILTIN_COUNT` built-in objects) or ``builtin:N``;
* a mesh file;
* a folder of mesh files, searched recursively and sorted by relative path (for determinism);
* a ShapeNetSem root (a folder holding ``metadata.csv``).

:func:`resolve_objects` only lists objects (cheap); :func:`prepare_object` does the work for one.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh

from jacquard.config.objects import ObjectConfig
from jacquard.objects.builtin import NOMINAL_LONGEST_SIDE, builtin_family, builtin_name, builtin_shape
from jacquard.objects.decompose import Decomposition, clean_hulls, decompose_mesh, hull_hash
from jacquard.objects.mesh import MESH_SUFFIXES, ObjectError, load_mesh
from jacquard.objects.normalize import (
    canonical_frame,
    draw_size,
    footprint_and_height,
    given_size,
    graspable_width,
    mass_from_size,
    mass_properties,
)
from jacquard.objects.shapenet import ShapeNetEntry, is_shapenet_root, load_shapenet_mesh, read_catalogue
from jacquard.objects.types import PreparedObject

DEFAULT_BUILTIN_COUNT = 3  # the no-argument run: 3 objects × 5 scenes fit in 10 min on 2 cores
_BUILTIN = re.compile(r"^builtin(?::(\d+))?$")


@dataclass(frozen=True)
class ObjectRef:
    """Where one object comes from; ``to_dict`` is what a scene file records to find it again."""

    kind: Literal["builtin", "file", "shapenet"]
    name: str
    path: Path | None = None
    index: int = 0
    seed: int = 0
    unit: float = 1.0
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    front: tuple[float, float, float] = (0.0, -1.0, 0.0)
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def source(self) -> str:
        """One line naming the object in messages and scene files."""
        if self.kind == "builtin":
            return f"builtin:{self.index}@seed{self.seed}"
        return str(self.path)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["path"] = None if self.path is None else str(self.path)
        d.pop("extra")
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObjectRef:
        d = dict(d)
        d["path"] = None if d.get("path") is None else Path(d["path"])
        for key in ("up", "front"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)


# --- resolving a spec ----------------------------------------------------------------------------


def resolve_objects(spec: str | Path, *, seed: int = 0) -> list[ObjectRef]:
    """The objects a source spec names, in a deterministic order (see the module docstring)."""
    text = str(spec).strip()
    match = _BUILTIN.match(text)
    if match:
        count = int(match.group(1)) if match.group(1) else DEFAULT_BUILTIN_COUNT
        if count < 1:
            raise ObjectError(text, "builtin:N needs N >= 1")
        return [
            ObjectRef("builtin", builtin_name(i, builtin_family(i)), index=i, seed=seed) for i in range(count)
        ]
    path = Path(text).expanduser()
    if path.is_file():
        return [ObjectRef("file", _safe_name(path.stem), path=path)]
    if path.is_dir():
        refs = _shapenet_refs(path) if is_shapenet_root(path) else _folder_refs(path)
        if not refs:
            raise ObjectError(path, "no usable mesh files found")
        return refs
    raise ObjectError(
        text, "not an object source: expected builtin[:N], a mesh file, a folder or a ShapeNetSem root"
    )


def mesh_files(root: Path) -> list[Path]:
    """The mesh files under ``root``, through linked folders too (a set assembled from links to other
    sets is a folder of meshes like any other); a link back to a folder already walked is not
    walked again. Sorted by path below ``root``."""
    found, seen = [], set()
    for folder, subfolders, names in os.walk(root, followlinks=True):
        real = os.path.realpath(folder)
        if real in seen:
            subfolders[:] = []
            continue
        seen.add(real)
        subfolders.sort()
        found += [Path(folder) / n for n in names if Path(n).suffix.lower() in MESH_SUFFIXES
                  and (Path(folder) / n).is_file()]
    return sorted(found, key=lambda p: p.relative_to(root).as_posix())


def _folder_refs(root: Path) -> list[ObjectRef]:
    files = mesh_files(root)
    stems = [p.stem for p in files]
    refs = []
    for p in files:
        # The file stem is the object id unless two files share it; then the relative path is.
        unique = stems.count(p.stem) == 1
        name = p.stem if unique else p.relative_to(root).with_suffix("").as_posix().replace("/", "-")
        refs.append(ObjectRef("file", _safe_name(name), path=p))
    return refs


def _shapenet_refs(root: Path) -> list[ObjectRef]:
    return [
        ObjectRef(
            "shapenet",
            _safe_name(e.model_id),
            path=e.path,
            unit=e.unit,
            up=e.up,
            front=e.front,
            extra={"full_id": e.full_id, "category": e.category},
        )
        for e in read_catalogue(root)
    ]


def _safe_name(name: str) -> str:
    """An object id usable in file names (Jacquard writes ``<k>_<id>_RGB.png``)."""
    return re.sub(r"[^A-Za-z0-9.-]+", "-", name).strip("-") or "object"


# --- preparing one object ------------------------------------------------------------------------


def load_raw(
    ref: ObjectRef, longest_side: float | None = None
) -> tuple[trimesh.Trimesh, list[np.ndarray] | None]:
    """The object's mesh in source units, and its exact convex pieces when it has them (built-ins).

    A built-in is built at ``longest_side`` metres (its graspable parts have absolute sizes, so it
    is never rescaled; default :data:`~jacquard.objects.builtin.NOMINAL_LONGEST_SIDE`); other
    sources ignore it.
    """
    if ref.kind == "builtin":
        shape = builtin_shape(ref.index, ref.seed, longest_side)
        return shape.mesh, shape.pieces
    if ref.path is None:
        raise ObjectError(ref.name, f"{ref.kind} object without a path")
    if ref.kind == "shapenet":
        entry = ShapeNetEntry(ref.name, ref.name, ref.path, ref.unit, ref.up, ref.front)
        return load_shapenet_mesh(entry), None
    return load_mesh(ref.path), None


def prepare_object(
    ref: ObjectRef,
    seed: int | np.random.Generator = 0,
    config: ObjectConfig | None = None,
    *,
    longest_side: float | None = None,
    fits_view: Callable[[float, float], bool] | None = None,
) -> PreparedObject:
    """Load, normalise and decompose one object.

    Unless ``longest_side`` (metres) is given, to rebuild a recorded object, the size is drawn from
    ``seed`` (or from the generator passed) by the configured size law
    (:func:`~jacquard.objects.normalize.draw_size`); nothing else uses that stream.

    * A built-in is built at that size (:func:`~jacquard.objects.builtin.builtin_shape` with
      ``ref.index``, ``ref.seed`` and ``longest_side``): its graspable parts have absolute sizes, so
      it is only centred, never scaled (``scale == 1``), and always fits the gripper somewhere.
      The same ``(ref, longest_side)`` rebuilds the identical geometry and hull hash.
    * Any other mesh is loaded and brought to a size-free canonical frame (bounding box centred,
      longest side 1) where it is decomposed (so the hull cache serves every size) and its
      :func:`~jacquard.objects.normalize.graspable_width` is measured for the gripper-fit check; the
      size is drawn next, then the mesh and hulls are scaled to it.

    The result's frame has its origin at the centre of mass and the source's axes (ShapeNet models
    already upright); ``scale`` and ``extra["translation"]`` map the source mesh as loaded (for a
    built-in: as built at this size) to it: ``p = scale * p_source + translation``.
    ``extra["size"]`` records how the size was drawn (law, redraws, whether it fits the gripper and
    the view). ``fits_view(footprint, height)`` (metres; ``jacquard.framing.view_fit``) tells whether
    an object resting on its flattest side can be framed whole; a drawn size at which this one could
    not is redrawn (None: no such check).
    """
    config = config or ObjectConfig()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if ref.kind == "builtin":
        view = None
        if fits_view is not None and longest_side is None:  # its proportions, from a nominal build
            nominal = load_raw(ref, NOMINAL_LONGEST_SIDE)[0].vertices
            view = view_check(fits_view, nominal / NOMINAL_LONGEST_SIDE)
        size = given_size(longest_side) if longest_side is not None else draw_size(
            rng, config, own_size_m=NOMINAL_LONGEST_SIDE, min_part_width=None, fits_view=view)
        width = None
        mesh, pieces = load_raw(ref, size.longest_side)
        if pieces is None:
            raise ObjectError(ref.source, "built-in object without convex pieces")
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        scale, shift = 1.0, -(lo + hi) / 2.0
        scaled = trimesh.Trimesh(mesh.vertices + shift, mesh.faces, process=False)
        hulls = clean_hulls([p + shift for p in pieces], scaled.convex_hull.volume)
        decomposition: dict[str, Any] = {"method": "builtin"}
    else:
        mesh, _ = load_raw(ref)
        offset, factor = canonical_frame(mesh.vertices)
        canonical = trimesh.Trimesh((mesh.vertices + offset) * factor, mesh.faces, process=False)
        found = decompose_canonical(canonical, config, ref.source)
        decomposition = found.record()
        width = graspable_width(canonical)
        if longest_side is not None:
            size = given_size(longest_side)
        else:
            try:
                view = None if fits_view is None else view_check(fits_view, canonical.vertices)
                size = draw_size(rng, config, own_size_m=source_size_m(ref, mesh, config),
                                 min_part_width=width, fits_view=view)
            except ValueError as exc:
                raise ObjectError(ref.source, str(exc)) from exc
        scale, shift = factor * size.longest_side, offset * factor * size.longest_side
        scaled = trimesh.Trimesh(canonical.vertices * size.longest_side, canonical.faces, process=False)
        hulls = [h * size.longest_side for h in found.hulls]

    longest_side = size.longest_side
    mass = mass_from_size(longest_side, config.mass_law)
    try:
        props = mass_properties(scaled, hulls).with_mass(mass)
    except ValueError as exc:
        raise ObjectError(ref.source, f"cannot compute mass properties ({exc})") from exc
    com = props.com
    hulls = [h - com for h in hulls]
    return PreparedObject(
        name=ref.name,
        source=ref.source,
        mesh_vertices=scaled.vertices - com,
        mesh_faces=np.asarray(scaled.faces, dtype=np.int64),
        hulls=hulls,
        scale=scale,
        mass=mass,
        com=np.zeros(3),
        inertia=props.inertia,
        hull_hash=hull_hash(hulls),
        extra={
            "ref": ref.to_dict(),
            "longest_side": longest_side,
            "size": size.to_dict(),
            "graspable_width_m": None if width is None else width * longest_side,
            "translation": (shift - com).tolist(),
            "volume": props.volume,
            "mass_method": props.method,
            "hull_method": decomposition["method"],
            "decomposition": decomposition,
            "watertight": bool(mesh.is_watertight),
        },
    )


def view_check(fits_view: Callable[[float, float], bool], vertices: np.ndarray) -> Callable[[float], bool]:
    """``fits_view`` as a test of the longest side, for an object whose ``vertices`` have longest side 1."""
    footprint, height = footprint_and_height(vertices)
    return lambda size: fits_view(footprint * size, height * size)


def source_size_m(ref: ObjectRef, mesh: trimesh.Trimesh, config: ObjectConfig) -> float | None:
    """The mesh's own longest side in metres, where its source says what its unit is (else None).

    ShapeNetSem meshes arrive in metres (its ``unit`` column is applied on loading); a folder's meshes
    are in ``config.unit`` metres per file unit when that is set.
    """
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if ref.kind == "shapenet":
        return extent
    return extent * config.unit if config.unit is not None else None


# --- decomposition (collision hulls in the canonical frame) ----------------------------------------


def decompose_canonical(canonical: trimesh.Trimesh, config: ObjectConfig, name: str) -> Decomposition:
    """Collision hulls of a mesh in its canonical frame (longest side 1), by the configured method."""
    return decompose_mesh(canonical, config.decomposition, cache_dir=config.cache_dir, name=name)
