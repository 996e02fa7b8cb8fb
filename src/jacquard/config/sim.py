"""Settings of the simulation: MuJoCo physics, settling, framing, the gripper and the trial script.

A label is only reproducible if SGT rebuilds exactly the simulation that produced it, so nothing in
``jacquard.sim`` has a hidden constant: every parameter lives here and is recorded in scene.json,
with defaults chosen so that light fingers grip stiffly (``PhysicsConfig`` says how). ``to_dict()``
gives a plain JSON-ready dict; ``Model.from_dict(d)`` reads it back.
"""

from __future__ import annotations

from typing import ClassVar, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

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
    sleep: bool = Field(
        True, description="in a scene of several objects, objects at rest sleep (MuJoCo's sleeping "
        "islands, islands on) until something touches them: trials 0.56x the CPU, the same outcomes; "
        "a one-object model never sleeps (docs/clutter.md)"
    )
    solver_iterations: int = Field(100, gt=0)
    solver_tolerance: float = Field(1e-8, gt=0)
    gravity: float = Field(-9.81, description="gravity along world z, m/s²")
    object_friction: Triple = Field((0.5, 0.005, 0.0001), description="sliding, torsional (m), rolling (m)")
    plane_friction: Triple = Field((0.5, 0.005, 0.0001), description="sliding, torsional (m), rolling (m)")

    # Settings added after scene records were first written, with the value that records lacking
    # them ran with, so that SGT re-runs an older scene exactly as it was labelled.
    ADDED_SINCE_RECORDS: ClassVar[dict[str, object]] = {"islands": True, "sleep": False}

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
