"""Every setting of every stage, as pydantic models: what scene.json and the dataset card record.

This module is the bottom of the package: it imports only pydantic, numpy and the standard library
(never MuJoCo, Blender, OpenCV, trimesh or CoACD; ``tests/test_architecture.py`` checks it), so
reading, validating and comparing settings costs no heavy import. The stages that use a setting
import it from here.

A label is only reproducible if SGT rebuilds exactly the simulation that produced it, so nothing in
``jacquard.sim`` has a hidden constant: physics, gripper and trial script parameters all live here,
with defaults from DESIGN.md ("Facts measured for the simulator"). ``to_dict()`` gives a plain
JSON-ready dict; ``Model.from_dict(d)`` reads it back.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal, Self

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from jacquard.errors import DataError

# --- simulation (jacquard.sim) -------------------------------------------------------------------
Triple = tuple[float, float, float]


class _Config(BaseModel):
    """Frozen (hashable, safe to share) and strict (a typo in scene.json is an error, not a default)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    def to_dict(self) -> dict:
        return self.model_dump(mode="json")

    @classmethod
    def from_dict(cls, d: dict) -> Self:
        return cls.model_validate(d)


class PhysicsConfig(_Config):
    """MuJoCo options and contact parameters shared by every model of a dataset.

    Default MuJoCo contacts are too soft for light fingers squeezing at ~20 N (5–9 mm penetration,
    objects squeezed out); these stiff settings keep finger penetration ~0.2 mm.
    """

    timestep: float = Field(0.002, gt=0, description="integration step, s")
    integrator: str = Field("implicitfast", description="MuJoCo integrator name")
    cone: str = Field("elliptic", description="friction cone")
    impratio: float = Field(10.0, gt=0, description="frictional-to-normal impedance ratio")
    condim: int = Field(4, description="contact dimensionality: 3 sliding, 4 adds torsional friction")
    solref: tuple[float, float] = Field((0.004, 1.0), description="contact time constant (s), damping ratio")
    solimp: Triple = Field((0.95, 0.99, 0.001), description="contact impedance d0, dwidth, width (m)")
    multiccd: bool = Field(True, description="several contacts per convex pair (flat faces stay flat)")
    warmstart: bool = Field(
        True, description="solver warm start (trials zero it at each early-stop checkpoint, see sim.trial)"
    )
    islands: bool = Field(
        False, description="solve contact islands separately (off, the default: 7% faster trials, "
        "outcomes the same to 1 in 5,000)"
    )
    solver_iterations: int = Field(100, gt=0)
    solver_tolerance: float = Field(1e-8, gt=0)
    gravity: float = Field(-9.81, description="gravity along world z, m/s²")
    object_friction: Triple = Field((0.5, 0.005, 0.0001), description="sliding, torsional (m), rolling (m)")
    plane_friction: Triple = Field((0.5, 0.005, 0.0001), description="sliding, torsional (m), rolling (m)")

    # Settings added after scene records were first written, with the value that records lacking
    # them ran with, so that SGT re-runs an older scene exactly as it was labelled.
    ADDED_SINCE_RECORDS: ClassVar[dict[str, object]] = {"islands": True}

    @classmethod
    def from_record(cls, d: dict) -> PhysicsConfig:
        """The physics of a scene record, written by this version or an earlier one."""
        return cls.from_dict({**cls.ADDED_SINCE_RECORDS, **d})

    @field_validator("integrator")
    @classmethod
    def _integrator(cls, v: str) -> str:
        if v not in {"Euler", "RK4", "implicit", "implicitfast"}:
            raise ValueError(f"unknown integrator {v!r}")
        return v

    @field_validator("cone")
    @classmethod
    def _cone(cls, v: str) -> str:
        if v not in {"pyramidal", "elliptic"}:
            raise ValueError(f"unknown cone {v!r}")
        return v

    @field_validator("condim")
    @classmethod
    def _condim(cls, v: int) -> int:
        if v not in {1, 3, 4, 6}:
            raise ValueError("condim must be 1, 3, 4 or 6")
        return v

    @model_validator(mode="after")
    def _stiffness_is_resolvable(self) -> PhysicsConfig:
        # MuJoCo silently clamps a time constant below 2·dt; refuse it so the config says what runs.
        if self.solref[0] < 2 * self.timestep:
            raise ValueError(f"solref time constant {self.solref[0]} must be >= 2 * timestep")
        return self


class SettleConfig(_Config):
    """Dropping the object on the plane and deciding it is at rest."""

    drop_xy_radius: float = Field(0.05, ge=0, description="drop position uniform in a disc of this radius, m")
    drop_gap: tuple[float, float] = Field(
        (0.02, 0.10), description="range of the gap between the object's lowest point and the plane, m"
    )
    linear_velocity: float = Field(0.005, gt=0, description="at rest below this com speed, m/s")
    angular_velocity: float = Field(0.05, gt=0, description="at rest below this angular speed, rad/s")
    rest_time: float = Field(0.2, gt=0, description="both thresholds held this long (simulated s)")
    max_sim_time: float = Field(
        10.0, gt=0, description="give up after this much simulated time, s (the only limit: no clock)")
    rolling_friction: float = Field(
        0.001,
        ge=0,
        description="rolling friction of the plane while settling (condim 6), m; without it a cylinder "
        "can roll on its rim for many seconds",
    )
    confirm_time: float = Field(0.5, gt=0, description="rest is confirmed this long in the trial physics, s")
    confirm_distance: float = Field(0.001, gt=0, description="max com motion during confirmation, m")
    confirm_angle: float = Field(0.01, gt=0, description="max rotation during confirmation, rad")
    damping_after: float = Field(
        3.0, ge=0, description="an object not at rest after this much simulated time goes on with "
        "kinetic damping (see sim.settle), s"
    )
    damping_after_failures: int = Field(
        2, ge=1, description="... or once this many confirmations failed (at rest, but in a pose the "
        "trial physics does not keep)"
    )

    @model_validator(mode="before")
    @classmethod
    def _drop_wall_time(cls, data: object) -> object:
        # Settling used to give up after ``max_wall_time`` of real time as well; scene.json files and
        # dataset cards written then still carry the key. It never changes what a rebuild does now.
        if isinstance(data, dict) and "max_wall_time" in data:
            data = {k: v for k, v in data.items() if k != "max_wall_time"}
        return data


# Torsional friction of the pads (m): the torque about the closing axis they resist per newton of grip.
# A 2 cm rubber pad resists about 5 mm; then a long object held away from its centre of mass turns
# out of the fingers, and only its middle is labelled. Real Jacquard labels long objects end to end
# (grasp centres span 88% of an elongated sample's length; 1 cm jaws as often far out as near the
# centre), so its simulated gripper held them: 0.2 m makes our trials do the same (measured in
# docs/objects.md, "Long objects").
TORSIONAL_FRICTION_M = 0.2


class FramingConfig(_Config):
    """Moving the settled object in the table plane so that it is framed as in real Jacquard
    (``jacquard.framing``): its mask centroid at an offset drawn from the real samples' laws."""

    enabled: bool = Field(True, description="frame each settled scene, and redraw a size at which the "
                          "object could not be framed whole (False: the object stays where it came to "
                          "rest, at any size, as before framing existed)")
    offset_mean: tuple[float, float] = Field(
        (0.0540, -0.0108), description="mean mask-centroid offset from the image centre, fractions of "
        "the image width and height (the 48 real samples)")
    offset_std: tuple[float, float] = Field(
        (0.0096, 0.0241), description="its standard deviation along x and y (the real samples)")
    margin: float = Field(0.01, ge=0, lt=0.5, description="every part of the object stays this share of "
                          "the image size inside the border")




class GripperConfig(_Config):
    """A parallel-jaw gripper: a palm and two box fingers (geometry documented in ``sim.gripper``)."""

    max_opening: float = Field(0.10, gt=0, description="largest distance between the finger pads, m")
    jaw_sizes: tuple[float, ...] = Field(
        (0.01, 0.02, 0.03, 0.04, 0.06), description="finger pad extents along the jaw axis, m"
    )
    finger_thickness: float = Field(0.01, gt=0, description="finger extent along the closing axis, m")
    finger_length: float = Field(0.05, gt=0, description="finger extent along the approach axis, m")
    finger_mass: float = Field(0.1, gt=0, description="kg, each")
    finger_friction: Triple = Field(
        (1.0, TORSIONAL_FRICTION_M, 0.0001),
        description="pads: sliding, torsional (m), rolling (m); the torsional term is set so that long "
        "objects get grasps end to end, as real Jacquard's do (docs/objects.md); 0.005 is a rubber pad's",
    )
    palm_depth: float = Field(0.02, gt=0, description="palm extent along the approach axis, m")
    palm_min_width: float = Field(0.02, gt=0, description="palm extent along the jaw axis is max(jaw, this)")
    palm_mass: float = Field(0.5, gt=0, description="kg")
    grip_force: float = Field(20.0, gt=0, description="force limit of each finger servo, N")
    finger_kp: float = Field(
        4000.0, gt=0, description="finger position gain, N/m (saturates 5 mm past contact)"
    )
    finger_dampratio: float = Field(1.0, ge=0)
    close_overshoot: float = Field(0.01, ge=0, description="finger target this far past closed, m")
    arm_kp: float = Field(20000.0, gt=0, description="palm position servo gain along each axis, N/m")
    arm_dampratio: float = Field(1.0, ge=0)
    opening_margin: float = Field(
        0.01, ge=0, description="pre-grasp opening = grasp opening + this, at most max_opening, m")

    @field_validator("jaw_sizes")
    @classmethod
    def _jaws(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v or any(j <= 0 for j in v):
            raise ValueError("jaw_sizes must be positive")
        return tuple(sorted(v))


class TrialConfig(_Config):
    """The scripted grasp trial and the thresholds that decide its outcome (see ``sim.script``).

    Heights are object com rises measured relative to the settled com height, never absolute z.
    """

    approach_distance: float = Field(0.10, gt=0, description="pre-grasp offset back along the approach, m")
    approach_time: float = Field(
        0.0, ge=0, description="s; 0: kinematic approach, the path swept for collisions (sim.script)"
    )
    grasp_depth: float = Field(0.02, ge=0, description="fingertips go this far past the surface point, m")
    plane_clearance: float = Field(
        0.003, ge=0, description="grasp depth is cut to keep fingertips this high, m"
    )
    close_time: float = Field(0.3, gt=0, description="s (the trial as specified: 0.5; docs/speed.md)")
    close_ramp: float = Field(
        0.6, gt=0, le=1, description="fraction of close_time the finger target ramps over"
    )
    lift_height: float = Field(0.20, gt=0, description="m")
    lift_time: float = Field(0.6, gt=0, description="s")
    move_distance: float = Field(0.20, ge=0, description="m")
    move_direction: tuple[float, float] = Field((1.0, 0.0), description="world xy direction of the move")
    move_time: float = Field(0.6, gt=0, description="s")
    hold_time: float = Field(0.1, ge=0, description="s (the trial as specified: 0.2; docs/speed.md)")
    release_time: float = Field(0.4, gt=0, description="longest wait for the object to fall after opening, s")
    # Decisions
    collision_tolerance: float = Field(
        0.0005, ge=0, description="gripper-object/plane penetration at the grasp pose that rejects, m"
    )
    min_overlap: float = Field(0.001, ge=0, description="object must enter the jaw region this deep, m")
    min_lift: float = Field(0.10, gt=0, description="lifted iff the com rose this much at the end of hold, m")
    drop_lag: float = Field(
        0.05, gt=0, description="early stop when the object's rise lags the palm's by this much, m"
    )
    carry_tolerance: float = Field(
        0.05, gt=0, description="carried iff com xy displacement is within this of the move vector, m"
    )
    release_fall: float = Field(
        0.05, gt=0, description="released once the com fell this much after opening (the trial ends), m"
    )
    target_radius: float = Field(
        0.05, gt=0, description="dropped at target iff the com xy is within this when released, m"
    )
    check_every: int = Field(
        25, gt=0, description="early-stop check period, steps (the warm start is zeroed there)"
    )
    # How a rectangle becomes a gripper pose, and how the gripper comes in (docs/trial.md). Added with
    # trial definition 2; records without them ran definition 1 (ADDED_SINCE_RECORDS).
    approach_axis: Literal["vertical", "surface_normal"] = Field(
        "vertical", description="vertical: straight down, as a top-down rectangle implies; "
        "surface_normal: along the normal fitted to a few depth pixels at the centre (definition 1)")
    grasp_height: Literal["rectangle_top", "centre_pixel"] = Field(
        "rectangle_top", description="rectangle_top: the grasp plane at the highest surface seen inside "
        "the rectangle (the top of what the fingers straddle), the fingertips grasp_depth below it; "
        "centre_pixel: the surface at the centre pixel alone (definition 1)")
    guarded_approach: bool = Field(
        True, description="the open gripper comes in until a finger or the palm meets the object or "
        "the plane, and closes from there (a force-threshold move); False: any touch on the way in or "
        "at the grasp pose rejects the grasp (definition 1)")

    ADDED_SINCE_RECORDS: ClassVar[dict[str, object]] = {
        "approach_axis": "surface_normal", "grasp_height": "centre_pixel", "guarded_approach": False}

    @classmethod
    def from_record(cls, d: dict) -> TrialConfig:
        """The trial of a scene record, written by this version or an earlier one."""
        return cls.from_dict({**cls.ADDED_SINCE_RECORDS, **d})

    @property
    def definition(self) -> int:
        """The trial definition: 1 before the gripper-like rules, 2 with any of them (docs/trial.md)."""
        old = all(getattr(self, k) == v for k, v in self.ADDED_SINCE_RECORDS.items())
        return 1 if old else 2

    @property
    def kinematic_approach(self) -> bool:
        """The gripper starts at the grasp pose, its path swept for collisions instead of simulated."""
        return self.approach_time == 0

    @field_validator("move_direction")
    @classmethod
    def _direction(cls, v: tuple[float, float]) -> tuple[float, float]:
        n = (v[0] ** 2 + v[1] ** 2) ** 0.5
        if n == 0:
            raise ValueError("move_direction must be non-zero")
        return (v[0] / n, v[1] / n)


# --- objects: collision hulls (jacquard.objects.decompose) -------------------------------------------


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


# --- objects: size (jacquard.objects.normalize, .source) ---------------------------------------------


SIZE_LAWS = ("uniform", "log-uniform", "metric")


@dataclass(frozen=True)
class SizeRule:
    """How an object's longest side is drawn (the size settings of ``ObjectConfig``)."""

    law: str = "log-uniform"
    size_range: tuple[float, float] = (0.08, 0.90)
    gripper_fit: bool = True
    fit_width: float = 0.085  # a part at most this wide (m) fits the gripper's opening
    max_redraws: int = 20


SizeMass = tuple[float, float]


class ObjectConfig(BaseModel):
    """How objects are normalised and decomposed (saved into the dataset card)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    size_law: Literal["uniform", "log-uniform", "metric"] = Field(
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

    def size_rule(self) -> SizeRule:
        return SizeRule(self.size_law, self.size_range_m, self.gripper_fit, self.fit_width_m,
                        self.max_size_redraws)

    def coacd_params(self) -> CoacdParams:
        """The first CoACD stage's parameters (``decomposition.coacd``)."""
        return self.decomposition.coacd


# --- annotation (jacquard.annotate) ------------------------------------------------------------------


class OpeningLaw(BaseModel):
    """How a candidate's written opening follows from its closing width (recorded in scene.json).

    The default writes real Jacquard's relation, ``1.5 × the mask run``, as a law and not as noise:
    the real spread around it comes from the objects' geometry (raised thin bars whose side faces
    widen the mask, jaws closing across rails), which a random ratio per candidate does not
    reproduce: drawn from ``REAL_RATIO_QUANTILES`` it makes the successful (written) openings wider
    than real ones (wide jaws succeed more often) and duplicates positions by opening
    (docs/openings.md).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    width: Literal["mask-or-contact", "mask", "contact"] = Field(
        "mask-or-contact", description="mask: the mask run along the closing line (what "
        "opening_figures measures); contact: only the mask pixels standing at least as high as the "
        "fingertips (the centre's height less contact_depth_m), what the jaws close on: a cup's wall "
        "rather than the cup; mask-or-contact: the mask run, or the contact width where the mask run "
        "is wider than the gripper opens (real Jacquard writes 0.24 × such runs, not 1.5 ×)")
    contact_depth_m: float = Field(
        0.02, ge=0, description="contact width: fingertips this far below the centre's surface "
        "(TrialConfig.grasp_depth)")
    ratio_quantiles: tuple[float, ...] = Field(
        (1.5, 1.5),
        description="quantile function of opening / width at equally spaced probabilities 0 … 1 "
        "(inverse-CDF sampling, linear in between); default: exactly 1.5, the real median. "
        "REAL_RATIO_QUANTILES is the real distribution")
    quantum_px: float = Field(
        1.5, ge=0, description="openings are written as multiples of this at 1024 px (scaled with the "
        "image width; real Jacquard: 1.5 px); 0 keeps the drawn value (5 decimals)")
    min_opening_px: float = Field(
        1.5, ge=0, description="smallest written opening at 1024 px (scaled with the image width)")

    @field_validator("ratio_quantiles")
    @classmethod
    def _monotone(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) < 2 or any(b < a for a, b in itertools.pairwise(v)) or v[0] <= 0:
            raise ValueError("ratio_quantiles: at least two positive, non-decreasing values")
        return v

    def ratio(self, u: np.ndarray) -> np.ndarray:
        """The ratio at probabilities ``u`` in [0, 1] (the quantile function)."""
        q = np.asarray(self.ratio_quantiles, dtype=float)
        return np.interp(np.asarray(u, dtype=float), np.linspace(0.0, 1.0, len(q)), q)

    def draw_ratios(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return self.ratio(rng.random(n))

    def written(self, width_px: np.ndarray, ratios: np.ndarray, image_width: int) -> np.ndarray:
        """Openings written for these widths and ratios (px), rounded to the quantum, not capped."""
        s = image_width / 1024.0
        o = np.asarray(width_px, dtype=float) * np.asarray(ratios, dtype=float)
        if self.quantum_px > 0:
            quantum = self.quantum_px * s
            o = np.rint(o / quantum) * quantum
        return np.maximum(o, self.min_opening_px * s)


class SamplerConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    candidates: int = Field(2000, ge=1, description="candidates drawn per scene")
    uniform_fraction: float = Field(0.1, ge=0, le=1, description="share drawn uniformly on the mask")
    max_opening_m: float = Field(
        0.10, gt=0, description="gripper's largest opening: wider edge pairs cannot be grasped (the pair "
        "law also caps openings at it)")
    opening_law: Literal["jacquard", "pair"] = Field(
        "jacquard", description="jacquard: opening = closing width (mask run) × the ratio of "
        "`opening` (1.5), as real Jacquard writes it, not capped; pair: the former rule, pair distance × "
        "uniform(opening_factor) + opening_extra_m, capped at max_opening_m")
    opening: OpeningLaw = Field(
        default_factory=OpeningLaw, description="the jacquard law: which width, the ratio, the quantum")
    opening_factor: tuple[float, float] = Field(
        (1.15, 1.8), description="pair law: opening / pair distance range")
    opening_extra_m: float = Field(
        0.004, ge=0, description="pair law: added to every opening; jacquard law: an edge pair is kept if "
        "its distance plus this clearance fits in max_opening_m")
    angle_jitter_deg: float = Field(6.0, ge=0, description="s.d. of the angle noise")
    centre_jitter: float = Field(0.35, ge=0, description="centre jitter along the edges, × pair distance")
    min_edge_height_m: float = Field(0.003, gt=0, description="height step that makes an edge")
    antipodal_cos: float = Field(0.8, ge=0, le=1, description="|cos| between opposing edge normals")
    max_pairs: int = Field(20000, ge=1, description="edge pixels paired at most (subsampled)")
    jaw_m: float = Field(0.02, gt=0, description="jaw size of the candidates (the 2 cm first pass)")
    strategy: Literal["edges", "uniform"] = Field(
        "edges", description="edges: the aligned-edge density; uniform: centres uniform over the image "
        "(the baseline of benchmarks/bench_sampling.py)"
    )


class DedupConfig(BaseModel):
    """Two grasps are duplicates when they are this close in all three respects.

    Pixel thresholds are given for 1024-px images and scale with the image width.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_px: float = Field(
        20.0, ge=0, description="centre distance at 1024 px: 20 packs positions as densely as real "
        "Jacquard's (0.21 pairs of positions within 20 px and 15° per position; docs/objects.md)")
    angle_deg: float = Field(15.0, ge=0, description="angle difference modulo 180°")
    opening_px: float = Field(25.0, ge=0, description="opening difference at 1024 px")


# Robust labels (Dex-Net's idea): a grasp is a label only if it also succeeds a gripper's near-miss
# away: 2.1 px (1.7 mm at the Jacquard camera) off diagonally, turned 4°, opened 5% more or less, each
# way (docs/trial.md measures what they cost and buy).
ROBUST_MOVES: tuple[tuple[float, float, float, float], ...] = (
    (1.5, 1.5, 4.0, 1.05), (-1.5, -1.5, -4.0, 0.95))


class AnnotationConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    sampler: SamplerConfig = Field(default_factory=SamplerConfig)
    dedup: DedupConfig = Field(default_factory=DedupConfig)
    first_jaw_m: float = Field(0.02, gt=0, description="jaw size of pass 1 (the paper's 2 cm)")
    chunk: int = Field(250, ge=1, description="pass 1 judges progress over chunks of this many candidates")
    batch: int = Field(
        25, ge=1, description="pass 1 simulates a chunk in batches of this many, skipping candidates that "
        "duplicate a position kept by an earlier batch (speed only: the labels do not depend on it)")
    min_new_positions: int = Field(3, ge=1, description="a chunk finding fewer new positions is stale")
    stale_chunks: int = Field(
        2, ge=0, description="stop pass 1 after this many stale chunks in a row (0: try every candidate)"
    )
    min_positions: int = Field(
        10, ge=0, description="a scene with fewer positions is never stale, and once its candidates are "
        "tried draws `chunk` more at a time, up to max_candidates_factor × sampler.candidates in all (real "
        "Jacquard: 10th percentile 10 positions per scene, minimum 9); a scene whose whole first draw found "
        "no position draws no more (0: off)")
    max_candidates_factor: int = Field(
        4, ge=1, description="a thin scene draws at most this many × sampler.candidates candidates in all "
        "(1: no top-up)")
    robust_moves: tuple[tuple[float, float, float, float], ...] = Field(
        ROBUST_MOVES, description="robust labels: a success is written only if the same rectangle moved by "
        "each of these also succeeds: (px along the closing direction, px along the jaws, degrees, "
        "opening factor), px at 1024 px and scaled with the image (docs/trial.md; empty: off)")
    robust_moves_other_jaws: int = Field(
        1, ge=0, description="pass 2's jaw sizes are checked with the first this many robust_moves only")
    threads: int = Field(0, ge=0, description="mujoco.rollout threads (0: the calling thread only)")


# --- rendering: the active-stereo sensor and Cycles (jacquard.render) --------------------------------


Vec3 = tuple[float, float, float]


class SGMConfig(BaseModel):
    """Semi-global matching (OpenCV ``StereoSGBM``) and registration settings: the sensor's matcher.

    It lives in the rig, beside the optics it was tuned with, so one :class:`StereoConfig` describes
    the whole sensor (and is saved whole into the dataset card). Defaults were tuned at 1024² so that
    the stereo depth matches real Jacquard's invalid fractions and errors (see
    ``benchmarks/bench_stereo_fidelity.py``); sizes in pixels are given for 1024 px and scaled with
    the image width where noted.

    The texture filter (``texture_threshold``) sits just above the IR sensor's noise (1.6 ×
    ``StereoConfig.noise_sigma``; a 5 × 5 block's s.d. of pure noise scatters by ~14%, so no shadow
    block passes): what it removes is projector shadows, never dim dots, which SGM matches well
    (grazing-lit sphere rims and box sides). Measured with ``benchmarks/bench_stereo_fidelity.py``'s
    figures, 1024², medians over scenes (invalid % of the image / of object pixels / of the object's
    interior, 3 px in from its edge; MAE mm image / object):

    ====================  ================================  ================================
    texture_threshold     27 real meshes, 44 scenes         built-in, 16 scenes
    ====================  ================================  ================================
    0.032 (old)           0.18 / 6.33 / 4.48; 2.21 / 2.88   0.095 / 1.95 / 0.60; 2.20 / 2.75
    0.0144 (-10%)         0.061 / 2.25 / 0.74; 2.21 / 3.04  0.011 / 0.54 / 0.02; 2.20 / 2.88
    **0.016**             0.064 / 2.34 / 0.85; 2.21 / 2.96  0.013 / 0.56 / 0.04; 2.20 / 2.85
    0.0176 (+10%)         0.067 / 2.44 / 0.93; 2.21 / 2.96  0.016 / 0.70 / 0.05; 2.20 / 2.84
    off                   0.058 / 1.92 / 0.60; 2.21 / 3.15  0.008 / 0.53 / 0.02; 2.20 / 2.96
    ====================  ================================  ================================

    Real Jacquard (48 samples): 0.18 / 2.41 / 0.33; 2.3 / 3.2. Half its invalid image pixels
    (0.08% of the image, in every sample) are a band at the left image edge, which this rig does not
    have by design (its IR views cover the RGB view); without that band real is 0.088% of the image,
    which 0.016 meets within ×1.5. A relative filter (s.d. < 0.30 × block mean) reached 0.14% of the
    image only by invalidating the dimmest table regions, failed at 256 px, where the dots blur below
    a pixel, and is sharp (0.30 → 0.35: 0.14% → 0.96% of the image). At 256 px the default table is
    fully valid (0.032: 77%); dots at 40% brightness pass at 512 px and 1024 px but not at 256 px,
    where their blurred contrast is within the noise.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["sgbm", "hh", "hh4", "3way"] = Field(
        "3way", description="OpenCV mode: 5 paths (sgbm), 8 paths (hh, hh4), or the fast 3-way"
    )
    block_size: int = Field(5, ge=1, le=11, description="matching block side, px (odd)")
    p1: float = Field(8.0, ge=0, description="small-jump penalty, × block_size² (OpenCV's P1 / size²)")
    p2: float = Field(32.0, ge=0, description="large-jump penalty, × block_size² (must exceed p1)")
    uniqueness_ratio: int = Field(10, ge=0, le=100, description="best cost must beat the 2nd by this %")
    disp12_max_diff: int = Field(1, description="OpenCV's internal left-right check, px (-1: off)")
    lr_check_px: float = Field(
        1.0, description="full left-right check (a second, right-to-left SGM pass): disparities of the "
        "two views must agree within this, px (-1: off)"
    )
    pre_filter_cap: int = Field(31, ge=1, le=63, description="clip of the x-derivative prefilter")
    texture_threshold: float = Field(
        0.016, ge=0, description="pixels whose block in the left image varies less than this (s.d., [0, 1] "
        "intensities) are invalid, as a sensor's texture filter: projector shadows hold no dots (1.6 × the "
        "sensor noise s.d.; see the class docstring)"
    )
    speckle_window_px: int = Field(
        200, ge=0, description="blobs smaller than this are invalidated (at 1024 px; scaled by area)"
    )
    speckle_range_px: int = Field(1, ge=0, description="disparity spread within one blob, px")
    depth_range_m: tuple[float, float] = Field(
        (0.4, 2.0), description="depths searched when the scene's own range is not known"
    )
    disparity_margin_px: int = Field(2, ge=0, description="margin around the scene's disparity range")
    fill_holes_px: int = Field(2, ge=0, le=4, description="registration holes up to this width are filled")
    fill_tolerance: float = Field(
        0.01, ge=0, description="fill only where the hole's neighbours agree within this fraction of depth"
    )


class StereoConfig(BaseModel):
    """The sensor: optics, projector, IR image formation and the matcher (``sgm``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    baseline_m: float = Field(0.1005, gt=0, description="distance between the IR cameras' optical centres")
    left_offset_m: Vec3 = Field(
        (-0.015, 0.0, 0.0), description="left IR camera relative to the RGB camera, in the RGB camera frame"
    )
    projector_offset_m: Vec3 = Field(
        (-0.04, -0.03, 0.0), description="projector relative to the RGB camera, in the RGB camera frame"
    )
    ir_focal_scale: float = Field(0.8, gt=0, description="IR focal length / RGB focal length (wider view)")
    ir_resolution_scale: float = Field(1.0, gt=0, description="IR image size / RGB image size")
    projector_fov_deg: float = Field(45.0, gt=0, lt=170, description="full field of view of the projector")
    pattern_resolution: int = Field(2048, ge=64, description="projector pattern image size, px")
    dots: int = Field(300000, ge=1, description="dots in the pattern")
    dot_radius_px: float = Field(1.2, gt=0, description="dot radius in the pattern image, px")
    projector_power_w: float = Field(30.0, gt=0, description="spot light power (Blender W)")
    ambient: float = Field(0.05, ge=0, description="uniform IR ambient light, relative to the dots")
    noise_sigma: float = Field(0.01, ge=0, description="IR sensor noise s.d. on [0, 1] intensities")
    samples: int = Field(4, ge=1, description="Cycles samples per IR pixel (not denoised)")
    ray_supersampling: int = Field(
        1, ge=1, le=4, description="ray-cast path: n×n rays per IR pixel (1: one ray, the pattern "
        "prefiltered over the pixel's footprint instead)"
    )
    fixed_pattern_seed: int | None = Field(
        0, description="seed of the projector's pattern, the same in every scene as in a real sensor "
        "(None: the pattern is drawn from each scene's seed)"
    )
    # Cycles gives every surface materials.IR_ALBEDO (0.8); the ray caster's defaults match it.
    plane_albedo: float = Field(0.8, ge=0, le=1, description="IR reflectance of the table (ray-cast path)")
    object_albedo: float = Field(0.8, ge=0, le=1, description="IR reflectance of the object (ray-cast path)")
    sgm: SGMConfig = Field(default_factory=SGMConfig, description="matching and registration")

    def pattern_seed(self, seed: int) -> int:
        return seed if self.fixed_pattern_seed is None else self.fixed_pattern_seed


class RenderConfig(BaseModel):
    """How images are rendered (saved with the dataset: these settings change the pixels).

    The defaults are the cheapest that still look clean at 1024², measured on textured real meshes
    against 32 spp + OIDN HIGH/ACCURATE with 8 bounces (``benchmarks/bench_render.py --sweep``,
    docs/speed.md): 1 spp + OIDN FAST costs 3.0 CPU s per scene and is 1.19 levels RMS off the
    reference (99th percentile 3.7); 2 spp 4.1 s, 1.12 RMS; 8 spp 11.4 s, 0.65 RMS. OIDN HIGH costs
    ~15 s more for 0.2 levels, prefilter NONE is slower and worse, and 2 bounces save nothing.
    Raise ``samples`` and ``denoise_quality`` for hero images, not for training data.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    samples: int = Field(1, ge=1, description="Cycles samples per RGB pixel (denoised)")
    denoise: bool = Field(True, description="OpenImageDenoise on RGB (never on IR)")
    denoise_prefilter: Literal["NONE", "FAST", "ACCURATE"] = "FAST"
    denoise_quality: Literal["FAST", "BALANCED", "HIGH"] = Field(
        "FAST", description="OIDN model: FAST costs ~1.5 CPU s at 1024², HIGH ~3 s more")
    max_bounces: int = Field(4, ge=0, description="light path bounces (all kinds)")
    filter_width_px: float = Field(1.5, ge=0.01, description="Blackman-Harris pixel filter")
    device: Literal["auto", "cpu"] = Field("auto", description="auto: a GPU when Cycles finds one")
    threads: int = Field(0, ge=0, description="CPU render threads (0: all cores)")


# --- every stage together (jacquard.generate) --------------------------------------------------------


class RenderSettings(BaseModel):
    """Rendering stage: Blender RGB and the active-stereo depth."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = Field(True, description="False: geometry only (no RGB, no stereo depth)")
    blender: RenderConfig = Field(default_factory=RenderConfig)
    stereo: StereoConfig = Field(default_factory=StereoConfig)
    ir: Literal["raycast", "blender"] = Field("raycast", description="how the IR pair is rendered")
    min_mask_iou: float = Field(0.9, ge=0, le=1, description="render vs geometry mask agreement")


class GenerateConfig(BaseModel):
    """Every setting of every stage; saved with the dataset."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = 0
    scenes_per_object: int = Field(5, ge=1)
    resolution: int = Field(1024, ge=16, description="image width and height, px")
    objects: ObjectConfig = Field(default_factory=ObjectConfig)
    physics: PhysicsConfig = Field(default_factory=PhysicsConfig)
    settle: SettleConfig = Field(default_factory=SettleConfig)
    framing: FramingConfig = Field(default_factory=FramingConfig)
    gripper: GripperConfig = Field(default_factory=GripperConfig)
    trial: TrialConfig = Field(default_factory=TrialConfig)
    annotation: AnnotationConfig = Field(default_factory=AnnotationConfig)
    render: RenderSettings = Field(default_factory=RenderSettings)

    @classmethod
    def load(cls, path: str | Path | None = None, overrides: dict | None = None) -> GenerateConfig:
        """Settings from a TOML file (any subset, nested by stage), then non-None ``overrides``."""
        import tomllib

        data: dict = {}
        if path is not None:
            try:
                data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
            except FileNotFoundError:
                raise DataError(path, "file is missing") from None
            except tomllib.TOMLDecodeError as e:
                raise DataError(path, f"invalid TOML ({e})") from None
        merged = merge_settings(data, overrides or {})
        try:
            return cls.model_validate(merged)
        except ValidationError as e:
            where = path if path is not None else "<options>"
            first = e.errors()[0]
            loc = ".".join(str(x) for x in first["loc"])
            raise DataError(where, f"bad setting {loc}: {first['msg']}") from None


def merge_settings(base: dict, overrides: dict) -> dict:
    """Deep-merge ``overrides`` into ``base``, skipping None values (options not given)."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict):
            sub = merge_settings(out.get(key, {}) if isinstance(out.get(key), dict) else {}, value)
            if sub:
                out[key] = sub
        elif value is not None:
            out[key] = value
    return out
