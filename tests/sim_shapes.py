"""Tiny analytic objects (box, cylinder, L, bench, ring) for the simulator's tests and benchmarks.

They are exact ``PreparedObject``s (hulls, mass, inertia about the com, origin at the com) built without
the object pipeline, so the simulator can be tested and benchmarked on its own. Density defaults to
that of wood-like plastic so masses stay in the paper's 80–900 g range for 5–20 cm shapes.
"""

from __future__ import annotations

import hashlib

import numpy as np

from jacquard.objects.types import PreparedObject
from jacquard.sim.settle import ObjectPose

DENSITY = 500.0  # kg/m³


def _box_corners(size: np.ndarray, center: np.ndarray) -> np.ndarray:
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    return center + signs * size / 2


def _box_inertia(mass: float, size: np.ndarray) -> np.ndarray:
    a, b, c = size
    return mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def _make(name: str, hulls: list[np.ndarray], mass: float, inertia: np.ndarray) -> PreparedObject:
    verts = np.concatenate(hulls)
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(h).tobytes() for h in hulls)).hexdigest()
    return PreparedObject(
        name=name,
        source=f"test:{name}",
        mesh_vertices=verts,
        mesh_faces=np.zeros((0, 3), dtype=np.int64),
        hulls=hulls,
        scale=1.0,
        mass=mass,
        com=np.zeros(3),
        inertia=inertia,
        hull_hash=digest,
    )


def box(sx: float, sy: float, sz: float, density: float = DENSITY) -> PreparedObject:
    """A box with sides ``sx, sy, sz`` (m) centred on its com."""
    size = np.array([sx, sy, sz], dtype=float)
    mass = density * float(np.prod(size))
    return _make(
        f"box_{sx:g}x{sy:g}x{sz:g}", [_box_corners(size, np.zeros(3))], mass, _box_inertia(mass, size)
    )


def cylinder(radius: float, height: float, segments: int = 32, density: float = DENSITY) -> PreparedObject:
    """A cylinder along z (a ``segments``-gon prism as its hull)."""
    t = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(t), radius * np.sin(t)], axis=1)
    hull = np.concatenate([np.column_stack([ring, np.full(segments, z)]) for z in (-height / 2, height / 2)])
    mass = density * np.pi * radius**2 * height
    ixx = mass * (3 * radius**2 + height**2) / 12
    return _make(f"cylinder_{radius:g}x{height:g}", [hull], mass, np.diag([ixx, ixx, mass * radius**2 / 2]))


def boxes(name: str, parts: list[tuple[tuple[float, float, float], tuple[float, float, float]]],
          density: float = DENSITY) -> PreparedObject:
    """A rigid union of boxes, each ``(size, centre)`` in m, one hull per box, recentred on the joint com.

    The boxes should not overlap (the mass of an overlap would count twice).
    """
    sizes = [np.asarray(s, dtype=float) for s, _ in parts]
    centers = [np.asarray(c, dtype=float) for _, c in parts]
    masses = [density * float(np.prod(s)) for s in sizes]
    com = sum(m * c for m, c in zip(masses, centers, strict=True)) / sum(masses)
    inertia = np.zeros((3, 3))
    for m, s, c in zip(masses, sizes, centers, strict=True):
        d = c - com
        inertia += _box_inertia(m, s) + m * (d @ d * np.eye(3) - np.outer(d, d))
    hulls = [_box_corners(s, c - com) for s, c in zip(sizes, centers, strict=True)]
    return _make(name, hulls, sum(masses), inertia)


def l_shape(
    long: float = 0.12,
    short: float = 0.08,
    width: float = 0.04,
    thick: float = 0.03,
    density: float = DENSITY,
) -> PreparedObject:
    """Two boxes in an L (legs ``long`` along x and ``short`` along y), recentred on the joint com."""
    parts = [
        ((long, width, thick), (long / 2, width / 2, 0.0)),
        ((width, short - width, thick), (width / 2, width + (short - width) / 2, 0.0)),
    ]
    return boxes(f"l_{long:g}x{short:g}", parts, density)


def bench(
    length: float = 0.20,
    depth: float = 0.04,
    seat: float = 0.015,
    height: float = 0.08,
    leg: float = 0.01,
    density: float = DENSITY,
) -> PreparedObject:
    """A bench: a seat ``length`` (x) × ``depth`` (y) × ``seat`` (z) on two legs at its ends, ``height``
    from the plane to the seat's underside; a finger fits under the seat (a shelf to pinch from below).

    """
    x = (length - leg) / 2
    parts = [
        ((length, depth, seat), (0.0, 0.0, height + seat / 2)),
        ((leg, depth, height), (-x, 0.0, height / 2)),
        ((leg, depth, height), (x, 0.0, height / 2)),
    ]
    return boxes(f"bench_{length:g}x{height:g}", parts, density)


def ring(
    hole: tuple[float, float] = (0.02, 0.04),
    wall: float = 0.01,
    height: float = 0.03,
    density: float = DENSITY,
) -> PreparedObject:
    """Four walls ``wall`` thick and ``height`` tall around a rectangular ``hole`` (x, y), centred on it."""
    hx, hy = hole
    x, y = hx / 2 + wall / 2, hy / 2 + wall / 2
    side, end = (wall, hy + 2 * wall, height), (hx, wall, height)
    parts = [(side, (-x, 0.0, 0.0)), (side, (x, 0.0, 0.0)), (end, (0.0, -y, 0.0)), (end, (0.0, y, 0.0))]
    return boxes(f"ring_{hx:g}x{hy:g}", parts, density)


def on_plane(obj: PreparedObject) -> ObjectPose:
    """The object unrotated, its lowest hull point on the plane (at rest for a flat-bottomed object)."""
    return ObjectPose([0.0, 0.0, -min(float(h[:, 2].min()) for h in obj.hulls)], [1.0, 0.0, 0.0, 0.0])
