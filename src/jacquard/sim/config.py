"""Every number the simulation depends on, as pydantic models that go into scene.json.

A label is only reproducible if SGT rebuilds exactly the simulation that produced it, so nothing in
``jacquard.sim`` has a hidden constant: physics, gripper and trial script parameters all live here,
with defaults from DESIGN.md ("Facts measured for the simulator"). ``to_dict()`` gives a plain
JSON-ready dict; ``Model.from_dict(d)`` reads it back.
"""

from __future__ import annotations

from typing import Self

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
    solver_iterations: int = Field(100, gt=0)
    solver_tolerance: float = Field(1e-8, gt=0)
    gravity: float = Field(-9.81, description="gravity along world z, m/s²")
    object_friction: Triple = Field((0.5, 0.005, 0.0001), description="sliding, torsional (m), rolling (m)")
    plane_friction: Triple = Field((0.5, 0.005, 0.0001), description="sliding, torsional (m), rolling (m)")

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
        (1.0, 0.005, 0.0001), description="rubber pads: sliding, torsional, rolling"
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
    approach_time: float = Field(0.5, gt=0, description="s")
    grasp_depth: float = Field(0.02, ge=0, description="fingertips go this far past the surface point, m")
    plane_clearance: float = Field(
        0.003, ge=0, description="grasp depth is cut to keep fingertips this high, m"
    )
    close_time: float = Field(0.5, gt=0, description="s")
    close_ramp: float = Field(
        0.6, gt=0, le=1, description="fraction of close_time the finger target ramps over"
    )
    lift_height: float = Field(0.20, gt=0, description="m")
    lift_time: float = Field(0.6, gt=0, description="s")
    move_distance: float = Field(0.20, ge=0, description="m")
    move_direction: tuple[float, float] = Field((1.0, 0.0), description="world xy direction of the move")
    move_time: float = Field(0.6, gt=0, description="s")
    hold_time: float = Field(0.2, ge=0, description="s")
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

    @field_validator("move_direction")
    @classmethod
    def _direction(cls, v: tuple[float, float]) -> tuple[float, float]:
        n = (v[0] ** 2 + v[1] ** 2) ** 0.5
        if n == 0:
            raise ValueError("move_direction must be non-zero")
        return (v[0] / n, v[1] / n)
