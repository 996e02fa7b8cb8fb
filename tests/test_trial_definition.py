"""Trial definition 2: a gripper that comes in like one, and a grasp height that a pixel does not move.

Each rule from a constructed scene: a finger landing on a ledge stops the approach; a finger grazing
a wall goes on past it; a gripper that would start inside the object is rejected; a rectangle moved
one pixel off an edge keeps its grasp height. Scene records written before the definition existed
are read, and judged, with definition 1.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from jacquard.camera import jacquard_camera
from jacquard.config.sim import TrialConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.grasp import DOWN, DepthView, Grasp, GraspPose, trial_pose
from jacquard.scene import SceneRecord
from jacquard.sgt.predictions import Prediction
from jacquard.sgt.report import evaluate_sgt
from jacquard.sim import reject
from jacquard.sim.reject import FEW_HULLS, GUARD_PROBE
from jacquard.sim.script import Outcome
from jacquard.sim.trial import GraspSimulator, SceneState, run_trials
from tests.sim_shapes import bench, box, boxes, on_plane

V1 = TrialConfig(approach_axis="surface_normal", grasp_height="centre_pixel", guarded_approach=False)
CUBE = 0.05


def top_down(x: float, opening: float, z: float = CUBE) -> GraspPose:
    return GraspPose([x, 0.0, z], [0, 0, -1], [1, 0, 0], opening, 0.02)


@pytest.fixture(scope="module")
def cube() -> SceneState:
    obj = box(CUBE, CUBE, CUBE)
    return SceneState(obj, on_plane(obj))


def test_defaults_are_definition_2_and_records_without_the_settings_are_definition_1():
    assert TrialConfig().definition == 2 and V1.definition == 1
    older = {k: v for k, v in TrialConfig().to_dict().items() if k not in TrialConfig.ADDED_SINCE_RECORDS}
    assert TrialConfig.from_record(older) == V1
    assert TrialConfig.from_record(TrialConfig().to_dict()) == TrialConfig()


def test_a_finger_landing_on_a_ledge_stops_the_approach(cube: SceneState):
    """Centred 3.5 cm off the 5 cm cube's middle, one finger comes down on its top: the gripper stops
    there, fingertips on the top face (not 2 cm into it), and has nothing between its pads."""
    sim = GraspSimulator(cube.obj, 0.02)
    grasp = top_down(0.035, 0.02)
    plan = sim.plan(grasp)
    outcome, stopped = sim.precheck.admit(cube.pose, plan)
    assert outcome is Outcome.REJECTED_EMPTY
    assert plan.mocap_pos[2] == pytest.approx(CUBE - TrialConfig().grasp_depth)
    assert CUBE <= stopped.mocap_pos[2] <= CUBE + GUARD_PROBE + 1e-6  # the fingertips on the top face
    assert sim.precheck.explain(cube.pose, plan)["stage"] == "grasp pose"
    # Definition 1 places the gripper at the grasp pose, the finger 2 cm inside the cube.
    assert GraspSimulator(cube.obj, 0.02, trial=V1).reject(cube.pose, grasp) is Outcome.REJECTED_COLLISION


def test_a_free_approach_reaches_the_grasp_depth_and_lifts(cube: SceneState):
    """The control: pads 5 mm clear of each face come down to the full grasp depth and lift the cube."""
    grasp = top_down(0.0, CUBE)
    sim = GraspSimulator(cube.obj, 0.02)
    outcome, stopped = sim.precheck.admit(cube.pose, sim.plan(grasp))
    assert outcome is None and stopped.mocap_pos[2] == pytest.approx(CUBE - TrialConfig().grasp_depth)
    (result,) = run_trials(cube, [grasp])
    assert result.success


def test_a_finger_grazing_a_wall_goes_on_past_it(cube: SceneState):
    """Pads 0.3 mm inside the cube's faces (within the collision tolerance) slide down past the top
    edge to the full grasp depth; 2 mm inside, they stop on the top."""
    sim = GraspSimulator(cube.obj, 0.02)
    margin = TrialConfig().collision_tolerance
    grazing = top_down(0.0, CUBE - 0.01 - 2 * 0.0003)  # pre-grasp opening = opening + 1 cm
    outcome, stopped = sim.precheck.admit(cube.pose, sim.plan(grazing))
    assert outcome is None and stopped.mocap_pos[2] == pytest.approx(CUBE - TrialConfig().grasp_depth)
    assert margin > 0.0003
    into = top_down(0.0, CUBE - 0.01 - 2 * 0.002)
    outcome, stopped = sim.precheck.admit(cube.pose, sim.plan(into))
    assert stopped.mocap_pos[2] >= CUBE and outcome is Outcome.REJECTED_EMPTY


def test_a_gripper_that_would_start_inside_the_object_is_rejected():
    """A bench leg pinched from under the seat, approached horizontally: 10 cm back along the
    approach the palm is inside the other leg of a 15 cm bench, but clear of a 20 cm bench's."""
    for length, expected in ((0.15, Outcome.REJECTED_COLLISION), (0.20, None)):
        b = bench(length=length)
        grasp = GraspPose([length / 2 - 0.01, 0.0, 0.04], (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.04, 0.02)
        sim = GraspSimulator(b, 0.02)
        assert sim.reject(on_plane(b), grasp) is expected
        if expected is not None:
            assert sim.precheck.explain(on_plane(b), sim.plan(grasp))["stage"] == "start"


def _box_depth(size: int = 1024):
    """A camera and the depth of a flat 10 cm-high top over the pixels [400, 600)², the table elsewhere."""
    cam = jacquard_camera(size)
    depth = cam.plane_depth()
    top = cam.plane_depth(0.1)
    depth[400:600, 400:600] = top[400:600, 400:600]
    return cam, depth.astype(np.float32)


def test_a_rectangle_moved_a_pixel_off_an_edge_keeps_its_grasp_height():
    cam, depth = _box_depth()
    view = DepthView(cam, depth)
    on = Grasp(599.0, 500.0, 0.0, 60.0, 26.0)  # the centre pixel on the top, the rectangle across the edge
    off = on.translated(1.0, 0.0)  # the centre pixel on the table
    new = [trial_pose(view, g, TrialConfig()) for g in (on, off)]
    old = [trial_pose(view, g, V1) for g in (on, off)]
    assert [p.center[2] for p in new] == pytest.approx([0.1, 0.1], abs=1e-6)
    assert np.linalg.norm(new[1].center - new[0].center) < 0.002  # about the pixel's footprint
    np.testing.assert_allclose(new[0].approach, DOWN)
    assert old[0].center[2] == pytest.approx(0.1, abs=1e-3) and old[1].center[2] == pytest.approx(0, abs=1e-6)
    # Definition 1 is Grasp.to_3d, bit for bit (what records written before ran).
    np.testing.assert_array_equal(old[0].center, on.to_3d(cam, depth).center)


def test_a_rectangle_off_the_image_has_no_pose():
    cam, depth = _box_depth(256)
    with pytest.raises(ValueError):
        trial_pose(DepthView(cam, depth), Grasp(-3.0, 10.0, 0.0, 20.0, 5.0), TrialConfig())


def test_an_old_trial_dataset_is_judged_with_its_own_trial(tmp_path):
    """A dataset labelled with definition 1, its records stripped of the new settings as an older
    version wrote them: SGT rebuilds definition 1 and every written grasp succeeds again."""
    from tests.test_generate_sgt import SMALL, run_cli

    config = tmp_path / "v1.toml"
    config.write_text('[trial]\napproach_axis = "surface_normal"\ngrasp_height = "centre_pixel"\n'
                      "guarded_approach = false\n")
    out = tmp_path / "data"
    r = run_cli("generate", "--no-render", "--objects", "builtin:1", "--out", str(out),
                "--config", str(config), *SMALL)
    assert r.returncode == 0, r.stdout + r.stderr
    for path in out.glob("*/*_scene.json"):
        info = json.loads(path.read_text())
        assert info["trial_definition"] == 1
        for key in TrialConfig.ADDED_SINCE_RECORDS:
            del info["trial"][key]
        del info["trial_definition"]
        path.write_text(json.dumps(info))
    dataset = JacquardDataset(out)
    scene = next(iter(dataset))
    assert SceneRecord.from_dict(scene.scene_info).trial == V1
    preds = [Prediction(s.name, g, i) for s in dataset for i, g in enumerate(s.grasps)]
    assert preds
    report = evaluate_sgt(out, preds)
    assert report.successes == report.trials == len(preds)


def test_the_precheck_leaves_out_far_hulls_without_changing_a_verdict(monkeypatch):
    """A staircase of 30 box hulls (more than ``FEW_HULLS``): top-down grasps over its whole length,
    with every opening from empty to wide, get the same outcome and the same stopping height with
    the bounding-sphere filter as with every pair handed to MuJoCo, while far fewer pairs are."""
    steps = 30
    parts = [((0.01, 0.04, 0.01 + 0.002 * i), (0.01 * i, 0.0, 0.001 * i)) for i in range(steps)]
    stairs = boxes("stairs", parts)
    assert len(stairs.hulls) > FEW_HULLS
    pose = on_plane(stairs)
    grasps = [GraspPose([x, 0.0, 0.03 + 0.001 * i], [0, 0, -1], [1, 0, 0], opening, 0.02)
              for i, x in enumerate(np.linspace(-0.02, 0.31, 23)) for opening in (0.005, 0.02, 0.06)]

    def verdicts() -> list[tuple]:
        sim = GraspSimulator(stairs, 0.02)
        out = []
        for g in grasps:
            outcome, plan = sim.precheck.admit(pose, sim.plan(g))
            out.append((outcome, plan.mocap_pos.tobytes(), plan.depth))
        return out

    calls = {"n": 0}
    real = mujoco.mj_geomDistance

    def counted(*args):
        calls["n"] += 1
        return real(*args)

    monkeypatch.setattr(mujoco, "mj_geomDistance", counted)
    filtered, filtered_calls = verdicts(), calls["n"]
    monkeypatch.setattr(reject, "FEW_HULLS", 10**6)  # every pair to MuJoCo
    calls["n"] = 0
    every_pair = verdicts()
    assert filtered == every_pair
    assert {v[0] for v in filtered} >= {None, Outcome.REJECTED_EMPTY}  # both verdicts are exercised
    assert calls["n"] > 3 * filtered_calls
