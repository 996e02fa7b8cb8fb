"""Objects: mesh loading, the built-in procedural set, normalisation, convex hulls, object sources."""

from jacquard.config.objects import CoacdParams, DecompositionConfig, ObjectConfig
from jacquard.objects.builtin import (
    FAMILIES,
    MIN_THICKNESS,
    NOMINAL_LONGEST_SIDE,
    BuiltinShape,
    builtin_name,
    builtin_shape,
)
from jacquard.objects.decompose import Decomposition, decompose_mesh, default_cache_dir, hull_hash, is_convex
from jacquard.objects.mesh import MESH_SUFFIXES, ObjectError, load_mesh
from jacquard.objects.normalize import MassProperties, mass_from_size, mass_properties
from jacquard.objects.shapenet import ShapeNetEntry, alignment_rotation, read_catalogue
from jacquard.objects.source import (
    DEFAULT_BUILTIN_COUNT,
    ObjectRef,
    load_raw,
    prepare_object,
    resolve_objects,
)
from jacquard.objects.types import PreparedObject

__all__ = [
    "DEFAULT_BUILTIN_COUNT",
    "FAMILIES",
    "MESH_SUFFIXES",
    "MIN_THICKNESS",
    "NOMINAL_LONGEST_SIDE",
    "BuiltinShape",
    "CoacdParams",
    "Decomposition",
    "DecompositionConfig",
    "MassProperties",
    "ObjectConfig",
    "ObjectError",
    "ObjectRef",
    "PreparedObject",
    "ShapeNetEntry",
    "alignment_rotation",
    "builtin_name",
    "builtin_shape",
    "decompose_mesh",
    "default_cache_dir",
    "hull_hash",
    "is_convex",
    "load_mesh",
    "load_raw",
    "mass_from_size",
    "mass_properties",
    "prepare_object",
    "read_catalogue",
    "resolve_objects",
]
