"""Normalisation as in the Jacquard paper: a random size, a mass that follows from it, mass properties.

* Size: the longest side of the axis-aligned bounding box is drawn uniformly from a range
  (default [8, 90] cm).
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

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

MIN_MASS_KG = 1e-3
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


def draw_longest_side(rng: np.random.Generator, size_range: tuple[float, float]) -> float:
    """Longest bounding-box side in metres, uniform over ``size_range``."""
    lo, hi = size_range
    return float(rng.uniform(lo, hi))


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
