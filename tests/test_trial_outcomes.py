"""Every outcome a grasp trial can give, each produced by a physical scenario built for it.

Each scenario is a real MuJoCo trial (``run_trials``, both the step loop and ``mujoco.rollout``) on an
analytic object, with the few physics, gripper or trial settings that make its cause plain; most
come with a control, the same scene with the cause removed, which gives another outcome. So each
outcome rule is shown to fire for its physical reason, not by accident of the defaults. The list of
scenarios must cover the whole ``Outcome`` enum: a new reason without a scenario fails the suite.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from jacquard.config.sim import GripperConfig, PhysicsConfig, TrialConfig
from jacquard.grasp import GraspPose
from jacquard.objects.types import PreparedObject
from jacquard.sim.script import Outcome, Schedule
from jacquard.sim.settle import ObjectPose
from jacquard.sim.trial import GraspSimulator, SceneState, TrialResult, run_trials
from tests.sim_shapes import bench, box, on_plane, ring

DOWN = (0.0, 0.0, -1.0)
CUBE = 0.05  # side of the test cube, m
STEEL = 8000.0  # kg/m³
SEAT = 0.08 + 0.015 / 2  # centre height of the default bench's seat, m
# Trial definition 1: every touch on the way in or at the grasp pose rejects.
V1 = TrialConfig(approach_axis="surface_normal", grasp_height="centre_pixel", guarded_approach=False)


@dataclass(frozen=True)
class Setup:
    """One trial: an object resting unrotated on the plane, a grasp and the settings that differ;
    ``neighbours``, other objects of the scene at their poses."""

    obj: PreparedObject
    grasp: GraspPose
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    neighbours: tuple[tuple[PreparedObject, ObjectPose], ...] = ()

    @property
    def scene(self) -> SceneState:
        return SceneState([self.obj, *(o for o, _ in self.neighbours)],
                          [on_plane(self.obj), *(p for _, p in self.neighbours)])

    def run(self) -> tuple[TrialResult, TrialResult]:
        """The trial through the step loop and through ``mujoco.rollout``."""
        scene = self.scene
        kw = {"physics": self.physics, "gripper": self.gripper, "trial": self.trial}
        (loop,) = run_trials(scene, [self.grasp], batched=False, **kw)
        (batch,) = run_trials(scene, [self.grasp], batched=True, **kw)
        return loop, batch


@dataclass(frozen=True)
class Scenario:
    """A setup that must end in ``outcome``; ``control`` removes the cause and ends in ``control_outcome``."""

    name: str
    outcome: Outcome
    setup: Callable[[], Setup]
    control: Callable[[], Setup] | None = None
    control_outcome: Outcome | None = None


def cube_from_above(offset=(0.0, 0.0), opening=CUBE, density=500.0, **settings) -> Setup:
    """A top-down grasp across the 5 cm cube (closing along x, 2 cm jaws)."""
    centre = np.array([offset[0], offset[1], CUBE])
    grasp = GraspPose(centre, DOWN, (1.0, 0.0, 0.0), opening, 0.02)
    return Setup(box(CUBE, CUBE, CUBE, density=density), grasp, **settings)


def cube_pair_from_above(gap: float, opening: float) -> Setup:
    """Two 4 cm cubes side by side along x, ``gap`` apart, grasped from above at the first one's
    centre (closing along x)."""
    side = 0.04
    cube = box(side, side, side)
    neighbour = ObjectPose([side + gap, 0.0, side / 2], [1.0, 0.0, 0.0, 0.0])
    grasp = GraspPose([(side + gap) / 2 if opening > side else 0.0, 0.0, side], DOWN, (1.0, 0.0, 0.0),
                      opening, 0.02)
    return Setup(cube, grasp, neighbours=((box(side, side, side), neighbour),))


def bench_seat_from_the_side(grasp_depth: float = 0.02, **settings) -> Setup:
    """The bench's seat pinched top and bottom from its long side (closing axis vertical): the lower
    finger goes under the seat, its tip past the bench's com (for the default grasp depth)."""
    grasp = GraspPose([0.0, -0.02, SEAT], (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), 0.025, 0.02)
    trial = settings.pop("trial", TrialConfig())
    trial = trial.model_copy(update={"grasp_depth": grasp_depth})
    return Setup(bench(), grasp, trial=trial, **settings)


def bench_leg_from_inside(length: float, approach_distance: float = 0.10, guarded: bool = False) -> Setup:
    """A leg of a bench pinched across its depth, approached horizontally from under the seat
    (definition 1's rejection on the way in unless ``guarded``)."""
    b = bench(length=length)
    inner = length / 2 - 0.01  # the leg's inner face
    grasp = GraspPose([inner, 0.0, 0.04], (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.04, 0.02)
    trial = TrialConfig(approach_distance=approach_distance, guarded_approach=guarded)
    return Setup(b, grasp, trial=trial)


def ring_wall_from_above(max_opening: float) -> Setup:
    """The right wall of a ring pinched from above, one finger inside the 2 cm hole."""
    r = ring(hole=(0.02, 0.04), wall=0.01, height=0.03)
    grasp = GraspPose([0.015, 0.0, 0.03], DOWN, (1.0, 0.0, 0.0), 0.01, 0.02)
    return Setup(r, grasp, gripper=GripperConfig(max_opening=max_opening))


def slippery(mu: float) -> dict:
    """Object and finger pads with sliding friction ``mu`` (a contact takes the larger of the two)."""
    return {
        "physics": PhysicsConfig(object_friction=(mu, 0.005, 0.0001)),
        "gripper": GripperConfig(finger_friction=(mu, 0.005, 0.0001)),
    }


WEAK = GripperConfig(grip_force=2.0)  # 2 N per finger: 4 N of friction on rubber pads
JERKY = TrialConfig(move_time=0.05)  # the 20 cm move in 50 ms: ~500 m/s² peak, against 3 m/s² by default

SCENARIOS = [
    Scenario(
        # Pinched across both cubes (1 mm apart, 8.1 cm between the outer faces), the jaws squeeze
        # them together and lift the pair; closing on the first cube alone lifts only that one.
        "two_cubes_pinched_together",
        Outcome.DOUBLE_PICK,
        lambda: cube_pair_from_above(gap=0.001, opening=0.081),
        lambda: cube_pair_from_above(gap=0.03, opening=0.04),
        Outcome.SUCCESS,
    ),
    Scenario(
        "cube_across_the_top",
        Outcome.SUCCESS,
        lambda: cube_from_above(),
    ),
    Scenario(
        # Jaws 1 cm narrower than the cube: the guarded approach stops the fingers on its top, and
        # nothing is between the pads there.
        "fingers_land_on_the_cube",
        Outcome.REJECTED_EMPTY,
        lambda: cube_from_above(opening=0.01),
        lambda: cube_from_above(opening=CUBE),
        Outcome.SUCCESS,
    ),
    Scenario(
        # Trial definition 1 (no guarded approach): the same pads inside the cube at the grasp pose.
        "finger_inside_the_cube",
        Outcome.REJECTED_COLLISION,
        lambda: cube_from_above(opening=0.01, trial=V1),
        lambda: cube_from_above(opening=CUBE, trial=V1),
        Outcome.SUCCESS,
    ),
    Scenario(
        # The gripper fits between the legs of a 15 cm bench at the grasp, but 10 cm back along the
        # approach, where the trial starts, the palm is inside the other leg; starting 3 cm back it is not.
        "approach_starts_inside_the_other_leg",
        Outcome.REJECTED_COLLISION,
        lambda: bench_leg_from_inside(0.15),
        lambda: bench_leg_from_inside(0.15, approach_distance=0.03),
        Outcome.SUCCESS,
    ),
    Scenario(
        # The jaws close on the air, the pads 5 mm beside the cube (along the jaw axis).
        "jaws_beside_the_cube",
        Outcome.REJECTED_EMPTY,
        lambda: cube_from_above(offset=(0.0, 0.04)),
        lambda: cube_from_above(offset=(0.0, 0.0)),
        Outcome.SUCCESS,
    ),
    Scenario(
        # A 1 kg steel cube (9.8 N) in a 2 × 2 N grip on μ = 1 pads: it never leaves the plane.
        "steel_cube_in_a_weak_grip",
        Outcome.NOT_LIFTED,
        lambda: cube_from_above(density=STEEL, gripper=WEAK),
        lambda: cube_from_above(density=STEEL),
        Outcome.SUCCESS,
    ),
    Scenario(
        # The weak grip lifts the 62 g cube, but a jerky move shakes it out of the fingers.
        "weak_grip_and_a_jerky_move",
        Outcome.DROPPED,
        lambda: cube_from_above(gripper=WEAK, trial=JERKY),
        lambda: cube_from_above(gripper=WEAK),
        Outcome.SUCCESS,
    ),
    Scenario(
        # The bench rests on the lower finger, so the lift needs no friction; on pads with μ = 0.01 it
        # slides along the finger in a quick move (150 ms) and ends ~8 cm past the carried position.
        "bench_slides_on_slippery_pads",
        Outcome.SLIPPED,
        lambda: bench_seat_from_the_side(trial=TrialConfig(move_time=0.15), **slippery(0.01)),
        lambda: bench_seat_from_the_side(trial=TrialConfig(move_time=0.15)),
        Outcome.NOT_RELEASED,
    ),
    Scenario(
        # Opened, the lower finger goes 4.25 cm down and the bench, its com above the finger, lands on
        # it (a fall under release_fall = 5 cm); with the tips only 5 mm under the seat it tips off.
        "bench_stays_on_the_lower_finger",
        Outcome.NOT_RELEASED,
        lambda: bench_seat_from_the_side(),
        lambda: bench_seat_from_the_side(grasp_depth=0.005),
        Outcome.SUCCESS,
    ),
    Scenario(
        # Opening to 16 cm, the finger inside the ring's hole throws the ring 7 cm aside before it has
        # fallen 5 cm; opening to the default 10 cm it pushes it less than target_radius.
        "finger_in_the_hole_throws_the_ring",
        Outcome.MISSED_TARGET,
        lambda: ring_wall_from_above(max_opening=0.16),
        lambda: ring_wall_from_above(max_opening=0.10),
        Outcome.SUCCESS,
    ),
]


def test_every_outcome_has_a_scenario():
    assert {s.outcome for s in SCENARIOS} == set(Outcome)
    assert len({s.name for s in SCENARIOS}) == len(SCENARIOS)


def _phase_checks(res: TrialResult, setup: Setup) -> None:
    """Where the trial stopped tells which rule decided it (steps are checkpoints of the schedule)."""
    trial = setup.trial
    sch = Schedule.of(trial, setup.physics.timestep)
    if res.reason.rejected:
        assert res.steps == 0 and res.final_state is None and res.lift == 0.0
        return
    assert res.final_state is not None
    if res.reason is Outcome.NOT_LIFTED:
        assert sch.lift_start < res.steps <= sch.hold_end and res.lift < trial.min_lift
    elif res.reason is Outcome.DROPPED:
        assert sch.lift_start < res.steps <= sch.hold_end
    elif res.reason is Outcome.DOUBLE_PICK:
        assert res.steps == sch.hold_end and res.lift >= trial.min_lift and res.lifted is not None
    elif res.reason is Outcome.SLIPPED:
        assert res.steps == sch.hold_end and res.lift >= trial.min_lift
    elif res.reason is Outcome.NOT_RELEASED:
        assert res.steps == sch.total and res.lift >= trial.min_lift
    else:  # left the fingers during the release: success or missed_target
        assert sch.hold_end < res.steps <= sch.total and res.lift >= trial.min_lift


def _check(setup: Setup, expected: Outcome) -> TrialResult:
    loop, batch = setup.run()
    assert loop.reason is expected, f"step loop gave {loop.reason}, expected {expected}"
    assert batch.same_as(loop), "rollout and step loop disagree"
    assert loop.success is (expected is Outcome.SUCCESS)
    _phase_checks(loop, setup)
    return loop


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_scenario_gives_its_outcome(scenario: Scenario):
    _check(scenario.setup(), scenario.outcome)
    if scenario.control is not None:
        assert scenario.control_outcome is not None and scenario.control_outcome is not scenario.outcome
        _check(scenario.control(), scenario.control_outcome)


def _com_shift(setup: Setup, step: int) -> np.ndarray:
    """The object's com at ``step`` minus its settled com (step loop, recorded by a callback)."""
    scene = on_plane(setup.obj)
    sim = GraspSimulator(setup.obj, setup.grasp.jaw, setup.physics, setup.gripper, setup.trial)
    seen: dict[int, np.ndarray] = {}

    def record(k: int, data) -> None:
        if k == step:
            seen[k] = sim.script.com_world(data.qpos) - sim.script.com_world(scene.qpos)

    sim.run(scene, setup.grasp, callback=record)
    return seen[step]


def test_a_trial_in_a_scene_of_several_objects_names_the_one_it_lifted():
    pair = cube_pair_from_above(gap=0.03, opening=0.04)
    on_first = _check(pair, Outcome.SUCCESS)
    neighbour = pair.neighbours[0][1].position
    on_second = replace(pair, grasp=replace(pair.grasp, center=pair.grasp.center + [neighbour[0], 0.0, 0.0]))
    assert (on_first.lifted, _check(on_second, Outcome.SUCCESS).lifted) == (0, 1)
    assert on_first.to_dict()["lifted"] == 0
    alone = _check(cube_from_above(), Outcome.SUCCESS)
    assert alone.lifted is None and "lifted" not in alone.to_dict()  # one object: as ever
    missed = _check(replace(pair, grasp=replace(pair.grasp, center=pair.grasp.center + [0.0, 0.5, 0.0])),
                    Outcome.REJECTED_EMPTY)
    assert missed.lifted is None


def test_slipped_bench_is_held_high_but_off_the_carried_position():
    setup = bench_seat_from_the_side(trial=TrialConfig(move_time=0.15), **slippery(0.01))
    sch = Schedule.of(setup.trial, setup.physics.timestep)
    shift = _com_shift(setup, sch.hold_end)
    move = setup.trial.move_distance * np.array(setup.trial.move_direction)
    assert np.hypot(*(shift[:2] - move)) > setup.trial.carry_tolerance
    assert shift[2] == pytest.approx(setup.trial.lift_height, abs=0.01)  # still held at full height


def test_approach_rejection_is_the_start_pose_not_the_grasp_pose():
    """Rejected on the 15 cm bench, the same grasp on a 20 cm bench (the other leg 5 cm farther from
    where the approach starts) is accepted (with the default kinematic approach and a simulated one)."""
    near = bench_leg_from_inside(0.15)
    far = bench_leg_from_inside(0.20)
    for setup, expected in ((near, Outcome.REJECTED_COLLISION), (far, None)):
        for trial in (setup.trial, setup.trial.model_copy(update={"approach_time": 0.5})):
            sim = GraspSimulator(setup.obj, setup.grasp.jaw, trial=trial)
            assert sim.reject(on_plane(setup.obj), setup.grasp) is expected


def test_kinematic_approach_rejects_a_path_through_the_object():
    """On the 10 cm bench the pose 10 cm back is beyond the other leg and the grasp pose is free, but
    the path between crosses the leg. A simulated approach, which checks only its start, runs the
    trial and its 2 kN palm servos shove the gripper through the leg; the kinematic sweep rejects it,
    and accepts the same grasp approached from 3 cm back, clear of that leg."""
    through = bench_leg_from_inside(0.10)
    simulated = through.trial.model_copy(update={"approach_time": 0.5})
    assert through.trial.kinematic_approach and not simulated.kinematic_approach
    scene = on_plane(through.obj)
    pushed = GraspSimulator(through.obj, 0.02, trial=simulated)
    assert pushed.reject(scene, through.grasp) is None
    assert pushed.run(scene, through.grasp).steps > 0
    assert GraspSimulator(through.obj, 0.02, trial=through.trial).reject(scene, through.grasp) is (
        Outcome.REJECTED_COLLISION
    )
    short = bench_leg_from_inside(0.10, approach_distance=0.03)
    assert GraspSimulator(short.obj, 0.02, trial=short.trial).reject(scene, short.grasp) is None


def test_kinematic_approach_starts_at_the_grasp_pose_at_rest():
    """No approach steps, the palm at the grasp pose from step 0; a simulated approach of any
    duration keeps at least one step."""
    setup = cube_from_above()
    sim = GraspSimulator(setup.obj, 0.02, trial=setup.trial)
    assert sim.script.schedule.bounds[0] == 0 and not sim.script.schedule.approach.any()
    plan = sim.plan(setup.grasp)
    q = sim.script.initial_qpos(on_plane(setup.obj), plan, sim.layout, sim.model.nq)
    assert q[sim.layout.palm_qpos : sim.layout.palm_qpos + 3].tolist() == [0.0, 0.0, 0.0]
    controls = sim.script.controls([plan], 0, 1)[0, 0]
    assert controls[:3].tolist() == [0.0, 0.0, 0.0]  # the palm's target is where it starts
    assert Schedule.of(TrialConfig(approach_time=1e-4), 0.002).bounds[0] == 1


def test_a_long_bar_holds_near_its_end_as_real_jacquard_labels_it():
    """Real Jacquard labels long objects end to end; rubber pads' 5 mm of torsional friction let a
    60 cm, 0.6 kg bar turn out of the fingers when held 25 cm from its centre, the default does not,
    and at the centre both hold (so the setting changes only what torque decides)."""
    length, side = 0.60, 0.03
    bar = box(length, side, side, density=0.6 / (length * side * side))

    def across(x: float) -> GraspPose:
        return GraspPose(np.array([x, 0.0, side]), DOWN, (0.0, 1.0, 0.0), side, 0.02)

    rubber = GripperConfig(finger_friction=(1.0, 0.005, 0.0001))
    _check(Setup(bar, across(0.25)), Outcome.SUCCESS)
    _check(Setup(bar, across(0.25), gripper=rubber), Outcome.NOT_LIFTED)
    _check(Setup(bar, across(0.0), gripper=rubber), Outcome.SUCCESS)
