"""Normalisation as in the Jacquard paper: a random size, a mass that follows from it, mass properties.

* Size: the longest side of the axis-aligned bounding box is drawn from a range (default [8, 90] cm)
  by a size law: ``uniform`` (the paper's words), ``log-uniform`` (closest to the object sizes of
  the real Jacquard samples, the default: see docs/objects.md) or ``metric`` (the mesh's own size,
  where its source gives a unit, clamped to the range). With ``gripper_fit``, a size at which no
  part of the object is thin enough for the gripper anywhere is redrawn from the law
  (the count is recorded), so no scene is spent on an object too big to grasp.
* Mass: **linear in the longest side** through the paper's two anchors, 80 g at 8 cm and 900 g at
  90 cm. With these defaults the line is exactly ``mass [kg] = longest side [m] × 1 kg/m``. Outside the
  anchors (a custom size range) the same line is extrapolated, floored at 1 g.
* Density is uniform and chosen so that the total mass matches; centre of mass and inertia follow.
  A watertight mesh gives them exactly (trimesh's divergence-theorem integrals). A non-watertight
  mesh has no inside, so its solid is taken to be the union of its collision hulls (what the
  simulator collides with anyway): exact for a single hull, and for several hulls (which may
  overlap) integrated on a regular grid of ~250k cells: within about 1% of the exact values for
  compact shapes, a few percent for thin walls (measured on the built-in set).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from jacquard.config.objects import SIZE_LAWS, ObjectConfig

MIN_MASS_KG = 1e-3
GRASPABLE_QUANTILE = 0.05  # the thinnest 5% of the surface (by area) is where a gripper may close
THICKNESS_SAMPLES = 2000
SIDEWAYS_COS = 0.5  # surfaces within 60° of the thinnest axis face up or down at rest
FINGER_GAP = 1e-3  # a finger beside a surface, as a share of the longest side
MAX_SAMPLE_FACTOR = 16  # a flat object's sideways surface is sampled with up to this many × the points
# Pads closing along a span hold only where the far surface faces back along it. A point contact of
# friction 1 (the pads', GripperConfig.finger_friction) holds within 45°; a flat pad lets the object
# turn into it as it closes, and trials hold bread and a duck at sizes a 45° rule turns down, so the
# rule allows 60° (docs/objects.md, "Pads that face each other").
ANTIPODAL_COS = 0.5  # cos 60°
_GRID_CELLS = 250_000
_MIN_CELLS_PER_AXIS = 12


@dataclass(frozen=True)
class MassProperties:
    """A uniformly dense solid: mass (kg), volume (m³), centre of mass, inertia about the centre of mass.

    ``method`` records where the numbers came from ("mesh", "hull" or "hull-union-grid").
    """

    mass: float
    volume: float
    com: np.ndarray
    inertia: np.ndarray
    method: str

    def with_mass(self, mass: float) -> MassProperties:
        """The same solid with its density scaled so that it weighs ``mass`` (inertia is linear in it)."""
        return MassProperties(mass, self.volume, self.com, self.inertia * (mass / self.mass), self.method)


def canonical_frame(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """Offset and factor that centre the bounding box at the origin and make its longest side 1.

    Decomposition runs in this frame, so its cache does not depend on the randomly drawn size.
    """
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return -(lo + hi) / 2.0, 1.0 / float((hi - lo).max())


@dataclass(frozen=True)
class SizeDraw:
    """The drawn longest side (m) and how it came about (recorded in scene.json)."""

    longest_side: float
    law: str
    redraws: int = 0
    fits: bool | None = None  # thin enough somewhere for the gripper (None: not checked)
    own_size: float | None = None  # the mesh's own longest side in metres, where known
    fits_view: bool | None = None  # small enough to be framed whole (None: not checked)

    def to_dict(self) -> dict:
        d = {"law": self.law, "longest_side_m": self.longest_side, "redraws": self.redraws,
             "fits_gripper": self.fits, "own_size_m": self.own_size}
        if self.fits_view is not None:  # records made before framing have no such key
            d["fits_view"] = self.fits_view
        return d


def given_size(longest_side: float) -> SizeDraw:
    """A size fixed by the caller (a recorded object being rebuilt)."""
    return SizeDraw(float(longest_side), "given")


def draw_longest_side(rng: np.random.Generator, size_range: tuple[float, float], law: str) -> float:
    """One longest side in metres from ``size_range``: uniform, or uniform in its logarithm."""
    lo, hi = size_range
    if law == "uniform":
        return float(rng.uniform(lo, hi))
    if law == "log-uniform":
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    raise ValueError(f"size law {law!r} draws no random size (use one of {SIZE_LAWS})")


def largest_fitting(fits: Callable[[float], bool], lo: float, hi: float, steps: int = 40) -> float:
    """The largest size in ``[lo, hi]`` that ``fits`` (monotone: what fits, fits smaller too); below
    ``lo`` where even ``lo`` does not."""
    if fits(hi):
        return hi
    if not fits(lo):
        return lo / 2
    for _ in range(steps):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def draw_size(rng: np.random.Generator, config: ObjectConfig, *, own_size_m: float | None,
              min_part_width: float | None,
              fits_view: Callable[[float], bool] | None = None) -> SizeDraw:
    """The longest side of one object by the size settings of ``config`` (``size_law``,
    ``size_range_m``, ``gripper_fit``, ``fit_width_m``, ``max_size_redraws``).

    ``min_part_width`` is the object's :func:`graspable_width` at longest side 1 (None: not known,
    no fit check); ``fits_view(size)`` says whether it can be framed whole at that size (None: not
    checked; ``jacquard.framing.view_fit``). ``metric`` uses ``own_size_m`` clamped to the range (a
    ValueError when unknown), never redrawn. A random size that fails a check (with
    ``config.gripper_fit``, a size at which even the narrowest part is wider than ``config.fit_width_m``;
    one too large for the view) is redrawn, at most ``config.max_size_redraws`` times; then it is drawn from
    the law restricted to the sizes that pass (what endless redrawing would give; recorded as
    ``max_redraws + 1``). Only an object that fails even at the smallest size keeps its first draw
    (and is then reported ungraspable at its size, or fails to be framed).
    """
    lo, hi = config.size_range_m

    def grips(size: float) -> bool | None:
        return None if min_part_width is None else bool(min_part_width * size <= config.fit_width_m)

    def viewed(size: float) -> bool | None:
        return None if fits_view is None else bool(fits_view(size))

    def passes(size: float) -> bool:
        return (not config.gripper_fit or grips(size) is not False) and viewed(size) is not False

    def made(size: float, redraws: int) -> SizeDraw:
        return SizeDraw(size, config.size_law, redraws, grips(size), own_size_m, viewed(size))

    if config.size_law == "metric":
        if own_size_m is None:
            raise ValueError("the metric size law needs the mesh's unit (ShapeNetSem's, or --unit for "
                             "a folder of meshes)")
        return made(float(np.clip(own_size_m, lo, hi)), 0)
    first = draw_longest_side(rng, config.size_range_m, config.size_law)
    if passes(first):
        return made(first, 0)
    for redraw in range(1, config.max_size_redraws + 1):
        size = draw_longest_side(rng, config.size_range_m, config.size_law)
        if passes(size):
            return made(size, redraw)
    largest = hi
    if config.gripper_fit and min_part_width is not None:
        largest = min(largest, config.fit_width_m / min_part_width)
    if fits_view is not None and largest >= lo:
        largest = largest_fitting(fits_view, lo, largest)
    if largest >= lo:  # the law restricted to the sizes that pass: what endless redrawing would give
        size = draw_longest_side(rng, (lo, min(hi, largest)), config.size_law)
        return made(size, config.max_size_redraws + 1)
    return made(first, config.max_size_redraws)


def footprint_and_height(vertices: np.ndarray) -> tuple[float, float]:
    """The diagonal of the two longest bounding-box sides and the shortest side: the object's
    footprint and height when it rests on its flattest side (what the view fit tests)."""
    a, b, c = sorted(np.ptp(np.asarray(vertices, dtype=float), axis=0), reverse=True)
    return float(np.hypot(a, b)), float(c)


def graspable_width(mesh: trimesh.Trimesh, quantile: float = GRASPABLE_QUANTILE,
                    samples: int = THICKNESS_SAMPLES) -> float:
    """How thin the object is where a gripper from above can close on it: a low quantile of its
    local thickness across sideways surfaces.

    The local thickness at a surface point is the distance to the nearest surface along its normal,
    either way (a ray inwards crosses a solid wall; outwards, from a cavity's wall, it crosses the
    cavity), which is what a parallel gripper must span there. Grasps are seen from above, so they
    close roughly horizontally, and an object comes to rest on its flattest side: only surfaces
    facing sideways count (more than 60° from the object's thinnest principal axis), since a book
    lying flat cannot be grasped across its thickness. A flat object has little sideways surface, so
    more points are drawn until enough of it is sampled; one with none at all is a sheet, as wide as
    it is long. A span counts only where a finger can stand on both its sides, coming down that axis
    from one way or the other (:func:`open_along`): a closed can's shell or the face between two
    overlapping pieces is crossed, not gripped, so the ray goes on to the next surface with open
    space beyond it. And only where the far surface faces back along the span within 60°
    (``ANTIPODAL_COS``): two pads pressing on a rounded corner from across a box squeeze it out, they
    do not hold it. A low quantile by area, not the minimum, so that a sliver or a sharp
    edge does not make a big object look graspable. Deterministic (fixed sample seeds); in the mesh's
    units.
    """
    scale = float(np.ptp(mesh.vertices, axis=0).max())
    points, normals, thinnest = sideways_samples(mesh, samples)
    if not len(points):  # nothing faces sideways: a sheet; as wide as it is long
        return scale
    eps = 1e-4 * scale
    beside = FINGER_GAP * scale  # where a finger touching the surface stands
    hits = np.full(len(points), np.inf)
    for sign in (-1.0, 1.0):
        directions = sign * normals
        starts = np.flatnonzero(open_along(mesh, points - directions * beside, thinnest))
        ahead = directions[starts]
        origins = points[starts] + ahead * eps  # rays only where a finger can start
        where, ray, tri = mesh.ray.intersects_location(origins, ahead, multiple_hits=True)
        distance = np.einsum("ij,ij->i", where - origins[ray], ahead[ray]) + eps
        facing = np.abs(np.einsum("ij,ij->i", mesh.face_normals[tri], ahead[ray])) >= ANTIPODAL_COS
        spans = (distance > eps) & facing
        where, point, distance = where[spans], starts[ray[spans]], distance[spans]  # point: index into points
        ends_open = open_along(mesh, where + directions[point] * beside, thinnest)
        np.minimum.at(hits, point[ends_open], distance[ends_open])
    if not np.isfinite(hits).any():  # nothing opposite anywhere: as wide as it is long
        return scale
    return float(np.quantile(np.where(np.isfinite(hits), hits, scale), quantile))


def sideways_samples(mesh: trimesh.Trimesh, samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points and normals of the sideways surfaces (uniform by area; at least ``samples // 10`` of
    them where up to ``MAX_SAMPLE_FACTOR`` × ``samples`` draws find that many), and the thinnest
    principal axis of the whole surface (the resting axis)."""
    points, faces = trimesh.sample.sample_surface(mesh, samples, seed=0)
    thinnest = np.linalg.eigh(np.cov((points - points.mean(axis=0)).T))[1][:, 0]
    normals = mesh.face_normals[faces]
    sideways = np.abs(normals @ thinnest) < SIDEWAYS_COS
    wanted = samples // 10
    if sideways.sum() < wanted:
        factor = min(MAX_SAMPLE_FACTOR, int(np.ceil(wanted / max(int(sideways.sum()), 1))))
        points, faces = trimesh.sample.sample_surface(mesh, samples * factor, seed=1)
        normals = mesh.face_normals[faces]
        sideways = np.abs(normals @ thinnest) < SIDEWAYS_COS
    return points[sideways], normals[sideways], thinnest


def open_along(mesh: trimesh.Trimesh, places: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Whether a finger can reach each place along ``axis`` from one way or the other: a ray from
    it meets no surface (inside the solid or in a closed cavity, both ways are blocked)."""
    reachable = np.zeros(len(places), dtype=bool)
    if not len(places):
        return reachable
    for sign in (-1.0, 1.0):
        reachable |= ~mesh.ray.intersects_any(places, np.tile(sign * axis, (len(places), 1)))
    return reachable


def mass_from_size(
    longest: float,
    anchors: tuple[tuple[float, float], tuple[float, float]] = ((0.08, 0.08), (0.90, 0.90)),
) -> float:
    """Mass in kg for a longest side in metres: the line through two (size m, mass kg) anchors."""
    (s0, m0), (s1, m1) = anchors
    mass = m0 + (longest - s0) * (m1 - m0) / (s1 - s0)
    return max(float(mass), MIN_MASS_KG)


def mass_properties(mesh: trimesh.Trimesh, hulls: list[np.ndarray]) -> MassProperties:
    """Unit-density (1 kg/m³) mass properties of the solid the mesh bounds (see the module notes)."""
    if mesh.is_watertight and mesh.is_winding_consistent and abs(mesh.volume) > 0:
        solid = mesh
        if mesh.volume < 0:  # consistently wound inside out: flip, or every integral changes sign
            solid = mesh.copy()
            solid.invert()
        return _from_trimesh(solid, "mesh")
    if len(hulls) == 1:
        return _from_trimesh(trimesh.convex.convex_hull(hulls[0]), "hull")
    return _union_on_grid(hulls)


def _from_trimesh(solid: trimesh.Trimesh, method: str) -> MassProperties:
    props = solid.mass_properties  # density 1: mass == volume
    volume = float(props["volume"])
    return MassProperties(
        volume, volume, np.asarray(props["center_mass"]), np.asarray(props["inertia"]), method
    )


def _union_on_grid(hulls: list[np.ndarray]) -> MassProperties:
    """Mass properties of a union of convex hulls (overlaps counted once) from cell centres.

    The cells tile the hulls' bounding box exactly (a whole number of cells per axis), so faces on
    the box are integrated without bias; only faces inside it carry a sub-cell error.
    """
    equations = [ConvexHull(h).equations for h in hulls]
    boxes = [(h.min(axis=0), h.max(axis=0)) for h in hulls]
    lo = np.min([h.min(axis=0) for h in hulls], axis=0)
    hi = np.max([h.max(axis=0) for h in hulls], axis=0)
    extents = hi - lo
    target = min((np.prod(extents) / _GRID_CELLS) ** (1 / 3), extents.min() / _MIN_CELLS_PER_AXIS)
    counts = np.maximum(np.ceil(extents / target).astype(int), 1)
    step = extents / counts
    axes = [lo[i] + (np.arange(counts[i]) + 0.5) * step[i] for i in range(3)]
    grid_yz = np.stack(np.meshgrid(axes[1], axes[2], indexing="ij"), axis=-1).reshape(-1, 2)
    total = 0
    first = np.zeros(3)
    second = np.zeros((3, 3))
    for x in axes[0]:  # one slab at a time keeps memory small
        pts = np.column_stack([np.full(len(grid_yz), x), grid_yz])
        inside = np.zeros(len(pts), dtype=bool)
        for eq, (h_lo, h_hi) in zip(equations, boxes, strict=True):
            if not h_lo[0] <= x <= h_hi[0]:
                continue
            near = np.flatnonzero(np.all((grid_yz >= h_lo[1:]) & (grid_yz <= h_hi[1:]), axis=1))
            near = near[~inside[near]]
            inside[near] = np.all(pts[near] @ eq[:, :3].T + eq[:, 3] <= 0.0, axis=1)
        p = pts[inside]
        total += len(p)
        first += p.sum(axis=0)
        second += p.T @ p
    if total == 0:
        raise ValueError("hulls enclose no volume")
    volume = total * float(np.prod(step))
    com = first / total
    cov = second / total - np.outer(com, com) + np.diag(step**2 / 12.0)  # each cell's own spread
    inertia = volume * (np.trace(cov) * np.eye(3) - cov)
    return MassProperties(volume, volume, com, inertia, "hull-union-grid")
