"""Convex decomposition for collision: exact shortcuts, CoACD in a killable subprocess, fallbacks.

A mesh gets its collision hulls from the first of these stages that applies (docs/decomposition.md
has the measurements behind the choices):

1. ``convex``: the mesh is convex (its volume equals its hull's, or, for a nearly closed surface,
   every vertex lies on its hull): one hull, exact.
2. ``convex-bodies``: the mesh is several connected bodies, each of them convex (models that were
   built from convex parts, e.g. V-HACD output or procedurally generated objects): one hull per
   body, exact, no CoACD.
3. ``coacd``: CoACD at :data:`DEFAULT_COACD` with its own time limit; a mesh of several bodies is
   decomposed body by body (:func:`coacd_inputs`: convex bodies keep their own hull). A mesh above
   ``simplify_above_faces`` faces is first quadric-decimated to ``simplify_to_faces`` faces for
   this input only (the visual and ray-cast mesh stay the full one).
4. ``coacd-coarse``: if stage 3 failed (crashed, or gave no hull with volume), a much coarser
   CoACD (:data:`COARSE_COACD`) with its own limit.
5. ``hull-per-body``: if that failed too, the convex hull of each connected body (of the whole mesh
   where no body has volume). Always succeeds.

The time limits are wall clocks, and a clock must not decide an object's hulls: a busy machine
would record a coarser decomposition (and so other labels) than an idle one. So a CoACD stage that
runs past its limit does *not* fall back: :func:`decompose_mesh` raises
:class:`DecompositionTimeout`, which generation records as the retryable scene status ``timeout``
(retried on every later run, counted in the manifest), and nothing of the object is written. Only
failures that do not depend on the clock (CoACD crashing, hulls without volume) take the fallbacks.
The limits are therefore not part of the dataset's settings hash: raising one on resume is allowed.

CoACD results are cached under a key made of the mesh bytes, the stage's parameters, the
simplification target and the CoACD version; a hit is one small ``.npz`` read (milliseconds). Cache
files are written under a temporary name and renamed, so a killed worker never leaves a
half-written entry, and concurrent workers computing the same entry just overwrite each other with
equal data. CoACD runs native code that cannot be interrupted, so it runs in a fresh ``python -c``
child (numpy and coacd only, about 0.3 s of start-up, one OpenMP thread so that its output and its
CPU time do not depend on the machine's cores), killed at the time limit.

:meth:`Decomposition.record` is what scene.json stores: the method, why a fallback was taken, the
face counts. It is identical for a cache hit and a fresh computation (no seconds, no "cache").
Hulls with no volume (coplanar or collinear points, slivers) are dropped because MuJoCo refuses to
compile them.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, Delaunay, QhullError, cKDTree

from jacquard.config.objects import DEFAULT_COACD, CoacdParams, DecompositionConfig
from jacquard.errors import JacquardError
from jacquard.io import atomic_path
from jacquard.objects.mesh import ObjectError

log = logging.getLogger(__name__)

CACHE_FORMAT = 2
# Volumes relative to the whole mesh's convex hull.
CONVEX_VOLUME_TOLERANCE = 1e-3
MIN_HULL_VOLUME_FRACTION = 1e-6
# An open surface counts as a (cracked) convex solid only if it covers nearly all of its hull.
CONVEX_AREA_COVERAGE = 0.99
CONVEX_SURFACE_TOLERANCE = 1e-5  # distance to the hull boundary, relative to the longest side
MAX_BODIES = 256  # more bodies than this: the mesh is decomposed whole, its bodies not tested one by one
FLAT_AREA_SHARE = 0.05  # bodies without volume covering more of the surface: decompose the mesh whole

_CHILD = """
import json, sys
import numpy as np
import coacd
coacd.set_log_level("error")
src, dst, params = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
parts = []
with np.load(src) as d:
    for i in range(int(d["count"])):
        parts += coacd.run_coacd(coacd.Mesh(d["vertices_%d" % i], d["faces_%d" % i]), **params)
np.savez(dst, **{"hull_%04d" % i: np.asarray(v, dtype=float) for i, (v, f) in enumerate(parts)})
"""


@dataclass(frozen=True)
class Decomposition:
    """Convex hulls (vertex arrays) and how they were obtained.

    ``method`` is the stage that made them: "convex", "convex-bodies", "coacd", "coacd-coarse" or
    "hull-per-body" ("builtin" for the procedural objects, which bring their own pieces).
    ``cached``, ``seconds`` (wall) and ``cpu_seconds`` (of the CoACD children) describe this call
    only and are not part of :meth:`record`.
    """

    hulls: list[np.ndarray]
    method: str
    seconds: float = 0.0
    cached: bool = False
    fallback_reason: str | None = None
    faces: int = 0
    simplified_faces: int | None = None
    cpu_seconds: float = 0.0

    def record(self) -> dict:
        """What scene.json records: the same whether the hulls were computed now or read from cache."""
        out: dict = {"method": self.method, "hulls": len(self.hulls), "faces": self.faces}
        if self.simplified_faces is not None:
            out["simplified_faces"] = self.simplified_faces
        if self.fallback_reason is not None:
            out["fallback_reason"] = self.fallback_reason
        return out


class DecompositionTimeout(JacquardError):
    """A CoACD stage ran past its wall-clock limit: a fact about this run's machine, not the object.

    Never turned into a fallback (that would let the clock choose the hulls); generation records the
    scene as ``timeout`` and retries it on the next run.
    """

    def __init__(self, name: str, stage: str, limit_s: float) -> None:
        self.name, self.stage, self.limit_s = name, stage, limit_s
        super().__init__(f"{name}: {stage} ran past its {limit_s:g} s time limit (the clock, not the "
                         "object: retried on the next run; raise objects.decomposition."
                         f"{'coarse_' if stage == 'coacd-coarse' else ''}time_limit_s if it keeps happening)")


class _StageFailed(Exception):
    """A CoACD run gave no hulls: ``reason`` ("ran past 60 s", "failed (exit 1)") says why."""

    def __init__(self, reason: str, detail: str = "", timed_out: bool = False, cpu: float = 0.0) -> None:
        super().__init__(reason)
        self.reason, self.detail, self.timed_out, self.cpu = reason, detail, timed_out, cpu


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


def cache_key(mesh: trimesh.Trimesh, params: CoacdParams, simplify_to: int | None = None) -> str:
    """The cache key of one CoACD stage: mesh bytes, parameters, simplification target, version."""
    payload = {
        "mesh": mesh_hash(mesh.vertices, mesh.faces),
        "params": params.model_dump(),
        "coacd": _coacd_version(),
        "format": CACHE_FORMAT,
    }
    if simplify_to is not None:
        payload["simplify_to"] = simplify_to
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _coacd_version() -> str:
    try:
        return metadata.version("coacd")
    except metadata.PackageNotFoundError:
        return "unknown"


def is_convex(mesh: trimesh.Trimesh) -> bool:
    """Whether the mesh bounds (up to small cracks) its own convex hull."""
    try:
        hull = mesh.convex_hull
        eq = ConvexHull(hull.vertices).equations
    except (QhullError, ValueError, IndexError):  # flat or degenerate: no volume, not a convex solid
        return False
    if hull.volume <= 0:
        return False
    if mesh.is_watertight and mesh.is_winding_consistent:
        return abs(abs(mesh.volume) - hull.volume) <= CONVEX_VOLUME_TOLERANCE * hull.volume
    if mesh.area < CONVEX_AREA_COVERAGE * hull.area:
        return False  # a real opening (a tray, a bowl): the hull would fill it
    tol = CONVEX_SURFACE_TOLERANCE * float(np.ptp(mesh.vertices, axis=0).max())
    points = np.vstack([mesh.vertices, mesh.triangles_center])
    return bool(np.all((points @ eq[:, :3].T + eq[:, 3]).max(axis=1) >= -tol))


def bodies(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """The mesh's connected bodies (faces joined by shared vertices), largest first."""
    parts = mesh.split(only_watertight=False, repair=False)
    return sorted(parts, key=lambda b: -len(b.faces)) if len(parts) else [mesh]


def convex_bodies(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh] | None:
    """The bodies of a mesh made of several convex bodies, or None when one is not convex."""
    parts = bodies(mesh)
    if not 1 < len(parts) <= MAX_BODIES:
        return None
    inverted = any(b.is_watertight and b.volume < 0 for b in parts)  # a cavity, not a solid
    return None if inverted or not all(is_convex(b) for b in parts) else parts


def coacd_inputs(
    mesh: trimesh.Trimesh, reference_volume: float
) -> tuple[list[np.ndarray], list[trimesh.Trimesh]]:
    """What the CoACD stage decomposes: (exact hulls of convex bodies, meshes to give CoACD).

    A mesh of several bodies (CAD models are often separately modelled, interpenetrating parts) is
    decomposed body by body: each convex body is its own hull, each other body goes to CoACD alone,
    and bodies without volume (stray triangles, decals) are dropped. If such flat bodies make up a
    real share of the surface (a solid modelled as separate sheets), the mesh goes to CoACD whole.
    """
    parts = bodies(mesh)
    if not 1 < len(parts) <= MAX_BODIES:
        return [], [mesh]
    solid, flat_area = [], 0.0
    for body in parts:
        if clean_hulls([body.vertices], reference_volume):
            solid.append(body)
        else:
            flat_area += float(body.area)
    if flat_area > FLAT_AREA_SHARE * float(mesh.area) or not solid:
        return [], [mesh]
    exact = [b.vertices for b in solid if is_convex(b) and not (b.is_watertight and b.volume < 0)]
    rest = [b for b in solid if not (is_convex(b) and not (b.is_watertight and b.volume < 0))]
    return exact, rest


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


def hulls_per_body(mesh: trimesh.Trimesh, reference_volume: float | None = None) -> list[np.ndarray]:
    """The convex hull of each connected body; the whole mesh's hull where no body has volume."""
    reference = mesh.convex_hull.volume if reference_volume is None else reference_volume
    hulls = clean_hulls([b.vertices for b in bodies(mesh)], reference)
    return hulls or clean_hulls([mesh.vertices], reference)


def simplified(mesh: trimesh.Trimesh, faces: int, passes: int = 3) -> trimesh.Trimesh:
    """Quadric decimation to about ``faces`` faces (fast-simplification; deterministic).

    One pass can stall well above the target (a finely subdivided mesh stopped at 22k of a 10k
    target), so it is repeated, at most ``passes`` times.
    """
    import fast_simplification

    vertices, triangles = np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces)
    for _ in range(passes):
        if len(triangles) <= faces * 1.05:
            break
        vertices, triangles = fast_simplification.simplify(vertices, triangles, target_count=int(faces))
    return trimesh.Trimesh(vertices, triangles, process=True)


def decompose_mesh(
    mesh: trimesh.Trimesh,
    config: DecompositionConfig | CoacdParams | None = None,
    *,
    cache_dir: str | Path | None = None,
    time_limit_s: float | None = None,
    name: str = "<mesh>",
) -> Decomposition:
    """Convex hulls covering ``mesh`` by the stages of the module docstring.

    ``config`` may be just the CoACD parameters (the other settings at their defaults);
    ``time_limit_s`` overrides the CoACD stage's limit. ``name`` (the source file) is used in log
    messages and errors. Raises :class:`ObjectError` only for a mesh without any volume, and
    :class:`DecompositionTimeout` when a CoACD stage runs past its limit (never a fallback).
    """
    if config is None:
        config = DecompositionConfig()
    elif isinstance(config, CoacdParams):
        config = DecompositionConfig(coacd=config)
    if time_limit_s is not None:
        config = config.model_copy(update={"time_limit_s": float(time_limit_s)})
    start = time.perf_counter()
    faces = len(mesh.faces)

    def done(hulls: list[np.ndarray], method: str, **kw: object) -> Decomposition:
        return Decomposition(hulls, method, time.perf_counter() - start, faces=faces, **kw)  # type: ignore[arg-type]

    reference = mesh.convex_hull.volume
    if is_convex(mesh):
        return done(clean_hulls([mesh.vertices], reference), "convex")
    parts = convex_bodies(mesh)
    if parts is not None:
        hulls = clean_hulls([b.vertices for b in parts], reference)
        if hulls:
            return done(hulls, "convex-bodies")

    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    simplify_to = (config.simplify_to_faces
                   if config.simplify_above_faces and faces > config.simplify_above_faces else None)
    prepared: list[tuple[list[np.ndarray], list[trimesh.Trimesh], int]] = []

    def source() -> tuple[list[np.ndarray], list[trimesh.Trimesh], int]:
        """(exact hulls, CoACD inputs, faces CoACD sees), made on first need (not on a cache hit)."""
        if not prepared:
            base = simplified(mesh, simplify_to) if simplify_to is not None else mesh
            exact, inputs = coacd_inputs(base, reference)
            prepared.append((exact, inputs, len(base.faces)))
        return prepared[0]

    reasons: list[str] = []
    cpu = 0.0
    stages = [("coacd", config.coacd, config.time_limit_s)]
    if config.coarse is not None:
        stages.append(("coacd-coarse", config.coarse, config.coarse_time_limit_s))
    for method, params, limit in stages:
        entry = root / f"{cache_key(mesh, params, simplify_to)}.npz"
        cached = _read_cache(entry)
        if cached is not None:
            hulls, input_faces = cached
            if hulls:
                return done(hulls, method, cached=True, fallback_reason=_reason(reasons),
                            simplified_faces=input_faces if simplify_to is not None else None)
            reasons.append(f"{method} produced no hull with volume")
            continue
        try:
            exact, inputs, input_faces = source()
            part_points, used = (_run_coacd([(b.vertices, b.faces) for b in inputs], params, limit)
                                 if inputs else ([], 0.0))
        except _StageFailed as failed:
            if failed.timed_out:
                raise DecompositionTimeout(name, method, limit) from None
            reason = f"{method} {failed.reason}"
            log.warning("%s: %s%s", name, reason, f" ({failed.detail})" if failed.detail else "")
            cpu += failed.cpu
            reasons.append(reason)
            continue
        cpu += used
        hulls = clean_hulls([*exact, *part_points], reference)
        _write_cache(entry, hulls, input_faces)
        if not hulls:
            reasons.append(f"{method} produced no hull with volume")
            continue
        return done(hulls, method, fallback_reason=_reason(reasons), cpu_seconds=cpu,
                    simplified_faces=input_faces if simplify_to is not None else None)

    hulls = hulls_per_body(mesh, reference)
    if not hulls:
        raise ObjectError(name, "the mesh has no volume: not even its convex hull can collide")
    return done(hulls, "hull-per-body", fallback_reason=_reason(reasons) or "no CoACD stage",
                cpu_seconds=cpu)


def _reason(reasons: list[str]) -> str | None:
    return "; ".join(reasons) if reasons else None


def run_coacd(mesh: trimesh.Trimesh, params: CoacdParams = DEFAULT_COACD,
              time_limit_s: float = 600.0) -> tuple[list[np.ndarray], float]:
    """One uncached CoACD run (benchmarks): its raw parts and the child's CPU seconds.

    Raises :class:`ObjectError` if it fails or runs past ``time_limit_s``.
    """
    try:
        return _run_coacd([(mesh.vertices, mesh.faces)], params, time_limit_s)
    except _StageFailed as failed:
        raise ObjectError("<mesh>", f"coacd {failed.reason}") from None


def _run_coacd(
    meshes: list[tuple[np.ndarray, np.ndarray]], params: CoacdParams, time_limit_s: float
) -> tuple[list[np.ndarray], float]:
    """CoACD on each (vertices, faces) in one child process, killed after ``time_limit_s`` seconds.

    Returns the parts of all of them and the child's CPU seconds.

    Raises :class:`_StageFailed` (with the CPU seconds spent).
    """
    with tempfile.TemporaryDirectory(prefix="jacquard-coacd-") as tmp:
        src, dst, err = Path(tmp) / "in.npz", Path(tmp) / "out.npz", Path(tmp) / "err.txt"
        arrays = {}
        for i, (vertices, faces) in enumerate(meshes):
            arrays[f"vertices_{i}"] = np.asarray(vertices, dtype=float)
            arrays[f"faces_{i}"] = np.asarray(faces, dtype=np.int32)
        np.savez(src, count=np.array(len(meshes)), **arrays)
        cmd = [sys.executable, "-c", _CHILD, str(src), str(dst), json.dumps(params.model_dump())]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        with open(err, "wb") as stderr:
            child = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=stderr, env=env)
        status, cpu, timed_out = _wait(child, time_limit_s)
        if timed_out:
            raise _StageFailed(f"ran past {time_limit_s:g} s", timed_out=True, cpu=cpu)
        if status != 0 or not dst.exists():
            tail = err.read_text(errors="replace").strip().splitlines()[-3:]
            raise _StageFailed(f"failed (exit {status})", " | ".join(tail), cpu=cpu)
        with np.load(dst) as out:
            return [out[k] for k in sorted(out.files)], cpu


def _wait(child: subprocess.Popen, time_limit_s: float) -> tuple[int, float, bool]:
    """Wait for ``child`` (killing it at the limit): exit code, its CPU seconds, whether killed."""
    deadline = time.monotonic() + time_limit_s
    pause = 0.005
    timed_out = False
    while True:
        pid, status, usage = os.wait4(child.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() >= deadline:
            child.kill()
            pid, status, usage = os.wait4(child.pid, 0)
            timed_out = True
            break
        time.sleep(min(pause, max(deadline - time.monotonic(), 0.0)))
        pause = min(pause * 2, 0.05)
    child.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait again
    return child.returncode, usage.ru_utime + usage.ru_stime, timed_out


def _read_cache(entry: Path) -> tuple[list[np.ndarray], int] | None:
    """The cached hulls and the faces CoACD saw, or None on a miss or an unreadable entry."""
    try:
        with np.load(entry) as data:
            count = int(data["count"])
            return [data[f"hull_{i:04d}"] for i in range(count)], int(data["input_faces"])
    except (OSError, KeyError, ValueError, EOFError):
        return None


def _write_cache(entry: Path, hulls: list[np.ndarray], input_faces: int) -> None:
    arrays = {f"hull_{i:04d}": h for i, h in enumerate(hulls)}
    _atomic(entry, lambda f: np.savez(f, count=np.array(len(hulls)),
                                      input_faces=np.array(input_faces), **arrays))


def _atomic(path: Path, write: object) -> None:
    """Write atomically (:func:`jacquard.io.atomic_path`): a temporary file, then a rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        write(f)  # type: ignore[operator]


# --- how well hulls cover a mesh (benchmarks, docs/decomposition.md) -------------------------------


def coverage(mesh: trimesh.Trimesh, hulls: list[np.ndarray], samples: int = 10_000,
             seed: int = 0) -> dict[str, float]:
    """How closely ``hulls`` follow ``mesh``, distances relative to the mesh's longest side.

    * ``miss_p95``: 95th percentile of how far mesh surface points lie outside every hull (0 when
      the hulls cover the whole surface);
    * ``excess_p95`` / ``excess_mean``: how far the hulls' outer surface stands off the mesh
      surface (points of a hull inside another hull, or inside a closed mesh, do not count; the
      mean counts them as 0), the thickness of material a gripper would touch that is not there;
    * for a closed mesh, ``vol_cover`` (share of the mesh's volume inside the hulls) and
      ``vol_excess`` (hull volume outside the mesh, relative to the mesh's volume).
    """
    rng = np.random.default_rng(seed)
    scale = float(np.ptp(mesh.vertices, axis=0).max())
    tris = [Delaunay(h) for h in hulls]
    points, _ = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    miss = np.zeros(len(points))
    out = ~_inside(points, tris)
    if out.any():
        planes = [ConvexHull(h).equations for h in hulls]
        best = np.full(int(out.sum()), np.inf)
        for eq in planes:
            np.minimum(best, (points[out] @ eq[:, :3].T + eq[:, 3]).max(axis=1), out=best)
        miss[out] = np.maximum(best, 0.0) / scale
    meshes = [trimesh.convex.convex_hull(h) for h in hulls]
    areas = np.array([m.area for m in meshes])
    counts = rng.multinomial(samples, areas / areas.sum())
    solid = bool(mesh.is_watertight and mesh.is_winding_consistent)
    outer = []
    for i, (m, c) in enumerate(zip(meshes, counts, strict=True)):
        if c:
            p, fi = trimesh.sample.sample_surface(m, int(c), seed=seed + i + 1)
            pushed = p + m.face_normals[fi] * 1e-3 * scale  # a face shared with a neighbour lands in it
            outer.append(p[~_inside(pushed, tris, skip=i)])
    shell = np.vstack(outer) if outer else np.zeros((0, 3))
    if solid and len(shell):
        shell = shell[~mesh.contains(shell)]
    excess = _surface_distance(mesh, shell, seed) / scale if len(shell) else np.zeros(0)
    result = {
        "miss_p95": float(np.quantile(miss, 0.95)),
        "excess_p95": float(np.quantile(np.concatenate([excess, np.zeros(samples - len(excess))]), 0.95)),
        "excess_mean": float(excess.sum() / samples),
    }
    if solid:
        lo = np.minimum(mesh.bounds[0], np.min([h.min(axis=0) for h in hulls], axis=0))
        hi = np.maximum(mesh.bounds[1], np.max([h.max(axis=0) for h in hulls], axis=0))
        q = rng.uniform(lo, hi, size=(samples * 5, 3))
        in_mesh, in_hulls = mesh.contains(q), _inside(q, tris)
        result["vol_cover"] = float((in_mesh & in_hulls).sum() / max(in_mesh.sum(), 1))
        result["vol_excess"] = float((in_hulls & ~in_mesh).sum() / max(in_mesh.sum(), 1))
    return result


def _inside(points: np.ndarray, tris: list[Delaunay], skip: int | None = None) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for i, tri in enumerate(tris):
        if i != skip and not inside.all():
            rest = ~inside
            inside[rest] = tri.find_simplex(points[rest]) >= 0
    return inside


def _surface_distance(mesh: trimesh.Trimesh, points: np.ndarray, seed: int, dense: int = 50_000,
                      k: int = 8) -> np.ndarray:
    """Distance to the mesh surface: exact to the triangles of the ``k`` nearest dense samples."""
    where, face = trimesh.sample.sample_surface(mesh, dense, seed=seed + 99)
    _, idx = cKDTree(where).query(points, k=k)
    triangles = mesh.triangles[face[idx].reshape(-1)]
    repeated = np.repeat(points, k, axis=0)
    closest = trimesh.triangles.closest_point(triangles, repeated)
    return np.linalg.norm(closest - repeated, axis=1).reshape(-1, k).min(axis=1)
