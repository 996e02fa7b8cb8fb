"""Convex decomposition for collision: CoACD in a killable subprocess, cached on disk by mesh hash.

CoACD takes 20–100 s on a real mesh, so its result is cached under a key made of the mesh bytes,
the parameters and the CoACD version; a hit is one small ``.npz`` read (milliseconds). Cache files
are written under a temporary name and renamed, so a killed worker never leaves a half-written
entry, and concurrent workers computing the same entry just overwrite each other with equal data.

CoACD runs native code in-process and cannot be interrupted, so it runs in a fresh
``python -c`` child that imports only numpy and coacd (about 0.3 s of start-up) and is killed at
the time limit.

Mesh that is already convex (its volume equals its hull's, or, for a nearly closed surface, every
vertex lies on its hull) stays one hull and never reaches CoACD. Hulls with no volume (coplanar or
collinear points, slivers) are dropped because MuJoCo refuses to compile them.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from jacquard.objects.mesh import ObjectError

CACHE_FORMAT = 1
# Volumes relative to the whole mesh's convex hull.
CONVEX_VOLUME_TOLERANCE = 1e-3
MIN_HULL_VOLUME_FRACTION = 1e-6
# An open surface counts as a (cracked) convex solid only if it covers nearly all of its hull.
CONVEX_AREA_COVERAGE = 0.99
CONVEX_SURFACE_TOLERANCE = 1e-5  # distance to the hull boundary, relative to the longest side

_CHILD = """
import json, sys
import numpy as np
import coacd
coacd.set_log_level("error")
src, dst, params = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
with np.load(src) as d:
    mesh = coacd.Mesh(d["vertices"], d["faces"])
parts = coacd.run_coacd(mesh, **params)
np.savez(dst, **{"hull_%04d" % i: np.asarray(v, dtype=float) for i, (v, f) in enumerate(parts)})
"""


@dataclass(frozen=True)
class CoacdParams:
    """The CoACD settings that change its output (all part of the cache key)."""

    threshold: float = 0.05
    max_convex_hull: int = -1
    preprocess_resolution: int = 50
    resolution: int = 2000
    mcts_nodes: int = 20
    mcts_iterations: int = 150
    mcts_max_depth: int = 3
    seed: int = 0


@dataclass(frozen=True)
class Decomposition:
    """Convex hulls (vertex arrays) and how they were obtained: "convex", "cache" or "coacd"."""

    hulls: list[np.ndarray]
    method: str
    seconds: float


def default_cache_dir() -> Path:
    """``$JACQUARD_CACHE/hulls`` when set, else ``~/.cache/jacquard/hulls``."""
    root = os.environ.get("JACQUARD_CACHE")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "jacquard"
    return base / "hulls"


def mesh_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """SHA-256 of the vertex (float64) and face (int64) bytes."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    return h.hexdigest()


def hull_hash(hulls: list[np.ndarray], decimals: int = 9) -> str:
    """Stable SHA-256 of collision hulls, for a scene file to record which geometry it was made with.

    Coordinates are rounded to ``decimals`` places (1 nm for metres) and ``-0.0`` folded into
    ``0.0``, so the hash is the same for the same geometry however it was computed.
    """
    h = hashlib.sha256()
    for hull in hulls:
        rounded = np.round(np.asarray(hull, dtype=float), decimals) + 0.0
        h.update(np.array(rounded.shape, dtype="<i8").tobytes())
        h.update(np.ascontiguousarray(rounded, dtype="<f8").tobytes())
    return h.hexdigest()


def cache_key(mesh: trimesh.Trimesh, params: CoacdParams) -> str:
    payload = json.dumps(
        {
            "mesh": mesh_hash(mesh.vertices, mesh.faces),
            "params": asdict(params),
            "coacd": _coacd_version(),
            "format": CACHE_FORMAT,
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode()).hexdigest()


def _coacd_version() -> str:
    try:
        return metadata.version("coacd")
    except metadata.PackageNotFoundError:
        return "unknown"


def is_convex(mesh: trimesh.Trimesh) -> bool:
    """Whether the mesh bounds (up to small cracks) its own convex hull."""
    hull = mesh.convex_hull
    if mesh.is_watertight and mesh.is_winding_consistent:
        return abs(abs(mesh.volume) - hull.volume) <= CONVEX_VOLUME_TOLERANCE * hull.volume
    if mesh.area < CONVEX_AREA_COVERAGE * hull.area:
        return False  # a real opening (a tray, a bowl): the hull would fill it
    tol = CONVEX_SURFACE_TOLERANCE * float(np.ptp(mesh.vertices, axis=0).max())
    eq = ConvexHull(hull.vertices).equations
    points = np.vstack([mesh.vertices, mesh.triangles_center])
    return bool(np.all((points @ eq[:, :3].T + eq[:, 3]).max(axis=1) >= -tol))


def clean_hulls(parts: list[np.ndarray], reference_volume: float) -> list[np.ndarray]:
    """Each part reduced to its hull's vertices; parts with (nearly) no volume are dropped."""
    hulls = []
    for part in parts:
        points = np.asarray(part, dtype=float)
        if len(points) < 4:
            continue
        try:
            hull = ConvexHull(points)
        except QhullError:  # coplanar or collinear
            continue
        if hull.volume > MIN_HULL_VOLUME_FRACTION * reference_volume:
            hulls.append(points[hull.vertices])
    return hulls


def decompose_mesh(
    mesh: trimesh.Trimesh,
    params: CoacdParams = CoacdParams(),
    *,
    cache_dir: str | Path | None = None,
    time_limit_s: float = 300.0,
    name: str = "<mesh>",
) -> Decomposition:
    """Convex hulls covering ``mesh``; ``name`` (the source file) is used in error messages."""
    start = time.perf_counter()
    reference = mesh.convex_hull.volume
    if is_convex(mesh):
        return Decomposition(clean_hulls([mesh.vertices], reference), "convex", time.perf_counter() - start)
    path = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    entry = path / f"{cache_key(mesh, params)}.npz"
    cached = _read_cache(entry)
    if cached is not None:
        return Decomposition(cached, "cache", time.perf_counter() - start)
    parts = _run_coacd(mesh.vertices, mesh.faces, params, time_limit_s, name)
    hulls = clean_hulls(parts, reference)
    if not hulls:
        raise ObjectError(name, "convex decomposition produced no hull with volume")
    _write_cache(entry, hulls)
    return Decomposition(hulls, "coacd", time.perf_counter() - start)


def _run_coacd(
    vertices: np.ndarray, faces: np.ndarray, params: CoacdParams, time_limit_s: float, name: str
) -> list[np.ndarray]:
    """CoACD in a child process, killed after ``time_limit_s`` seconds."""
    with tempfile.TemporaryDirectory(prefix="jacquard-coacd-") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(src, vertices=np.asarray(vertices, dtype=float), faces=np.asarray(faces, dtype=np.int32))
        cmd = [sys.executable, "-c", _CHILD, str(src), str(dst), json.dumps(asdict(params))]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=time_limit_s, check=False)
        except subprocess.TimeoutExpired as exc:  # subprocess.run has already killed the child
            raise ObjectError(
                name, f"convex decomposition ran past its time limit of {time_limit_s:g} s"
            ) from exc
        if done.returncode != 0 or not dst.exists():
            tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
            raise ObjectError(
                name, f"convex decomposition failed (exit {done.returncode}): {' | '.join(tail)}"
            )
        with np.load(dst) as out:
            return [out[k] for k in sorted(out.files)]


def _read_cache(entry: Path) -> list[np.ndarray] | None:
    """The cached hulls, or None on a miss or an unreadable entry (which is then recomputed)."""
    try:
        with np.load(entry) as data:
            count = int(data["count"])
            return [data[f"hull_{i:04d}"] for i in range(count)]
    except (OSError, KeyError, ValueError, EOFError):
        return None


def _write_cache(entry: Path, hulls: list[np.ndarray]) -> None:
    """Write atomically: a temporary file in the same folder, then a rename."""
    entry.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"hull_{i:04d}": h for i, h in enumerate(hulls)}
    fd, tmp = tempfile.mkstemp(dir=entry.parent, prefix=entry.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, count=np.array(len(hulls)), **arrays)
        os.replace(tmp, entry)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
