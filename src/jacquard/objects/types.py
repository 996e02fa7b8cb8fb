"""The object as the rest of the pipeline sees it: normalised geometry, collision hulls, mass."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class PreparedObject:
    """A normalised, simulation-ready object.

    All geometry is in the object's own frame, in metres, already rescaled. ``hulls`` are convex
    pieces (vertex arrays) used for collision; ``mesh_vertices``/``mesh_faces`` are the visual
    surface used for ray casting and rendering. ``com`` and ``inertia`` (3×3, about the centre of
    mass, object axes) come from the visual mesh (or the hulls when the mesh is not watertight).
    ``visual`` is the renderer's surface (``objects.visuals.VisualMesh``) when the object was read
    from a dataset's object store; None: the renderer reads it from the source.
    """

    name: str
    source: str
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray
    hulls: list[np.ndarray]
    scale: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    hull_hash: str
    extra: dict = field(default_factory=dict)
    visual: Any = None

    @property
    def extents(self) -> np.ndarray:
        return self.mesh_vertices.max(axis=0) - self.mesh_vertices.min(axis=0)


def as_objects(objects: PreparedObject | Sequence[PreparedObject]) -> tuple[PreparedObject, ...]:
    """One object or several, as the tuple of a scene's objects."""
    return (objects,) if isinstance(objects, PreparedObject) else tuple(objects)
