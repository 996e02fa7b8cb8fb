"""The built-in procedural object set: the default source, so everything runs with no download.

Object ``i`` of seed ``s`` is drawn from its own random stream ``default_rng([s, i])``, so it is the
same whatever the number of objects asked for. Families cycle with the index (object 0 is a box,
object 3 a mug, …), so any ``builtin:N`` with ``N >= len(FAMILIES)`` holds every family.

**Built at its size.** A shape is built for a given longest bounding-box side ``L`` (metres, drawn
first by :func:`~jacquard.objects.source.prepare_object`), the way real objects come: the overall
extent follows ``L`` but the parts a parallel-jaw gripper closes on (plate thickness, rod diameter,
handle and rim thickness, wall thickness, …) are drawn in absolute metres, a few centimetres,
whatever ``L``. Proportional rescaling would make a 90 cm object 90 cm thick everywhere, wider than
the 10 cm gripper. The same ``(index, seed, L)`` always gives the identical shape.

The graspable part must also be graspable *where the object comes to rest* and *near its centre of
mass*, because a Jacquard grasp approaches along the surface normal (from above on a flat top)
and closes horizontally, and the jaws hold a heavy object only if it hangs roughly under them
(a 90 cm object weighs 0.9 kg; the pads resist well under 1 N·m of twist). A 90 cm board lying
flat, a wide disc or a wide lens shape has its thin side vertical: no horizontal chord of it fits
between the jaws. So the families are built so that, in every likely rest pose, some horizontal
width of at most 8 cm passes near the centre of mass (per family, in metres; ``dims`` records the
drawn values; bounds are for ``L >= 8 cm``, smaller objects cap them at fractions of ``L``):

============== ===============================================================================
box            a bar ``L × w × t``, both smaller sides in [0.02, 0.08] (capped at ``L``)
cylinder       diameter in [0.02, 0.08] and height ``L`` (bottle, can, pole); when the drawn
               diameter exceeds ``L`` (``L < 8 cm``) a puck of diameter ``L``, height ≥ 0.3 ``L``
superellipsoid a cigar: long axis ``L``, both other axes in [0.03, 0.08]
mug            up to ``L`` = 0.25 m a cup: wall and base thickness in [0.005, 0.03], a side handle
               of tube thickness [0.01, 0.03]; above, a self-righting basket (round belly, heavy
               base) whose bail, tube thickness [0.01, 0.03], arches over its centre of mass; wall
               in [0.005, 0.03], at most 0.03 ``L``
ring           a flat torus, tube thickness in [0.01, 0.04]; above ``L`` = 0.25 m (and in half the
               smaller ones) a diametral spoke through the centre, 0.6–1 × the tube thickness
lumps          a chain of random convex lumps, each at most 0.08 across (semi-axes 0.015–0.04),
               wobbling along one direction over ``L``
plate          a strip (plank, ruler, slat): thickness in [0.008, 0.03], width in [0.03, 0.08]
rod            diameter in [0.01, 0.05], at least ``L``/50 so that it is not absurdly slender
profile        an L, T or U section, sides in [0.03, 0.08] and walls in [0.01, 0.06] (at most 0.4 ×
               the smaller side, 0.3 × the width for a U), extruded along ``L``
============== ===============================================================================

Known limit: a hollow vessel holds its mass away from anything graspable. The basket's bail is
right above its centre of mass and lifts it at any size, but the basket hangs well below the jaws
(about 0.6 ``L``) and swings when carried: grasps at the bail's apex passed the trial 12 of 12 at
0.4 m, 6 of 12 at 0.6 m (the longer jaws) and 0 of 12 at 0.84 m, where they lift it and then fail
the carry tolerance (``slipped``, ``missed_target``).

No part is thinner than 5 mm (``MIN_THICKNESS``), so everything settles plausibly.

Every shape is built as a union of convex pieces. The pieces are its exact collision hulls (no
decomposition needed) and the visual mesh is their boolean union computed by manifold3d, a
watertight surface with no inner faces, so ray casting and rendering see the true outer surface
and mass properties come from the exact solid. Families whose extent is not analytic are fitted to
``L`` by a bracketed secant search on their proportional part; a last uniform factor (within ~1e-4
of 1, from welding) makes the longest side exactly ``L``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from jacquard.objects.decompose import clean_hulls

Pieces = list[np.ndarray]
Dims = dict[str, float]
_WELD = 2e-5  # metres: points closer than this are merged before hulling
NOMINAL_LONGEST_SIDE = 0.3  # metres: the size of a shape built without one
MIN_THICKNESS = 0.005  # metres: no part thinner than this


@dataclass(frozen=True)
class BuiltinShape:
    """A procedural object, in metres: its convex pieces (hull vertex arrays) and their union as a mesh.

    ``longest_side`` is the longest bounding-box side it was built for (exact); ``dims`` holds the
    absolute dimensions drawn for its graspable parts (metres, names per family).
    """

    index: int
    seed: int
    family: str
    pieces: Pieces
    mesh: trimesh.Trimesh
    longest_side: float = NOMINAL_LONGEST_SIDE
    dims: Dims = field(default_factory=dict)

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


def _shell_tiles(
    radius: float, wall: float, start: float, stop: float, lon: int = 16, lat: int = 5
) -> Pieces:
    """A spherical shell of outer ``radius`` centred at the origin, between the polar angles
    ``start`` and ``stop`` (from the bottom pole, -z), as convex tiles that overlap slightly.

    Each tile is the hull of a 7×7 grid on the outer sphere and its four corners on the inner one:
    the outer surface is sampled finely (coarse facets would let the belly rest tilted on one),
    the inner face is a chord (the wall is up to the inner sagitta, a few % of the radius,
    thicker mid-tile than at the tile edges).
    """
    d_lon, d_lat = 2 * np.pi / lon, (stop - start) / lat

    def on_sphere(r: float, p: np.ndarray, a: np.ndarray) -> np.ndarray:
        p, a = (g.ravel() for g in np.meshgrid(p, a, indexing="ij"))
        return r * np.column_stack([np.sin(p) * np.cos(a), np.sin(p) * np.sin(a), -np.cos(p)])

    pieces = []
    for i in range(lat):
        p0 = start + max(i * d_lat - 0.02 * d_lat, 0.0)
        p1 = start + min((i + 1) * d_lat + 0.02 * d_lat, stop - start)
        for j in range(lon):
            a0, a1 = j * d_lon - 0.02 * d_lon, (j + 1) * d_lon + 0.02 * d_lon
            outer = on_sphere(radius, np.linspace(p0, p1, 7), np.linspace(a0, a1, 7))
            inner = on_sphere(radius - wall, np.array([p0, p1]), np.array([a0, a1]))
            pieces.append(np.vstack([outer, inner]))
    return pieces


# --- helpers -------------------------------------------------------------------------------------


def _capped(value: float, cap: float) -> float:
    """``value`` at most ``cap``, and never under :data:`MIN_THICKNESS`."""
    return max(min(value, cap), MIN_THICKNESS)


def _along_x(points: np.ndarray) -> np.ndarray:
    """A point set built along z, turned to lie along x (swapping axes is fine for a point set)."""
    return points[:, [2, 1, 0]]


def _longest(pieces: Pieces) -> float:
    return float(np.ptp(np.vstack(pieces), axis=0).max())


def _fit(build: Callable[[float], Pieces], longest: float, hi: float = 1.0) -> Pieces:
    """``build(s)`` at the ``s`` where the longest side is ``longest`` (to 1e-9, relative).

    ``build`` scales the proportional part of a shape by ``s`` (its absolute parts stay fixed), so
    the longest side never decreases with ``s``; ``build(0)`` must be smaller than ``longest``. The
    longest side is piecewise linear in ``s``: a bracketed secant (Illinois) step converges in a
    few builds.
    """

    def excess(s: float) -> float:
        return _longest(build(s)) - longest

    # build(0) is never evaluated (it may be degenerate): its excess is negative, taken as -longest.
    lo, f_lo = 0.0, -longest
    f_hi = excess(hi)
    for _ in range(60):
        if f_hi >= 0:
            break
        lo, f_lo, hi = hi, f_hi, 2.0 * hi
        f_hi = excess(hi)
    side = 0
    for _ in range(100):
        mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not lo < mid < hi:
            mid = 0.5 * (lo + hi)
        f_mid = excess(mid)
        if abs(f_mid) <= 1e-9 * longest:
            return build(mid)
        if f_mid < 0:
            lo, f_lo = mid, f_mid
            f_hi = f_hi / 2 if side == -1 else f_hi
            side = -1
        else:
            hi, f_hi = mid, f_mid
            f_lo = f_lo / 2 if side == 1 else f_lo
            side = 1
    return build(hi)


def _reach(points: np.ndarray, direction: np.ndarray) -> float:
    """Distance from the origin (inside the hull of ``points``) to its boundary along a unit direction."""
    eq = ConvexHull(points).equations
    along = eq[:, :3] @ direction
    ahead = along > 1e-12
    return float(np.min(-eq[ahead, 3] / along[ahead]))


# --- families: (rng, longest side in metres) -> (pieces in metres, graspable dims) ----------------


def _family_box(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """A bar: both smaller sides graspable (lying on its widest face, the middle side is horizontal)."""
    sides = np.minimum(rng.uniform(0.02, 0.08, size=2), size)
    half = np.array([size, *sides]) / 2
    return [_box(-half, half)], {"width": float(sides.max()), "thickness": float(sides.min())}


def _family_cylinder(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """A bottle, can or pole lying on its side; a puck when the drawn diameter exceeds the size."""
    diameter, squat = rng.uniform(0.02, 0.08), rng.uniform(0.3, 1.0)
    if diameter < size:
        height = size
    else:
        diameter, height = size, max(squat * size, MIN_THICKNESS)
    return [_prism(diameter / 2, -height / 2, height / 2)], {"diameter": diameter, "height": height}


def _family_superellipsoid(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """Barr's superellipsoid as a cigar along z; exponents ≤ 2 keep it convex (boxy 0.2 to diamond 1.6)."""
    widths = np.minimum(rng.uniform(0.03, 0.08, size=2), size)
    radii = np.array([*widths, size]) / 2
    e1, e2 = rng.uniform(0.2, 1.6, size=2)
    eta = np.linspace(-np.pi / 2, np.pi / 2, 25)
    omega = np.linspace(-np.pi, np.pi, 48, endpoint=False)
    eta, omega = np.meshgrid(eta, omega, indexing="ij")

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    x = radii[0] * spow(np.cos(eta), e1) * spow(np.cos(omega), e2)
    y = radii[1] * spow(np.cos(eta), e1) * spow(np.sin(omega), e2)
    z = radii[2] * spow(np.sin(eta), e1)
    points = np.unique(np.column_stack([x.ravel(), y.ravel(), z.ravel()]), axis=0)
    return [points], {"width": float(widths.max()), "thickness": float(widths.min())}


def _bail(rb: float, z_rim: float, rise: float, tube: float) -> Pieces:
    """A handle arching over an opening in the xz plane: a circular arc through both rim points
    ``(±rb, 0, z_rim)`` rising ``rise`` above them, its ends sunk into the rim."""
    rho = (rb**2 + rise**2) / (2 * rise)
    centre = np.array([0.0, 0.0, z_rim + rise - rho])
    end = np.arctan2(rho - rise, rb)
    x, z = np.eye(3)[0], np.eye(3)[2]
    return _arc_tube(centre, x, z, rho, np.linspace(end, np.pi - end, 13), tube)


def _family_mug(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """Up to 25 cm an open cup (wall wedges on a base disc) with a C handle on its side; above, a
    pot-bellied basket (a spherical shell open at the top on a solid, flat-cut base) with a bail
    arching over the opening. The handles' ends sink into the wall.

    A big cup comes to rest on its side (tried: 3 drops in 4) or upside down, with nothing to hold
    over its centre of mass (a grasp on the rim or the side handle of a 0.8 kg, 50 cm cup twists out
    of the jaws). The basket rights itself, bail up, over its centre of mass: its round belly rolls
    it upright from the side (a heavy base, a thin wall and handle keep its centre of mass well below
    the sphere's centre), and the bail is tall enough (rise > rim radius² / depth of the centre of
    mass below the rim) that it cannot rest upside down (tried: 31 drops in 32 upright).
    """
    shape = rng.random()
    wall = _capped(rng.uniform(0.005, 0.03), 0.075 * size)
    base = _capped(rng.uniform(0.005, 0.03), 0.1 * size)
    handle = _capped(rng.uniform(0.01, 0.03), 0.15 * size)
    reach = rng.uniform(0.25, 0.4)
    x, z = np.eye(3)[0], np.eye(3)[2]
    if size <= 0.25:
        aspect = 0.7 + 0.7 * shape  # height / diameter

        def cup(diameter: float) -> Pieces:
            radius, height = diameter / 2, aspect * diameter
            inner = max(radius - wall, 0.0)
            pieces = _annulus_wedges(inner, radius, 0.0, height) + [_prism(radius - wall / 2, 0.0, base)]
            centre = np.array([radius - wall / 2, 0.0, height / 2])
            phi = np.linspace(-np.pi / 2, np.pi / 2, 9)
            return pieces + _arc_tube(centre, x, z, reach * height, phi, handle / 2)

        return _fit(cup, size, hi=size), {"wall": wall, "base": base, "handle": handle}

    # Heavy at the bottom and light at the top, so that it rights itself: thin wall and handle, and
    # a solid base (the sphere below the polar angle ``solid``, cut flat under ``flat``).
    wall, handle = _capped(wall, 0.03 * size), _capped(handle, 0.04 * size)
    polar = np.radians(115.0 + 10.0 * shape)  # the shell spans this polar angle from its bottom pole
    flat, solid = np.arcsin(0.6), np.radians(65.0)

    def basket(radius: float) -> Pieces:
        mid = radius - wall / 2
        pieces = _shell_tiles(radius, wall, solid - 0.05, polar)
        # The belly is sampled finely (about 4°): a coarse facet there is a place to rest tilted. The
        # flat bottom is an octagon: a round one wobbles like Euler's disk for many seconds.
        grid = np.meshgrid(np.linspace(flat, solid, 12)[1:], np.linspace(0, 2 * np.pi, 90))
        p, a = (g.ravel() for g in grid)
        p, a = np.append(p, np.full(8, flat)), np.append(a, np.linspace(0, 2 * np.pi, 8, endpoint=False))
        pieces.append(radius * np.column_stack([np.sin(p) * np.cos(a), np.sin(p) * np.sin(a), -np.cos(p)]))
        rise = (0.7 + 2.0 * reach) * radius  # 1.2–1.5 radii
        return pieces + _bail(mid * np.sin(polar), -mid * np.cos(polar), rise, handle / 2)

    return _fit(basket, size, hi=size / 2), {"wall": wall, "handle": handle}


def _family_ring(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """A torus lying flat (a ring, a hoop, a roll of tape); large ones get a spoke through the centre,
    which is where their centre of mass is."""
    tube = _capped(rng.uniform(0.01, 0.04), 0.15 * size)
    spoke = _capped(rng.uniform(0.6, 1.0) * tube, tube)
    with_spoke = bool(rng.random() < 0.5) or size > 0.25
    x, y = np.eye(3)[0], np.eye(3)[1]

    def build(major: float) -> Pieces:
        pieces = _arc_tube(np.zeros(3), x, y, major, np.linspace(0.0, 2 * np.pi, 25), tube / 2)
        if with_spoke:
            pieces.append(_along_x(_prism(spoke / 2, -major, major, sides=16)))
        return pieces

    pieces = _fit(build, size, hi=size / 2)
    return pieces, {"tube": tube, "spoke": spoke if with_spoke else 0.0}


def _family_lumps(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """Random convex lumps, each at most 8 cm across, chained along a wobbly line over the size.

    Each lump's centre is placed at 0.7 × the sum of both lumps' reach along the step, so that
    neighbours overlap (the union is one body) and stay overlapping when the steps are shrunk to
    fit the size exactly.
    """
    lumps: Pieces = []
    steps = [np.zeros(3)]
    semi_cap = 0.45 * size
    while True:
        semi = np.minimum(rng.uniform(0.015, 0.04, size=3), semi_cap)
        points = rng.normal(size=(48, 3))
        points /= np.linalg.norm(points, axis=1, keepdims=True)
        rotation = Rotation.from_quat(rng.normal(size=4)).as_matrix()
        points = (points * semi) @ rotation.T
        points -= points.mean(axis=0)
        if lumps:
            direction = np.array([1.0, *np.clip(rng.normal(0.0, 0.25, size=2), -0.5, 0.5)])
            direction /= np.linalg.norm(direction)
            gap = 0.7 * (_reach(lumps[-1], direction) + _reach(points, -direction))
            steps.append(gap * direction)
        lumps.append(points)
        offsets = np.cumsum(steps, axis=0)
        if _longest([p + o for p, o in zip(lumps, offsets, strict=True)]) >= size or len(lumps) >= 400:
            break

    def build(s: float) -> Pieces:
        return [p + s * o for p, o in zip(lumps, offsets, strict=True)]

    pieces = _fit(build, size, hi=1.0)
    return pieces, {"lump": max(float(np.ptp(p, axis=0).max()) for p in lumps)}


def _family_plate(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """A strip (plank, ruler, slat, tile): graspable across its width while it lies flat."""
    width, share, thickness = rng.uniform(0.03, 0.08), rng.uniform(0.3, 0.8), rng.uniform(0.008, 0.03)
    width = min(width, share * size)
    thickness = _capped(thickness, 0.5 * width)
    half = np.array([size, width, thickness]) / 2
    return [_box(-half, half)], {"width": width, "thickness": thickness}


def _family_rod(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """A long thin cylinder (pen, dowel, handle, pipe)."""
    lo = max(0.01, size / 50)
    hi = max(lo, min(0.05, 0.5 * size))
    diameter = lo + rng.random() * (hi - lo)
    return [_prism(diameter / 2, -size / 2, size / 2, sides=16)], {"diameter": diameter}


def _family_profile(rng: np.random.Generator, size: float) -> tuple[Pieces, Dims]:
    """An extruded L, T or U section made of overlapping bars, extruded along the size."""
    t, a, b = rng.uniform(0.01, 0.06), rng.uniform(0.03, 0.08), rng.uniform(0.03, 0.08)
    letter = "LTU"[int(rng.integers(3))]
    a, b = min(a, size), min(b, size)
    t = _capped(t, 0.4 * min(a, b) if letter != "U" else min(0.4 * b, 0.3 * a))
    if letter == "L":
        bars = [((0, 0), (a, t)), ((0, 0), (t, b))]
    elif letter == "T":
        bars = [((-a / 2, b - t), (a / 2, b)), ((-t / 2, 0), (t / 2, b))]
    else:
        bars = [((0, 0), (a, t)), ((0, 0), (t, b)), ((a - t, 0), (a, b))]
    pieces = [_box([x0, y0, 0.0], [x1, y1, size]) for (x0, y0), (x1, y1) in bars]
    return pieces, {"wall": t, "width": a, "height": b}


FAMILIES: dict[str, Callable[[np.random.Generator, float], tuple[Pieces, Dims]]] = {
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


def builtin_shape(index: int, seed: int = 0, longest_side: float | None = None) -> BuiltinShape:
    """Object ``index`` of the built-in set drawn with ``seed``, built with its longest side
    ``longest_side`` metres (default :data:`NOMINAL_LONGEST_SIDE`), centred on its bounding box.

    Deterministic: the same ``(index, seed, longest_side)`` gives the identical shape, whatever the
    number of objects asked for. Graspable parts have absolute sizes (module notes): build a shape
    at the size it is wanted at, never rescale it.
    """
    if index < 0:
        raise ValueError(f"built-in object index must be >= 0, not {index}")
    size = NOMINAL_LONGEST_SIDE if longest_side is None else float(longest_side)
    if not np.isfinite(size) or size <= 0:
        raise ValueError(f"longest side must be a positive length in metres, not {longest_side}")
    family = builtin_family(index)
    rng = np.random.default_rng([seed, index])
    parts, dims = FAMILIES[family](rng, size)
    parts = [np.asarray(p, dtype=float) for p in parts]
    stacked = np.vstack(parts)
    centre = (stacked.min(axis=0) + stacked.max(axis=0)) / 2
    # Welding points to a grid keeps qhull from emitting zero-area slivers between near-duplicates.
    welded = [np.unique(np.round((p - centre) / _WELD) * _WELD, axis=0) for p in parts]
    factor = size / _longest(welded)  # within ~1e-4 of 1: makes the longest side exactly ``size``
    raw = [p * factor for p in welded]
    dims = {k: float(v * factor) for k, v in dims.items()}
    hull_meshes = [trimesh.convex.convex_hull(p) for p in raw]
    pieces = clean_hulls([m.vertices for m in hull_meshes], sum(m.volume for m in hull_meshes))
    if len(hull_meshes) == 1:
        mesh = hull_meshes[0]
    else:
        # Not re-processed: merging manifold's float32 vertices could pinch its watertight surface.
        mesh = trimesh.boolean.union(hull_meshes, engine="manifold", check_volume=False)
    return BuiltinShape(index, seed, family, pieces, mesh, size, dims)
