"""Settings of object preparation: collision hulls (CoACD and its fallbacks) and the size law."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class CoacdParams(BaseModel):
    """The CoACD settings that change its output (all part of the cache key).

    The defaults are the fast setting chosen by measurement (docs/decomposition.md); CoACD's own
    defaults (this project's before) are :data:`OLD_COACD`.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    threshold: float = Field(0.05, gt=0, description="concavity threshold (lower: more hulls)")
    max_convex_hull: int = Field(-1, description="cap on the number of hulls (-1: no cap)")
    preprocess_mode: Literal["auto", "on", "off"] = Field(
        "off", description="remesh the input into a manifold first (auto: when CoACD finds it is not "
        "manifold); off by default: the remesh multiplies the faces and thickens thin walls")
    preprocess_resolution: int = Field(50, gt=0, description="voxels across the remeshed input")
    resolution: int = Field(2000, gt=0, description="surface samples for the concavity metric")
    mcts_nodes: int = Field(20, gt=0)
    mcts_iterations: int = Field(50, gt=0)
    mcts_max_depth: int = Field(3, gt=0)
    merge: bool = True
    seed: int = 0


FINE_COACD = CoacdParams(mcts_iterations=150)  # CoACD's search, our input handling


OLD_COACD = CoacdParams(preprocess_mode="auto", mcts_iterations=150)  # CoACD's defaults


DEFAULT_COACD = CoacdParams()


# The fallback: coarse, and remeshing a non-manifold input (bounded size; robust where "off" is not).
COARSE_COACD = CoacdParams(threshold=0.1, preprocess_mode="auto", preprocess_resolution=20, resolution=500,
                           mcts_nodes=10, mcts_iterations=15, mcts_max_depth=2, max_convex_hull=16)


class DecompositionConfig(BaseModel):
    """How collision hulls are made (``ObjectConfig.decomposition``; recorded in scene.json)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    coacd: CoacdParams = Field(DEFAULT_COACD, description="the CoACD stage")
    time_limit_s: float = Field(
        60.0, gt=0, description="wall-clock limit of the CoACD stage; past it the scene is `timeout`, "
        "retried by the next run (no fallback, not a dataset setting)")
    coarse: CoacdParams | None = Field(
        COARSE_COACD, description="the coarser CoACD tried when the first fails (not when out of time) "
        "(None: go straight to the hulls of the connected bodies)")
    coarse_time_limit_s: float = Field(
        30.0, gt=0, description="wall-clock limit of the coarse stage (as time_limit_s)")
    simplify_above_faces: int = Field(
        20_000, ge=0, description="decimate CoACD's input above this many faces (0: never)")
    simplify_to_faces: int = Field(10_000, ge=4, description="faces of the decimated CoACD input")


SIZE_LAWS = ("uniform", "log-uniform", "metric")  # how an object's longest side is drawn


SizeMass = tuple[float, float]


class ObjectConfig(BaseModel):
    """How objects are normalised and decomposed (saved into the dataset card)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    size_law: Literal[SIZE_LAWS] = Field(
        "log-uniform", description="how the longest side is drawn from size_range_m: uniform, uniform in "
        "its logarithm (closest to real Jacquard), or the mesh's own size clamped to the range")
    size_range_m: tuple[float, float] = Field(
        (0.08, 0.90), description="range of the longest bounding-box side (metres)"
    )
    unit: float | None = Field(None, gt=0, description="metres per file unit of a folder's meshes "
                               "(the metric size law; ShapeNetSem gives its own)")
    gripper_fit: bool = Field(True, description="redraw a size at which no part fits the gripper")
    fit_width_m: float = Field(0.085, gt=0, description="a part at most this wide fits the gripper "
                               "(the 10 cm opening less the clearance candidates need)")
    max_size_redraws: int = Field(20, ge=0, description="redraws of a size that does not fit, at most")
    mass_law: tuple[SizeMass, SizeMass] = Field(
        ((0.08, 0.08), (0.90, 0.90)),
        description="two (longest side m, mass kg) anchors; mass is linear in the longest side",
    )
    decomposition: DecompositionConfig = Field(
        DecompositionConfig(), description="collision hulls: CoACD settings, time limits, fallbacks, "
        "simplification of large meshes (docs/decomposition.md)")
    cache_dir: Path | None = Field(None, description="hull cache; default $JACQUARD_CACHE/hulls or ~/.cache")

    @model_validator(mode="after")
    def _check(self) -> ObjectConfig:
        lo, hi = self.size_range_m
        if not 0 < lo <= hi:
            raise ValueError(f"size_range_m must satisfy 0 < min <= max, got {self.size_range_m}")
        (s0, m0), (s1, m1) = self.mass_law
        if s0 == s1 or m0 <= 0 or m1 <= 0:
            raise ValueError(f"mass_law needs two different sizes and positive masses, got {self.mass_law}")
        return self

    def coacd_params(self) -> CoacdParams:
        """The first CoACD stage's parameters (``decomposition.coacd``)."""
        return self.decomposition.coacd
