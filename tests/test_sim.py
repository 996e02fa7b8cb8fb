"""The simulator: settling, gripper, kinematic rejection, grasp trials, batching, determinism."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import subprocess
import sys
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import trimesh

from jacquard.config.sim import GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.grasp import GraspPose
from jacquard.objects.types import PreparedObject
from jacquard.sim.gripper import GripperGeometry, snap_jaw
from jacquard.sim.model import ModelError, build_mjcf, build_model
from jacquard.sim.script import Outcome, Schedule
from jacquard.sim.settle import ObjectPose, SettleError, hull_heights, poses_qpos, settle, settle_objects
from jacquard.sim.trial import GraspSimulator, SceneState, run_trials
from tests.sim_shapes import box, cylinder, l_shape

DOWN = np.array([0.0, 0.0, -1.0])


def flat(size: tuple[float, float, float]) -> ObjectPose:
    """A box of ``size`` lying flat at the origin, axes aligned with the world."""
    return ObjectPose([0.0, 0.0, size[2] / 2], [1.0, 0.0, 0.0, 0.0])


def top_down(
    pose: ObjectPose, height: float, closing=(1.0, 0.0, 0.0), opening=0.05, jaw=0.02, offset=(0.0, 0.0)
) -> GraspPose:
    centre = pose.position + np.array([offset[0], offset[1], height / 2])
    return GraspPose(centre, DOWN, np.array(closing, dtype=float), opening, jaw)


@pytest.fixture(scope="module")
def cube() -> SceneState:
    obj = box(0.05, 0.05, 0.05)
    return SceneState(obj, settle(obj, 0, drop=ObjectPose([0, 0, 0.05], [1, 0, 0, 0])).require().pose)


@pytest.fixture(scope="module")
def cube_sim(cube: SceneState) -> GraspSimulator:
    return GraspSimulator(cube.obj, 0.02)


# --- config ----------------------------------------------------------------------------------------
def test_configs_round_trip_through_json():
    for cfg in (PhysicsConfig(), SettleConfig(), GripperConfig(), TrialConfig()):
        d = json.loads(json.dumps(cfg.to_dict()))
        assert type(cfg).from_dict(d) == cfg
    assert PhysicsConfig().solref == (0.004, 1.0)
    assert GripperConfig().jaw_sizes == (0.01, 0.02, 0.03, 0.04, 0.06)


def test_contact_islands_are_off_by_default_and_on_for_records_that_predate_the_setting():
    """Islands off is the default (docs/speed.md); a scene record written before the setting existed
    ran with MuJoCo's islands, so it is read back with them, and re-simulated as it was labelled."""
    island = int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    for islands in (False, True):
        model = build_model(box(0.05, 0.05, 0.05), PhysicsConfig(islands=islands))
        assert bool(model.opt.disableflags & island) is not islands
    assert PhysicsConfig().islands is False
    older = PhysicsConfig().to_dict()
    del older["islands"]
    assert PhysicsConfig.from_record(older) == PhysicsConfig(islands=True)
    assert PhysicsConfig.from_record(PhysicsConfig().to_dict()) == PhysicsConfig()


def test_config_refuses_unresolvable_stiffness():
    with pytest.raises(ValueError, match="solref"):
        PhysicsConfig(timestep=0.004, solref=(0.004, 1.0))


def test_snap_jaw():
    sizes = GripperConfig().jaw_sizes
    assert snap_jaw(0.021, sizes) == 0.02
    assert snap_jaw(0.07, sizes) == 0.06
    assert snap_jaw(0.0, sizes) == 0.01


# --- model -----------------------------------------------------------------------------------------
def test_model_uses_given_mass_and_drops_flat_hulls():
    obj = l_shape()
    sliver = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.01, 0.01, 0]], dtype=float)
    obj.hulls.append(sliver)
    model = build_model(obj, PhysicsConfig(), GripperConfig(), 0.02)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    assert model.body_mass[body] == pytest.approx(obj.mass)
    assert int((model.geom_bodyid == body).sum()) == 2


def test_model_without_any_hull_is_an_error():
    obj = box(0.05, 0.05, 0.05)
    obj.hulls[:] = [obj.hulls[0][:3]]
    with pytest.raises(ModelError, match="no convex hull"):
        build_model(obj, PhysicsConfig())


def test_gripper_geometry_is_as_documented():
    g = GripperGeometry(GripperConfig(), 0.04)
    assert np.allclose(g.finger_half * 2, [0.01, 0.04, 0.05])
    assert g.pregrasp_half_opening(0.05) == pytest.approx(0.03)
    assert g.pregrasp_half_opening(0.2) == pytest.approx(0.05)  # capped at the 10 cm max opening
    model = build_model(box(0.05, 0.05, 0.05), PhysicsConfig(), GripperConfig(), 0.04)
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "finger_a")
    assert np.allclose(model.geom_size[gid], g.finger_half)


# --- settling --------------------------------------------------------------------------------------
def test_box_settles_flat_on_the_plane():
    size = np.array([0.05, 0.04, 0.03])
    res = settle(box(*size), seed=3)
    assert res.settled and res.reason == "settled"
    rot = res.pose.rotation
    up = int(np.argmax(np.abs(rot[2])))  # the body axis that ends up vertical
    assert abs(rot[2, up]) > 0.999
    assert res.pose.position[2] == pytest.approx(size[up] / 2, abs=5e-4)
    assert np.linalg.norm(res.pose.quaternion) == pytest.approx(1.0)


def test_settling_is_seeded():
    obj = box(0.05, 0.04, 0.03)
    a, b, c = settle(obj, 7), settle(obj, 7), settle(obj, 8)
    assert np.array_equal(a.pose.qpos, b.pose.qpos)
    assert not np.array_equal(a.drop.qpos, c.drop.qpos)


PILE = (box(0.06, 0.04, 0.03), cylinder(0.03, 0.1), l_shape(), box(0.1, 0.05, 0.02))


def test_objects_dropped_one_after_another_rest_together_on_the_table():
    res = settle_objects(PILE, [1, 2, 3, 4], xy_radius=0.06).require()
    assert len(res.poses) == len(res.stages) == len(PILE)
    for i, (obj, pose, drop) in enumerate(zip(PILE, res.poses, res.drops, strict=True)):
        low, _ = hull_heights(obj, pose)
        assert low > -1e-3 and pose.position[2] < drop.position[2]  # fell, none under the table
        if i:  # dropped above the pile already down
            below = max(hull_heights(o, p)[1] for o, p in zip(PILE[:i], res.poses[:i], strict=True))
            assert hull_heights(obj, drop)[0] > below
    # At rest as a whole: left alone in the trial physics, nothing moves.
    model = build_model(PILE, PhysicsConfig())
    data = mujoco.MjData(model)
    data.qpos[:] = poses_qpos(res.poses)
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert np.abs(data.qpos - poses_qpos(res.poses)).max() < 2e-3


def test_a_pile_is_seeded_and_one_object_settles_as_ever():
    a, b = settle_objects(PILE, [1, 2, 3, 4]), settle_objects(PILE, [1, 2, 3, 4])
    assert np.array_equal(poses_qpos(a.poses), poses_qpos(b.poses)) and a.to_dict() == b.to_dict()
    assert not np.array_equal(poses_qpos(a.poses), poses_qpos(settle_objects(PILE, [1, 2, 3, 5]).poses))
    (one,) = settle_objects(PILE[:1], [7]).poses
    assert np.array_equal(one.qpos, settle(PILE[0], 7).pose.qpos)


def _two_cubes(physics: PhysicsConfig) -> tuple[SceneState, list[GraspPose]]:
    """A 5 cm cube grasped from above, a second one resting 15 cm away (never touched), and
    grasps on the first, on the second and on nothing."""
    first, second = box(0.05, 0.05, 0.05), box(0.05, 0.05, 0.05)
    scene = SceneState([first, second], [flat((0.05, 0.05, 0.05)),
                                         ObjectPose([0.15, 0.0, 0.025], [1.0, 0.0, 0.0, 0.0])])
    on_first = top_down(scene.poses[0], 0.05, opening=0.07)
    grasps = [on_first, replace(on_first, center=on_first.center + [0.15, 0.0, 0.0]),
              replace(on_first, center=on_first.center + [0.0, 0.3, 0.0]),
              top_down(scene.poses[0], 0.05, closing=(np.cos(0.6), np.sin(0.6), 0.0), opening=0.08,
                       offset=(0.02, 0.02))]
    return scene, grasps


def test_only_trial_models_of_several_objects_sleep():
    """Sleeping (islands on, the gripper never asleep) is for a trial model of several objects; a
    one-object model and the settling model are the very models they were before the setting."""
    sleep_bit = int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    island = int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    awake, sleepy = PhysicsConfig(sleep=False), PhysicsConfig()
    pair = [box(0.05, 0.05, 0.05), box(0.04, 0.04, 0.04)]
    model = build_model(pair, sleepy, GripperConfig(), 0.02)
    assert model.opt.enableflags & sleep_bit and not model.opt.disableflags & island
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "palm")
    assert model.tree_sleep_policy[model.body_treeid[palm]] == mujoco.mjtSleepPolicy.mjSLEEP_NEVER
    assert not build_model(pair, awake, GripperConfig(), 0.02).opt.enableflags & sleep_bit
    assert not build_model(pair, sleepy).opt.enableflags & sleep_bit  # settling
    one = pair[:1]
    assert build_mjcf(one, sleepy, GripperConfig(), 0.02) == build_mjcf(one, awake, GripperConfig(), 0.02)
    older = PhysicsConfig().to_dict()
    del older["sleep"]
    assert PhysicsConfig.from_record(older).sleep is False  # a record from before ran awake


def test_an_untouched_neighbour_sleeps_and_trials_stay_functions_of_their_inputs():
    """The neighbour 15 cm away sleeps through the trial (its contacts are skipped); outcomes are
    those of the awake simulation, the batch equals the step loop bit for bit, and a trial's result
    does not depend on the trials run before it on the same simulator (the sleep state is kept
    outside the physics state, so nothing of one trial may leak into the next)."""
    scene, grasps = _two_cubes(PhysicsConfig())
    sim = GraspSimulator(scene.objects, 0.02)
    awake_trees: list[int] = []
    sim.run(scene.poses, grasps[0], callback=lambda step, d: awake_trees.append(int(d.ntree_awake)))
    assert min(awake_trees) < sim.model.ntree
    plain = GraspSimulator(scene.objects, 0.02, physics=PhysicsConfig(sleep=False))
    seen: list[int] = []
    plain.run(scene.poses, grasps[0], callback=lambda step, d: seen.append(int(d.ntree_awake)))
    assert min(seen) == plain.model.ntree  # without sleeping, every tree is awake throughout

    loop = run_trials(scene, grasps, batched=False)
    batch = run_trials(scene, grasps)
    backwards = run_trials(scene, grasps[::-1])[::-1]
    assert all(a.same_as(b) and a.same_as(c) for a, b, c in zip(loop, batch, backwards, strict=True))
    awake = run_trials(scene, grasps, physics=PhysicsConfig(sleep=False))
    assert [r.reason for r in loop] == [r.reason for r in awake]
    assert [(r.reason, r.lifted) for r in loop[:3]] == [(Outcome.SUCCESS, 0), (Outcome.SUCCESS, 1),
                                                        (Outcome.REJECTED_EMPTY, None)]


def test_tilted_rod_ends_lying_down():
    rod = cylinder(0.005, 0.2, segments=16)
    tilt = np.deg2rad(30.0)
    drop = ObjectPose([0.0, 0.0, 0.12], [np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0])
    res = settle(rod, 0, drop=drop).require()
    axis = res.pose.rotation[:, 2]
    assert abs(axis[2]) < 0.02  # horizontal
    assert res.pose.position[2] == pytest.approx(0.005, abs=5e-4)


def test_settle_limit_is_reported_and_can_raise():
    res = settle(box(0.05, 0.05, 0.05), 0, config=SettleConfig(max_sim_time=0.05))
    assert not res.settled and res.reason == "sim_time_limit"
    with pytest.raises(SettleError, match="sim_time_limit"):
        res.require()


def weeble(radius: float = 0.15, height: float = 0.09, density: float = 25.0) -> PreparedObject:
    """A hollow roly-poly toy: a hemisphere of ``radius`` under a cylinder of ``height``, one convex hull.

    Uniformly dense (30 cm wide, 335 g by default), its com lies 8 mm below the hemisphere's centre,
    so it rocks slowly on its round bottom; the fine facets (48 rings of 64) give it many shallow
    wells near upright.
    """
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    rings = [np.column_stack([radius * np.cos(p) * np.cos(t), radius * np.cos(p) * np.sin(t),
                              np.full(64, -radius * np.sin(p))]) for p in np.linspace(0, np.pi / 2, 49)[:-1]]
    top = np.column_stack([radius * np.cos(t), radius * np.sin(t), np.full(64, height)])
    hull = trimesh.convex.convex_hull(np.vstack([*rings, [[0.0, 0.0, -radius]], top]))
    hull.density = density
    v = np.asarray(hull.vertices - hull.center_mass)
    return PreparedObject(name="weeble", source="test:weeble", mesh_vertices=v, mesh_faces=hull.faces,
                          hulls=[v], scale=1.0, mass=float(hull.mass), com=np.zeros(3),
                          inertia=hull.moment_inertia, hull_hash=hashlib.sha256(v.tobytes()).hexdigest())


WITHOUT_DAMPING = SettleConfig(damping_after=10.0, damping_after_failures=10**6)


def test_rocking_toy_is_lost_without_damping_and_settles_with_it():
    toy = weeble()
    lost = settle(toy, 5, config=WITHOUT_DAMPING)  # still rocking after 10 s
    assert not lost.settled and not lost.damped
    with pytest.raises(SettleError, match="sim_time_limit"):
        lost.require()
    res = settle(toy, 5).require()
    assert res.damped and res.damping_start == pytest.approx(3.0)
    assert res.sim_time < 8.0
    assert res.pose.rotation[2, 2] > 0.95  # rests on its round bottom, nearly upright
    again = settle(toy, 5)
    assert np.array_equal(again.pose.qpos, res.pose.qpos) and again.steps == res.steps
    assert json.dumps(again.to_dict()) == json.dumps(res.to_dict())
    # An equilibrium of the undamped trial physics: left alone for 2 s, it stays put.
    model = build_model(toy, PhysicsConfig())
    data = mujoco.MjData(model)
    data.qpos[:7] = res.pose.qpos
    for _ in range(1000):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(data.qpos[:3] - res.pose.position) < 1e-3
    assert 2 * np.arccos(min(1.0, abs(float(data.qpos[3:7] @ res.pose.quaternion)))) < 0.01


def test_damping_is_only_used_when_needed():
    """An object at rest before the trigger is simulated exactly as without the damping stage."""
    obj = box(0.05, 0.04, 0.03)
    for seed in (3, 7):
        res, plain = settle(obj, seed), settle(obj, seed, config=WITHOUT_DAMPING)
        assert res.settled and not res.damped and res.damping_start is None
        assert np.array_equal(res.pose.qpos, plain.pose.qpos) and res.steps == plain.steps
        assert res.to_dict()["damped"] is False


def test_damping_can_start_at_once_or_after_failed_confirmations():
    size = np.array([0.05, 0.04, 0.03])
    res = settle(box(*size), 3, config=SettleConfig(damping_after=0.0)).require()
    assert res.damping_start == 0.0
    up = int(np.argmax(np.abs(res.pose.rotation[2])))
    assert abs(res.pose.rotation[2, up]) > 0.999  # flat on a face
    assert res.pose.position[2] == pytest.approx(size[up] / 2, abs=5e-4)
    # The toy seems at rest at 4 s, held by rolling friction; the confirmation fails; damping starts.
    res = settle(weeble(), 7, config=SettleConfig(damping_after=10.0, damping_after_failures=1)).require()
    assert res.failed_confirmations == 1
    assert 0.0 < res.damping_start < res.sim_time - SettleConfig().confirm_time


# --- kinematic rejection ---------------------------------------------------------------------------
def test_concave_object_is_checked_hull_by_hull():
    obj = l_shape()  # legs 12 cm along x and 8 cm along y, 4 cm wide, 3 cm thick
    pose = ObjectPose([0.0, 0.0, 0.015], [1.0, 0.0, 0.0, 0.0])
    corner = pose.position + obj.hulls[0].min(axis=0)  # the L's outer corner, on the plane
    sim = GraspSimulator(obj, 0.02)
    across_leg = GraspPose(corner + [0.09, 0.02, 0.03], DOWN, [0, 1, 0], 0.04, 0.02)
    in_the_notch = GraspPose(corner + [0.09, 0.06, 0.03], DOWN, [1, 0, 0], 0.02, 0.02)
    assert sim.reject(pose, across_leg) is None
    assert sim.reject(pose, in_the_notch) is Outcome.REJECTED_EMPTY  # inside the hull of the union


def test_grasp_far_from_the_object_is_empty(cube: SceneState, cube_sim: GraspSimulator):
    res = cube_sim.run(cube.pose, top_down(cube.pose, 0.05, offset=(0.3, 0.0)))
    assert res.reason is Outcome.REJECTED_EMPTY and not res.success and res.steps == 0


def test_finger_inside_the_object_is_rejected_by_trial_definition_1(cube: SceneState):
    v1 = TrialConfig(approach_axis="surface_normal", grasp_height="centre_pixel", guarded_approach=False)
    res = GraspSimulator(cube.obj, 0.02, trial=v1).run(cube.pose, top_down(cube.pose, 0.05, opening=0.02))
    assert res.reason is Outcome.REJECTED_COLLISION and res.steps == 0


def test_fingers_landing_on_the_object_stop_there_and_hold_nothing(cube: SceneState,
                                                                    cube_sim: GraspSimulator):
    res = cube_sim.run(cube.pose, top_down(cube.pose, 0.05, opening=0.02))
    assert res.reason is Outcome.REJECTED_EMPTY and res.steps == 0


def test_gripper_in_the_plane_is_rejected(cube: SceneState, cube_sim: GraspSimulator):
    under = GraspPose(cube.pose.position - [0, 0, 0.025], [0, 0, 1], [1, 0, 0], 0.05, 0.02)
    assert cube_sim.reject(cube.pose, under) is Outcome.REJECTED_COLLISION


def test_grasp_depth_stops_above_the_plane():
    plate = box(0.06, 0.06, 0.01)
    sim = GraspSimulator(plate, 0.02)
    plan = sim.plan(top_down(flat((0.06, 0.06, 0.01)), 0.01, opening=0.06))
    assert plan.depth == pytest.approx(0.01 - TrialConfig().plane_clearance)
    assert (
        sim.reject(flat((0.06, 0.06, 0.01)), top_down(flat((0.06, 0.06, 0.01)), 0.01, opening=0.06)) is None
    )


# --- trials ----------------------------------------------------------------------------------------
def test_top_down_grasp_across_a_cube_succeeds_without_penetration(
    cube: SceneState, cube_sim: GraspSimulator
):
    fingers = set(cube_sim.layout.gripper_geoms[:2])
    hold = (cube_sim.script.schedule.bounds[3], cube_sim.script.schedule.bounds[4])
    depths: list[float] = []

    def record(step: int, data: mujoco.MjData) -> None:
        if hold[0] <= step < hold[1]:
            depths.extend(-c.dist for c in data.contact[: data.ncon] if {c.geom1, c.geom2} & fingers)

    res = cube_sim.run(cube.pose, top_down(cube.pose, 0.05), callback=record)
    assert res.success and res.reason is Outcome.SUCCESS
    assert res.lift == pytest.approx(TrialConfig().lift_height, abs=0.01)
    assert cube_sim.script.schedule.hold_end < res.steps < cube_sim.script.schedule.total
    assert depths, "fingers touched the cube during the hold"
    assert max(depths) < 1e-3  # finger penetration at grip force


def test_box_wider_than_the_gripper_cannot_be_grasped_across_its_wide_side():
    size = (0.12, 0.06, 0.04)
    scene = SceneState(box(*size), flat(size))
    wide = top_down(scene.pose, size[2], closing=(1, 0, 0), opening=0.12)
    narrow = top_down(scene.pose, size[2], closing=(0, 1, 0), opening=0.06)
    res_wide, res_narrow = run_trials(scene, [wide, narrow])
    assert not res_wide.success and res_wide.reason.rejected
    assert res_narrow.success


def _mixed_poses(pose: ObjectPose) -> list[GraspPose]:
    """Rejected, empty, failing and successful grasps on the 5 cm cube, with two jaw sizes."""
    return [
        top_down(pose, 0.05),
        top_down(pose, 0.05, opening=0.02),
        top_down(pose, 0.05, offset=(0.3, 0.0)),
        top_down(pose, 0.05, closing=(np.cos(0.6), np.sin(0.6), 0.0), opening=0.08, offset=(0.02, 0.02)),
        top_down(pose, 0.05, closing=(0.0, 1.0, 0.0), opening=0.06, jaw=0.04),
        top_down(pose, 0.05, opening=0.07, offset=(0.022, 0.0)),
        top_down(pose, 0.05, closing=(np.cos(0.6), np.sin(0.6), 0.0), opening=0.08, offset=(0.0, 0.02)),
        GraspPose(pose.position - [0, 0, 0.025], [0, 0, 1], [1, 0, 0], 0.05, 0.02),  # starts in the plane
    ]


def test_batched_trials_equal_one_by_one(cube: SceneState):
    poses = _mixed_poses(cube.pose)
    loop = run_trials(cube, poses, batched=False)
    batch = run_trials(cube, poses, batched=True)
    threads = run_trials(cube, poses, batched=True, nthread=2)
    assert all(a.same_as(b) for a, b in zip(loop, batch, strict=True))
    assert all(a.same_as(b) for a, b in zip(loop, threads, strict=True))
    reasons = {r.reason for r in loop}
    assert reasons >= {
        Outcome.SUCCESS,
        Outcome.REJECTED_COLLISION,
        Outcome.REJECTED_EMPTY,
        Outcome.NOT_LIFTED,
    }
    stopped = next(r for r in loop if r.reason is Outcome.NOT_LIFTED)
    lift_end = Schedule.of(TrialConfig(), PhysicsConfig().timestep).bounds[2]
    assert 0 < stopped.steps < lift_end  # stopped early, during the lift


def test_same_inputs_give_identical_results_and_states(cube: SceneState):
    grasp = top_down(cube.pose, 0.05, closing=(np.cos(0.3), np.sin(0.3), 0.0), opening=0.06)
    first = GraspSimulator(cube.obj, 0.02).run(cube.pose, grasp)
    again = GraspSimulator(cube.obj, 0.02).run(cube.pose, grasp)
    assert first.final_state is not None
    assert first.same_as(again)


_PROCESS_SCRIPT = """
import hashlib, numpy as np
from jacquard.grasp import GraspPose
from jacquard.objects.types import PreparedObject
from jacquard.sim.settle import settle
from tests.sim_shapes import box
from jacquard.sim.trial import GraspSimulator
obj = box(0.05, 0.04, 0.03)
pose = settle(obj, 11).require().pose
top = pose.position + [0, 0, 0.015]
res = GraspSimulator(obj, 0.02).run(pose, GraspPose(top, [0, 0, -1], pose.rotation[:, 0], 0.05, 0.02))
h = hashlib.sha256(pose.qpos.tobytes())
h.update(res.final_state.tobytes())
print(res.reason.value, h.hexdigest())
"""


def test_results_are_bit_identical_across_processes():
    runs = [
        subprocess.run(
            [sys.executable, "-c", _PROCESS_SCRIPT], capture_output=True, text=True, check=True
        ).stdout
        for _ in range(2)
    ]
    here = io.StringIO()
    with contextlib.redirect_stdout(here):
        exec(_PROCESS_SCRIPT, {})
    assert runs[0] == runs[1] == here.getvalue()  # and the same as in this process
    assert runs[0].split()[0] == Outcome.SUCCESS.value
