"""The dataset's object store: ``ROOT/objects/<hash>/``, every prepared object a dataset's scenes use.

A scene record names its object by the store entry's path relative to the dataset root and its
hash, so SGT and the renderer rebuild a scene from the dataset folder alone: no original mesh, no
decomposition cache, no home folder. An entry holds exactly what :class:`PreparedObject` holds:

* ``object.json``: name, source, scale, mass, hull hash, the JSON-able ``extra`` (the source
  reference, size, translation, decomposition record, …), the materials of the renderer's surface,
  and the SHA-256 of every other file;
* ``mesh_vertices.npy``, ``mesh_faces.npy``, ``com.npy``, ``inertia.npy``, ``hulls.npy`` (every
  hull's vertices, stacked) and ``hull_sizes.npy``: the arrays, bit for bit (so trials on the
  rebuilt object are bit-identical to those annotation ran);
* ``visual_*.npy`` and ``texture-<i>.png`` (only when the source has its own look): the surface the
  renderer draws, read from the source with its UVs, colours and texture images
  (:func:`jacquard.objects.visuals.source_visuals`); without them the geometry renders with the
  drawn material, as it did at generation.

The entry's hash is the SHA-256 of its ``object.json``, which holds the digests of the other files:
equal objects share one entry, however many scenes and workers write it. An entry is written into a
temporary folder and renamed into place, so it is either absent or complete; of concurrent writers of
one hash the first rename wins and the others discard their copy. Reading checks every digest.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jacquard.errors import SceneRebuildError
from jacquard.io import FILE_MODE, fsync_directory
from jacquard.objects.decompose import hull_hash
from jacquard.objects.source import ObjectRef
from jacquard.objects.types import PreparedObject
from jacquard.objects.visuals import (
    SurfaceMaterial,
    VisualMesh,
    geometry_visual,
    source_visuals,
    with_normals,
)

STORE_DIR = "objects"
ENTRY_SCHEMA = "jacquard.object"
ENTRY_VERSION = 1
META = "object.json"
_DIR_MODE = FILE_MODE | ((FILE_MODE & 0o444) >> 2)  # searchable where readable: 0755 under umask 022
_VISUAL_ARRAYS = ("vertices", "faces", "face_material", "corner_uv", "corner_color")


@dataclass(frozen=True)
class StoredObject:
    """Where a scene record finds its object: ``path`` relative to the dataset root, and its hash."""

    path: str
    hash: str

    def to_dict(self) -> dict[str, str]:
        return {"path": self.path, "hash": self.hash}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StoredObject:
        return cls(str(d["path"]), str(d["hash"]))


@dataclass(frozen=True)
class EntryFiles:
    """One object serialised: file name → bytes, and the entry's hash."""

    files: dict[str, bytes]
    hash: str


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _json_extra(extra: dict[str, Any]) -> dict[str, Any]:
    """The JSON form of ``extra`` (tuples become lists, as in every JSON record)."""
    return json.loads(json.dumps(extra))


def serialise(obj: PreparedObject, visual: VisualMesh | None) -> EntryFiles:
    """The files of ``obj``'s entry. ``visual``: its source surface, or None for bare geometry."""
    hulls = [np.asarray(h, dtype=np.float64) for h in obj.hulls]
    arrays: dict[str, np.ndarray] = {
        "mesh_vertices": np.asarray(obj.mesh_vertices),
        "mesh_faces": np.asarray(obj.mesh_faces),
        "com": np.asarray(obj.com),
        "inertia": np.asarray(obj.inertia),
        "hulls": np.concatenate(hulls) if hulls else np.zeros((0, 3)),
        "hull_sizes": np.array([len(h) for h in hulls], dtype=np.int64),
    }
    files = {f"{name}.npy": _npy(a) for name, a in arrays.items()}
    materials = None
    if visual is not None:
        materials = []
        for i, m in enumerate(visual.materials):
            image = None
            if m.image is not None:
                image = f"texture-{i}.png"
                files[image] = _png(m.image)
            materials.append({"name": m.name, "base_color": list(m.base_color), "roughness": m.roughness,
                              "metallic": m.metallic, "use_colors": m.use_colors, "fallback": m.fallback,
                              "image": image})
        for name in _VISUAL_ARRAYS:
            value = getattr(visual, name)
            if value is not None:
                files[f"visual_{name}.npy"] = _npy(np.asarray(value))
    meta = {
        "schema": ENTRY_SCHEMA,
        "version": ENTRY_VERSION,
        "name": obj.name,
        "source": obj.source,
        "scale": float(obj.scale),
        "mass": float(obj.mass),
        "hull_hash": obj.hull_hash,
        "extra": _json_extra(obj.extra),
        "visual": None if materials is None else {"materials": materials},
        "files": {name: _digest(data) for name, data in sorted(files.items())},
    }
    files[META] = (json.dumps(meta, indent=1, sort_keys=True) + "\n").encode()
    return EntryFiles(files, _digest(files[META]))


# Serialised objects of this process, so the scenes of one object read its source's visuals once.
_serialised: dict[tuple, EntryFiles] = {}
_SERIALISED_KEPT = 8


def entry_files(obj: PreparedObject) -> EntryFiles:
    """``obj`` serialised with its renderer's surface (``obj.visual``, else read from its source)."""
    key = (obj.name, obj.source, obj.hull_hash, float(obj.extra.get("longest_side", 0.0)), float(obj.mass))
    if obj.visual is None and key in _serialised:
        return _serialised[key]
    visual = obj.visual
    if visual is None:
        visual = source_visuals(ObjectRef.from_dict(obj.extra["ref"]), obj)
    found = serialise(obj, None if visual is None or _is_bare(visual, obj) else visual)
    if obj.visual is None:
        _serialised[key] = found
        while len(_serialised) > _SERIALISED_KEPT:
            _serialised.pop(next(iter(_serialised)))
    return found


def _is_bare(visual: VisualMesh, obj: PreparedObject) -> bool:
    """True when ``visual`` is the geometry itself with the drawn material (nothing to store)."""
    return (len(visual.materials) == 1 and visual.materials[0].fallback and visual.corner_uv is None
            and visual.corner_color is None and np.array_equal(visual.vertices, obj.mesh_vertices)
            and np.array_equal(visual.faces, obj.mesh_faces))


def put_object(root: str | Path, obj: PreparedObject) -> StoredObject:
    """Store ``obj`` in the dataset at ``root`` (once: an entry already there is kept)."""
    found = entry_files(obj)
    _write_entry(Path(root) / STORE_DIR, found.hash, found.files)
    return StoredObject(f"{STORE_DIR}/{found.hash}", found.hash)


def copy_object(source_root: str | Path, stored: StoredObject, root: str | Path) -> StoredObject:
    """Copy one entry (checked on reading) into the dataset at ``root``."""
    if Path(source_root).resolve() != Path(root).resolve():
        _write_entry(Path(root) / STORE_DIR, stored.hash, read_entry(source_root, stored))
    return stored


STALE_ENTRY_S = 3600.0  # an entry is written in seconds: an older temporary one is a killed writer's


def remove_stale_entries(root: str | Path, older_than_s: float = STALE_ENTRY_S) -> int:
    """Delete the hidden temporary entry folders killed writers left in the dataset's store; the
    number removed. Only those untouched for ``older_than_s``: a concurrent run (another shard) may
    be writing a fresh one."""
    store = Path(root) / STORE_DIR
    if not store.is_dir():
        return 0
    now, removed = time.time(), 0
    for tmp in store.glob(".*.tmp"):
        try:
            if now - tmp.stat().st_mtime < older_than_s:
                continue
        except FileNotFoundError:  # its writer finished meanwhile
            continue
        shutil.rmtree(tmp, ignore_errors=True)
        removed += 1
    return removed


def _write_entry(store: Path, digest: str, files: dict[str, bytes]) -> None:
    """Write an entry into a temporary folder, then rename it into place (unless one is there)."""
    final = store / digest
    if (final / META).is_file():
        return
    store.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{digest}.", suffix=".tmp", dir=store))
    try:
        for name, data in files.items():
            with open(tmp / name, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp / name, FILE_MODE)
        os.chmod(tmp, _DIR_MODE)
        fsync_directory(tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if not (final / META).is_file():  # not a concurrent writer's complete entry: a real error
                raise
        fsync_directory(store)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _entry_folder(root: str | Path, stored: StoredObject, where: str) -> Path:
    if stored.path != f"{STORE_DIR}/{stored.hash}" or len(stored.hash) != 64 or any(
            c not in "0123456789abcdef" for c in stored.hash):
        raise SceneRebuildError(where, f"object store reference {stored.to_dict()} is malformed "
                                       f"(expected {STORE_DIR}/<sha256>)")
    return Path(root) / stored.path


def read_entry(root: str | Path, stored: StoredObject, where: str | None = None) -> dict[str, bytes]:
    """An entry's files, each checked against its digest (SceneRebuildError naming what is wrong)."""
    folder = _entry_folder(root, stored, where or str(root))
    meta_path = folder / META
    try:
        meta_bytes = meta_path.read_bytes()
    except FileNotFoundError:
        raise SceneRebuildError(meta_path, "the object store entry is missing: the dataset is incomplete "
                                           f"(copy its {STORE_DIR}/ folder with it)") from None
    if _digest(meta_bytes) != stored.hash:
        raise SceneRebuildError(meta_path, "the object store entry is damaged (its hash differs from "
                                           "the folder's name)")
    try:
        digests = json.loads(meta_bytes)["files"]
    except (ValueError, KeyError, TypeError) as e:
        raise SceneRebuildError(meta_path, f"invalid object store entry ({e})") from None
    files = {META: meta_bytes}
    for name, digest in digests.items():
        path = folder / name
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise SceneRebuildError(path, "file of the object store entry is missing") from None
        if _digest(data) != digest:
            raise SceneRebuildError(path, "file of the object store entry is damaged (hash differs)")
        files[name] = data
    return files


def load_object(root: str | Path, stored: StoredObject, where: str | None = None) -> PreparedObject:
    """The object of a store entry, exactly as it was stored, with its renderer's surface."""
    files = read_entry(root, stored, where)
    meta = json.loads(files[META])
    path = Path(root) / stored.path
    if meta.get("schema") != ENTRY_SCHEMA or meta.get("version") != ENTRY_VERSION:
        raise SceneRebuildError(path, f"object store entry of schema {meta.get('schema')!r} version "
                                      f"{meta.get('version')!r}; this jacquard reads {ENTRY_SCHEMA} "
                                      f"version {ENTRY_VERSION}")

    def array(name: str) -> np.ndarray:
        return np.load(io.BytesIO(files[name]), allow_pickle=False)

    sizes = array("hull_sizes.npy")
    stacked = array("hulls.npy")
    hulls = np.split(stacked, np.cumsum(sizes)[:-1]) if len(sizes) else []
    obj = PreparedObject(name=meta["name"], source=meta["source"], mesh_vertices=array("mesh_vertices.npy"),
                         mesh_faces=array("mesh_faces.npy"), hulls=[np.ascontiguousarray(h) for h in hulls],
                         scale=meta["scale"], mass=meta["mass"], com=array("com.npy"),
                         inertia=array("inertia.npy"), hull_hash=meta["hull_hash"], extra=meta["extra"])
    if hull_hash(obj.hulls) != obj.hull_hash:
        raise SceneRebuildError(path, "the stored hulls do not hash to the entry's hull hash")
    surface = _visual(meta["visual"], files, array) if meta["visual"] else geometry_visual(obj)
    obj.visual = with_normals(surface)
    return obj


def _visual(record: dict, files: dict[str, bytes], array) -> VisualMesh:
    from PIL import Image

    materials = []
    for m in record["materials"]:
        image = None
        if m["image"] is not None:
            with Image.open(io.BytesIO(files[m["image"]])) as im:
                image = np.asarray(im.convert("RGBA"), dtype=np.uint8)
        materials.append(SurfaceMaterial(m["name"], tuple(m["base_color"]), image, m["roughness"],
                                         m["metallic"], m["use_colors"], m["fallback"]))
    parts = {name: array(f"visual_{name}.npy") if f"visual_{name}.npy" in files else None
             for name in _VISUAL_ARRAYS}
    return VisualMesh(materials=materials, **parts)
