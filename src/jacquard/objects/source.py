"""From an object source spec to simulation-ready objects: resolve, then load → normalise → hulls.

A spec is one of

* ``builtin`` (the first :data:`DEFAULT_BUILTIN_COUNT` built-in objects) or ``builtin:N``;
* a mesh file;
* a folder of mesh files, searched recursively and sorted by relative path (for determinism);
* a ShapeNetSem root (a folder holding ``metadata.csv``).

:func:`resolve_objects` only lists objects (cheap); :func:`prepare_object` does the work for one.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field, model_validator

from jacquard.objects.builtin import builtin_family, builtin_name, builtin_shape
from jacquard.objects.decompose import CoacdParams, clean_hulls, decompose_mesh, hull_hash
from jacquard.objects.mesh import MESH_SUFFIXES, ObjectError, load_mesh
from jacquard.objects.normalize import canonical_frame, draw_longest_side, mass_from_size, mass_properties
from jacquard.objects.shapenet import ShapeNetEntry, is_shapenet_root, load_shapenet_mesh, read_catalogue
from jacquard.objects.types import PreparedObject

DEFAULT_BUILTIN_COUNT = 3  # the no-argument run: 3 objects × 5 scenes fit in 10 min on 2 cores
_BUILTIN = re.compile(r"^builtin(?::(\d+))?$")

SizeMass = tuple[float, float]


class ObjectConfig(BaseModel):
    """How objects are normalised and decomposed (saved into the dataset card)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    size_range_m: tuple[float, float] = Field(
        (0.08, 0.90), description="longest bounding-box side, drawn uniformly from this range (metres)"
    )
    mass_law: tuple[SizeMass, SizeMass] = Field(
        ((0.08, 0.08), (0.90, 0.90)),
        description="two (longest side m, mass kg) anchors; mass is linear in the longest side",
    )
    coacd_threshold: float = Field(0.05, gt=0, description="CoACD concavity threshold (lower: more hulls)")
    coacd_max_hulls: int = Field(-1, description="cap on the number of hulls (-1: no cap)")
    coacd_resolution: int = Field(2000, gt=0)
    coacd_preprocess_resolution: int = Field(50, gt=0)
    coacd_mcts_iterations: int = Field(150, gt=0)
    coacd_seed: int = 0
    coacd_time_limit_s: float = Field(300.0, gt=0, description="decomposition is killed after this")
    cache_dir: Path | None = Field(None, description="hull cache; default $JACQUARD_CACHE/hulls or ~/.cache")

    @model_validator(mode="after")
    def _check(self) -> ObjectConfig:
        lo, hi = self.size_range_m
        if not 0 < lo <= hi:
            raise ValueError(f"size_range_m must satisfy 0 < min <= max, got {self.size_range_m}")
        (s0, m0), (s1, m1) = self.mass_law
        if s0 == s1 or m0 <= 0 or m1 <= 0:
            raise ValueError(f"mass_law needs two different sizes and positive masses, got {self.mass_law}")
        return self

    def coacd_params(self) -> CoacdParams:
        return CoacdParams(
            threshold=self.coacd_threshold,
            max_convex_hull=self.coacd_max_hulls,
            preprocess_resolution=self.coacd_preprocess_resolution,
            resolution=self.coacd_resolution,
            mcts_iterations=self.coacd_mcts_iterations,
            seed=self.coacd_seed,
        )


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


def _folder_refs(root: Path) -> list[ObjectRef]:
    files = sorted(
        (p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES),
        key=lambda p: p.relative_to(root).as_posix(),
    )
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
) -> PreparedObject:
    """Load, normalise and decompose one object.

    The size comes first: unless ``longest_side`` (metres) is given, to rebuild a recorded object,
    exactly one number is drawn from ``seed`` (or from the generator passed), before anything is
    loaded: ``longest_side = rng.uniform(*config.size_range_m)``. Nothing else uses that stream.

    * A built-in is then built at that size (:func:`~jacquard.objects.builtin.builtin_shape`
      with ``ref.index``, ``ref.seed`` and ``longest_side``): its graspable parts have absolute
      sizes, so it is only centred, never scaled (``scale == 1``). The same ``(ref, longest_side)``
      rebuilds the identical geometry and hull hash.
    * Any other mesh is loaded, brought to a size-free canonical frame (bounding box centred,
      longest side 1) where it is decomposed (so the hull cache serves every size), then scaled
      to ``longest_side``.

    The result's frame has its origin at the centre of mass and the source's axes (ShapeNet models
    already upright); ``scale`` and ``extra["translation"]`` map the source mesh as loaded (for a
    built-in: as built at this size) to it: ``p = scale * p_source + translation``.
    """
    config = config or ObjectConfig()
    if longest_side is None:
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        longest_side = draw_longest_side(rng, config.size_range_m)
    longest_side = float(longest_side)
    mesh, pieces = load_raw(ref, longest_side)
    if ref.kind == "builtin" and pieces is not None:
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        scale, shift = 1.0, -(lo + hi) / 2.0
        scaled = trimesh.Trimesh(mesh.vertices + shift, mesh.faces, process=False)
        hulls = clean_hulls([p + shift for p in pieces], scaled.convex_hull.volume)
        hull_method = "builtin"
    else:
        offset, factor = canonical_frame(mesh.vertices)
        canonical = trimesh.Trimesh((mesh.vertices + offset) * factor, mesh.faces, process=False)
        found = decompose_mesh(
            canonical,
            config.coacd_params(),
            cache_dir=config.cache_dir,
            time_limit_s=config.coacd_time_limit_s,
            name=ref.source,
        )
        hull_method = found.method
        scale, shift = factor * longest_side, offset * factor * longest_side
        scaled = trimesh.Trimesh(canonical.vertices * longest_side, canonical.faces, process=False)
        hulls = [h * longest_side for h in found.hulls]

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
            "translation": (shift - com).tolist(),
            "volume": props.volume,
            "mass_method": props.method,
            "hull_method": hull_method,
            "watertight": bool(mesh.is_watertight),
        },
    )
