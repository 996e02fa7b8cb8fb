"""The built-in procedural object set: the default source, so everything runs with no download.

Object ``i`` of seed ``s`` is drawn from its own random stream ``default_rng([s, i])``, so it is the
same whatever the number of objects asked for. Families cycle with the index (object 0 is a box,
object 3 a mug, …), so any ``builtin:N`` with ``N >= len(FAMILIES)`` holds every family.

Every shape is built as a union of convex pieces. The pieces are its exact collision hulls (no
decomposition needed) and the visual mesh is their boolean union computed by manifold3d, a
watertight surface with no inner faces, so ray casting and rendering see the true outer surface
and mass properties come from the exact solid. Sizes here are arbitrary (about one unit):
normalisation rescales every object anyway.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from jacquard.objects.decompose import clean_hulls

Pieces = list[np.ndarray]
_WELD = 1e-4


@dataclass(frozen=True)
class BuiltinShape:
    """A procedural object: its convex pieces (hull vertex arrays) and their union as a mesh."""

    index: int
    seed: int
    family: str
    pieces: Pieces
    mesh: trimesh.Trimesh

    @property
    def name(self) -> str:
        return builtin_name(self.index, self.family)


# --- convex building blocks (point sets whose hull is the piece) ---------------------------------


def _box(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
    return lo + corners * (hi - lo)


def _prism(radius: float, z0: float, z1: float, sides: int = 32) -> np.ndarray:
    """A regular polygonal cylinder along z."""
    a = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = np.column_stack([radius * np.cos(a), radius * np.sin(a)])
    return np.vstack([np.column_stack([ring, np.full(sides, z)]) for z in (z0, z1)])


def _arc_tube(
    centre: np.ndarray, u: np.ndarray, v: np.ndarray, radius: float, phi: np.ndarray, tube: float
) -> Pieces:
    """A tube of radius ``tube`` along the circular arc ``centre + radius (cos φ u + sin φ v)``.

    One convex piece per segment between consecutive angles of ``phi``: the hull of two
    cross-sections, each segment stretched by 5% at both ends so that neighbours overlap (pieces
    that merely touch leave coincident faces that a boolean union keeps apart).
    """
    w = np.cross(u, v)
    ring = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)

    def section(angle: float) -> np.ndarray:
        radial = np.cos(angle) * u + np.sin(angle) * v
        return centre + radius * radial + tube * (np.outer(np.cos(ring), radial) + np.outer(np.sin(ring), w))

    pieces = []
    for a0, a1 in itertools.pairwise(phi):
        pad = 0.05 * (a1 - a0)
        pieces.append(np.vstack([section(a0 - pad), section(a1 + pad)]))
    return pieces


def _annulus_wedges(r_in: float, r_out: float, z0: float, z1: float, wedges: int = 16) -> Pieces:
    """A thick-walled tube along z as convex wedges that overlap slightly (so the union is clean)."""
    step = 2 * np.pi / wedges
    pieces = []
    for k in range(wedges):
        a0, a1 = k * step - 0.02 * step, (k + 1) * step + 0.02 * step
        outer = np.linspace(a0, a1, 3)
        xy = np.vstack(
            [
                np.column_stack([r_out * np.cos(outer), r_out * np.sin(outer)]),
                [[r_in * np.cos(a0), r_in * np.sin(a0)], [r_in * np.cos(a1), r_in * np.sin(a1)]],
            ]
        )
        pieces.append(np.vstack([np.column_stack([xy, np.full(len(xy), z)]) for z in (z0, z1)]))
    return pieces


# --- families ------------------------------------------------------------------------------------


def _family_box(rng: np.random.Generator) -> Pieces:
    half = rng.uniform(0.15, 0.5, size=3)
    return [_box(-half, half)]


def _family_cylinder(rng: np.random.Generator) -> Pieces:
    radius, height = rng.uniform(0.1, 0.5), rng.uniform(0.3, 1.0)
    return [_prism(radius, -height / 2, height / 2)]


def _family_superellipsoid(rng: np.random.Generator) -> Pieces:
    """Barr's superellipsoid; exponents ≤ 2 keep it convex (from boxy 0.2 to pinched-diamond 1.6)."""
    radii = rng.uniform(0.2, 0.5, size=3)
    e1, e2 = rng.uniform(0.2, 1.6, size=2)
    eta = np.linspace(-np.pi / 2, np.pi / 2, 25)
    omega = np.linspace(-np.pi, np.pi, 48, endpoint=False)
    eta, omega = np.meshgrid(eta, omega, indexing="ij")

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    x = radii[0] * spow(np.cos(eta), e1) * spow(np.cos(omega), e2)
    y = radii[1] * spow(np.cos(eta), e1) * spow(np.sin(omega), e2)
    z = radii[2] * spow(np.sin(eta), e1)
    return [np.unique(np.column_stack([x.ravel(), y.ravel(), z.ravel()]), axis=0)]


def _family_mug(rng: np.random.Generator) -> Pieces:
    """An open cup (wall wedges on a base disc) with a C handle whose ends sink into the wall."""
    radius, height = rng.uniform(0.25, 0.4), rng.uniform(0.5, 1.0)
    wall = rng.uniform(0.06, 0.12) * radius
    base = rng.uniform(0.05, 0.1) * height
    pieces = _annulus_wedges(radius - wall, radius, 0.0, height) + [_prism(radius - wall / 2, 0.0, base)]
    arc, tube = rng.uniform(0.25, 0.4) * height, rng.uniform(0.3, 0.5) * wall + 0.02
    centre = np.array([radius - wall / 2, 0.0, height / 2])
    x, z = np.eye(3)[0], np.eye(3)[2]
    return pieces + _arc_tube(centre, x, z, arc, np.linspace(-np.pi / 2, np.pi / 2, 9), tube)


def _family_ring(rng: np.random.Generator) -> Pieces:
    """A torus lying flat (a ring, a donut, a roll of tape)."""
    major, minor = rng.uniform(0.3, 0.5), rng.uniform(0.05, 0.15)
    x, y = np.eye(3)[0], np.eye(3)[1]
    return _arc_tube(np.zeros(3), x, y, major, np.linspace(0.0, 2 * np.pi, 21), minor)


def _family_lumps(rng: np.random.Generator) -> Pieces:
    """3–6 random convex lumps, each centred inside an earlier one so the union is one piece."""
    pieces: Pieces = []
    centres: list[np.ndarray] = []
    radii: list[float] = []
    for _ in range(int(rng.integers(3, 7))):
        axes = rng.uniform(0.12, 0.3, size=3)
        if centres:
            k = int(rng.integers(len(centres)))
            direction = rng.normal(size=3)
            centre = centres[k] + 0.7 * radii[k] * direction / np.linalg.norm(direction)
        else:
            centre = np.zeros(3)
        points = rng.normal(size=(40, 3))
        points /= np.linalg.norm(points, axis=1, keepdims=True)
        rotation = Rotation.from_quat(rng.normal(size=4)).as_matrix()
        pieces.append(centre + (points * axes) @ rotation.T)
        centres.append(centre)
        radii.append(float(axes.min()))
    return pieces


def _family_plate(rng: np.random.Generator) -> Pieces:
    length = rng.uniform(0.6, 1.0)
    half = np.array([length, rng.uniform(0.3, 0.8) * length, rng.uniform(0.03, 0.08) * length]) / 2
    return [_box(-half, half)]


def _family_rod(rng: np.random.Generator) -> Pieces:
    """A long thin cylinder (pen, dowel, handle)."""
    radius = rng.uniform(0.025, 0.07)
    return [_prism(radius, -0.5, 0.5, sides=16)]


def _family_profile(rng: np.random.Generator) -> Pieces:
    """An extruded L, T or U section made of overlapping bars."""
    t, a, b = rng.uniform(0.08, 0.2), rng.uniform(0.5, 1.0), rng.uniform(0.4, 1.0)
    depth = rng.uniform(0.15, 0.6)
    letter = "LTU"[int(rng.integers(3))]
    if letter == "L":
        bars = [((0, 0), (a, t)), ((0, 0), (t, b))]
    elif letter == "T":
        bars = [((-a / 2, b - t), (a / 2, b)), ((-t / 2, 0), (t / 2, b))]
    else:
        bars = [((0, 0), (a, t)), ((0, 0), (t, b)), ((a - t, 0), (a, b))]
    return [_box([x0, y0, 0.0], [x1, y1, depth]) for (x0, y0), (x1, y1) in bars]


FAMILIES: dict[str, Callable[[np.random.Generator], Pieces]] = {
    "box": _family_box,
    "cylinder": _family_cylinder,
    "superellipsoid": _family_superellipsoid,
    "mug": _family_mug,
    "ring": _family_ring,
    "lumps": _family_lumps,
    "plate": _family_plate,
    "rod": _family_rod,
    "profile": _family_profile,
}
_FAMILY_NAMES = tuple(FAMILIES)


def builtin_family(index: int) -> str:
    return _FAMILY_NAMES[index % len(_FAMILY_NAMES)]


def builtin_name(index: int, family: str | None = None) -> str:
    """``builtin-0003-mug``: the object id used in dataset file names."""
    return f"builtin-{index:04d}-{family or builtin_family(index)}"


def builtin_shape(index: int, seed: int = 0) -> BuiltinShape:
    """Object ``index`` of the built-in set drawn with ``seed`` (deterministic, independent of N)."""
    if index < 0:
        raise ValueError(f"built-in object index must be >= 0, not {index}")
    family = builtin_family(index)
    rng = np.random.default_rng([seed, index])
    # Welding points to a 1e-4 grid keeps qhull from emitting zero-area slivers between near-duplicates.
    raw = [np.unique(np.round(p / _WELD) * _WELD, axis=0) for p in FAMILIES[family](rng)]
    hull_meshes = [trimesh.convex.convex_hull(p) for p in raw]
    pieces = clean_hulls([m.vertices for m in hull_meshes], sum(m.volume for m in hull_meshes))
    if len(hull_meshes) == 1:
        mesh = hull_meshes[0]
    else:
        # Not re-processed: merging manifold's float32 vertices could pinch its watertight surface.
        mesh = trimesh.boolean.union(hull_meshes, engine="manifold", check_volume=False)
    return BuiltinShape(index, seed, family, pieces, mesh)
