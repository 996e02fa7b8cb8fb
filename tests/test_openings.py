"""Openings: closing-line widths on masks, the law we write by, its simulation, figures on real data."""

from __future__ import annotations

import numpy as np
import pytest

from jacquard.annotate.annotate import grasp_pose
from jacquard.annotate.openings import (
    KIND_GAP,
    KIND_OFF,
    KIND_ON,
    REAL_RATIO_QUANTILES,
    closing_width_px,
    closing_widths,
    draw_ratios,
    opening_figures,
    opening_table,
    written_openings,
)
from jacquard.annotate.sampler import sample_candidates
from jacquard.camera import jacquard_camera
from jacquard.config.annotate import OpeningLaw, SamplerConfig
from jacquard.config.sim import GripperConfig, PhysicsConfig, TrialConfig
from jacquard.formats.jacquard import write_scene
from jacquard.grasp import DepthView, Grasp, trial_pose
from jacquard.sim.settle import ObjectPose
from jacquard.sim.trial import SceneState, run_trials, simulator_for
from tests.sim_shapes import box
from tests.test_sampler import box_scene


# --- closing widths on constructed masks ----------------------------------------------------------
def test_closing_width_of_a_rectangle_along_and_across():
    mask = np.zeros((40, 60), bool)
    mask[5:15, 10:30] = True  # 20 px wide (x), 10 px tall (y)
    assert closing_width_px(mask, Grasp(15, 10, 0, 30, 5)) == pytest.approx(20)
    assert closing_width_px(mask, Grasp(27.3, 8.2, 180, 30, 5)) == pytest.approx(20)  # θ mod 180
    assert closing_width_px(mask, Grasp(15, 10, 90, 30, 5)) == pytest.approx(10)
    cw = closing_widths(mask, np.array([[12.0, 10.0]]), np.array([0.0]))
    assert cw.kind[0] == KIND_ON  # the ends are exact within a sample step
    assert cw.lo[0] == pytest.approx(-2.5, abs=0.25) and cw.hi[0] == pytest.approx(17.5, abs=0.25)


@pytest.mark.parametrize("theta", [17.0, 45.0, -60.0, 123.0])
def test_closing_width_along_a_diagonal(theta):
    v, u = np.mgrid[0:200, 0:200]
    mask = np.hypot(u - 100, v - 100) <= 40  # a disc: every line through the centre is a diameter
    # Nearest-pixel samples: the digital edge is within a pixel diagonal of the true one.
    assert closing_width_px(mask, Grasp(100, 100, theta, 10, 5)) == pytest.approx(81, abs=1.5)
    # A chord 24 px from the centre, perpendicular to the offset: 2·√(40² − 24²) = 64 px.
    t = np.radians(theta)
    off = 24 * np.array([-np.sin(t), np.cos(t)])
    assert closing_width_px(mask, Grasp(100 + off[0], 100 + off[1], theta, 10, 5)) == pytest.approx(64, abs=2)
    # A strip 20 px wide across the closing direction, crossed at θ: 20 px.
    d = np.array([np.cos(t), np.sin(t)])
    strip = np.abs((u - 100) * d[0] + (v - 100) * d[1]) < 10
    assert closing_width_px(strip, Grasp(100, 100, theta, 10, 5)) == pytest.approx(20, abs=1.5)


def test_centre_off_the_mask_in_a_gap_or_outside():
    v, u = np.mgrid[0:120, 0:120]
    r = np.hypot(u - 60, v - 60)
    ring = (r >= 20) & (r <= 40)
    centres = np.array([[60.0, 60.0], [60.0, 60.0], [5.0, 5.0], [-10.0, 60.0], [30.0, 60.0]])
    cw = closing_widths(ring, centres, np.zeros(5), gap_reach=np.array([30.0, 10.0, 30.0, 30.0, 30.0]))
    # In the hole, the ring resumes 20 px away on both sides: the jaws span the outer diameter.
    assert cw.kind[0] == KIND_GAP and cw.width_px[0] == pytest.approx(81, abs=1.0)
    # ... unless the ring resumes beyond the reach.
    assert cw.kind[1] == KIND_OFF and np.isnan(cw.width_px[1])
    # Beside the object, or outside the image: no width.
    assert cw.kind[2] == KIND_OFF and np.isnan(cw.width_px[2])
    assert cw.kind[3] == KIND_OFF and np.isnan(cw.width_px[3])
    # On the ring's left wall, the closing line runs across the wall only.
    assert cw.kind[4] == KIND_ON and cw.width_px[4] == pytest.approx(21, abs=1.0)
    # Default reach of one rectangle: half its opening.
    assert np.isnan(closing_width_px(ring, Grasp(60, 60, 0, 30, 5)))
    assert closing_width_px(ring, Grasp(60, 60, 0, 50, 5)) == pytest.approx(81, abs=1.0)
    assert np.isnan(closing_width_px(np.zeros((10, 10), bool), Grasp(5, 5, 0, 4, 2)))


def test_contact_width_skips_what_is_below_the_fingertips():
    mask = np.zeros((20, 60), bool)
    mask[5:15, 10:50] = True
    height = np.zeros(mask.shape)
    height[mask] = 0.01  # a tray 1 cm high …
    height[5:15, 10:14] = height[5:15, 46:50] = 0.05  # … with 5 cm walls 4 px thick
    c = np.array([[12.0, 10.0]])
    assert closing_widths(mask, c, [0.0]).width_px[0] == pytest.approx(40)
    assert closing_widths(mask, c, [0.0], height=height, min_height=0.03).width_px[0] == pytest.approx(4)


# --- the law ---------------------------------------------------------------------------------------
def test_law_quantiles_are_those_tabulated():
    law = OpeningLaw(ratio_quantiles=REAL_RATIO_QUANTILES, quantum_px=0)
    r = draw_ratios(law, np.random.default_rng(7), 40000)
    probs = np.linspace(0, 1, len(REAL_RATIO_QUANTILES))
    for p in (0.25, 0.5, 0.75):
        assert np.quantile(r, p) == pytest.approx(np.interp(p, probs, REAL_RATIO_QUANTILES), abs=0.01)
    # One uniform per ratio, in order: a seed's first draws do not depend on how many are drawn.
    assert draw_ratios(law, np.random.default_rng(7), 5).tolist() == r[:5].tolist()
    assert draw_ratios(law, np.random.default_rng(8), 5).tolist() != r[:5].tolist()
    # The default: 1.5 × the width, in 1.5-px steps at 1024 px, never capped.
    d = OpeningLaw()
    w = np.array([10.0, 10.3, 100.0, 300.0])
    ratios = draw_ratios(d, np.random.default_rng(0), 4)
    assert written_openings(d, w, ratios, 1024).tolist() == [15.0, 15.0, 150.0, 450.0]
    assert written_openings(d, np.array([10.3]), np.array([1.5]), 512).tolist() == [15.75]  # 0.75-px steps
    with pytest.raises(ValueError, match="ratio_quantiles: at least two positive"):
        OpeningLaw(ratio_quantiles=(1.5, 1.2))


def test_candidates_write_openings_by_the_law_and_wider_than_the_gripper():
    cam, depth, mask = box_scene(512, half=(0.04, 0.08))  # 8 cm across: 12 cm openings
    cfg = SamplerConfig(candidates=300)
    cands = sample_candidates(cam, depth, mask, cfg, np.random.default_rng(1))
    ratio = np.array([g.opening / closing_width_px(mask, g) for g in cands])
    assert np.mean(np.isfinite(ratio)) > 0.85  # some centres are jittered off the box
    assert np.nanmedian(ratio) == pytest.approx(1.5, abs=0.01)
    assert np.mean(np.abs(ratio - 1.5) < 0.05) > 0.8
    px_10cm = 0.10 * cam.intrinsics.fx / np.median(depth[mask])
    assert np.mean([g.opening > px_10cm for g in cands[:270]]) > 0.5
    assert all(round(g.opening / 0.75, 6) == round(g.opening / 0.75) for g in cands)  # 1.5 px at 1024
    # The former rule is still there, capped at the gripper.
    old = sample_candidates(cam, depth, mask, cfg.model_copy(update={"opening_law": "pair"}),
                            np.random.default_rng(1))
    assert max(g.opening for g in old) <= 0.10 * cam.intrinsics.fx / depth.min() + 1e-6


def test_contact_width_writes_a_cups_wall_not_the_cup():
    cam = jacquard_camera(256)
    v, u = np.mgrid[0:256, 0:256]
    r = np.hypot(u - 128, v - 128)
    mask = r <= 30
    wall = mask & (r >= 24)  # 7 px thick (≈ 4 cm at 256 px), 5 cm high; the cup's floor 1 cm high
    depth = (cam.plane_depth() - np.where(wall, 0.05, np.where(mask, 0.01, 0.0))).astype(np.float32)
    cfg = SamplerConfig(candidates=200, uniform_fraction=0.0)
    on_wall = [g for g in sample_candidates(cam, depth, mask, cfg.model_copy(
        update={"opening": OpeningLaw(width="contact")}), np.random.default_rng(0))
        if wall[round(g.y), round(g.x)]]
    assert len(on_wall) > 50
    assert np.median([g.opening for g in on_wall]) == pytest.approx(1.5 * 7, abs=2.0)
    across = sample_candidates(cam, depth, mask, cfg.model_copy(
        update={"opening": OpeningLaw(width="mask")}), np.random.default_rng(0))  # the mask run
    assert np.median([g.opening for g in across]) > 3 * 1.5 * 7
    # By default the 19 cm cup's mask run, wider than the gripper opens, gives way to the wall.
    default = [g for g in sample_candidates(cam, depth, mask, cfg, np.random.default_rng(0))
               if wall[round(g.y), round(g.x)]]
    assert np.median([g.opening for g in default]) == pytest.approx(1.5 * 7, abs=2.0)


def test_in_clutter_an_opening_is_that_of_the_object_under_the_centre_not_of_its_neighbour_too():
    cam = jacquard_camera(256)
    instances = np.zeros((256, 256), np.uint16)
    instances[100:160, 100:120] = 1  # 20 px wide
    instances[100:160, 120:150] = 2  # 30 px wide, touching it at the same height: no edge between
    mask = instances > 0
    depth = (cam.plane_depth() - np.where(mask, 0.03, 0.0)).astype(np.float32)
    cfg = SamplerConfig(candidates=1500, uniform_fraction=1.0, opening=OpeningLaw(width="mask"))

    def openings(on: int, **kw) -> float:
        """Median opening of candidates centred well inside object ``on``, closing along x."""
        cands = sample_candidates(cam, depth, mask, cfg.model_copy(update=kw.pop("update", {})),
                                  np.random.default_rng(0), **kw)
        inside = [g for g in cands if abs(g.theta) < 10 and 105 < g.y < 155
                  and all(instances[round(g.y), round(g.x) + dx] == on for dx in (-3, 0, 3))]
        assert len(inside) > 10
        return float(np.median([g.opening for g in inside]))

    assert openings(1, instances=instances) == pytest.approx(1.5 * 20, abs=2.0)
    assert openings(2, instances=instances) == pytest.approx(1.5 * 30, abs=2.0)
    # The union (no instances, or clutter datasets made before): the pair's 50 px either way.
    union = cfg.opening.model_copy(update={"clutter_width": "union"})
    for on in (1, 2):
        assert openings(on) == pytest.approx(1.5 * 50, abs=2.0)
        assert openings(on, instances=instances, update={"opening": union}) == pytest.approx(75, abs=2.0)


def test_opening_figures_of_clutter_measure_each_position_on_the_object_under_it(tmp_path):
    instances = np.zeros((128, 128), np.uint16)
    instances[40:90, 40:60] = 1  # 20 px wide, touching object 2 (30 px wide) along x
    instances[40:90, 60:90] = 2
    grasps = [Grasp(50, 60, 0, 30, 5), Grasp(75, 70, 0, 45, 5), Grasp(50, 80, 90, 75, 5)]
    for folder, ids in (("clutter", instances), ("union", None)):
        write_scene(tmp_path, folder, 0, mask=instances > 0, grasps=grasps, instances=ids)
        table = opening_table(tmp_path, scenes=[f"0_{folder}"])
        # Per object: its own width along x (20, 30 px) and along y (50); the union, both along x.
        expected = [20, 30, 50] if ids is not None else [50, 50, 50]
        assert sorted(table.width_px) == pytest.approx(expected, abs=0.5), folder


# --- simulation of openings wider than the gripper ------------------------------------------------
def test_opening_above_the_gripper_is_simulated_at_its_maximum_in_annotation_and_sgt():
    size = (0.05, 0.05, 0.05)
    scene = SceneState(box(*size), ObjectPose([0.0, 0.0, size[2] / 2], [1.0, 0.0, 0.0, 0.0]))
    cam, depth, _ = box_scene(256, half=(size[0] / 2, size[1] / 2), height=size[2])
    depth = depth.astype(np.float32)
    uv, _ = cam.project(np.array([0.0, 0.0, size[2]]))
    f_over_z = cam.intrinsics.fx / float(depth[round(uv[1]), round(uv[0])])
    gripper = GripperConfig()
    jaw_px = 0.02 * f_over_z
    wide = [Grasp(float(uv[0]), float(uv[1]), 0.0, o * f_over_z, jaw_px) for o in (0.12, 0.30, 1.0)]
    at_max = Grasp(float(uv[0]), float(uv[1]), 0.0, (gripper.max_opening + 0.005) * f_over_z, jaw_px)
    # Annotation: annotate.grasp_pose, then pass-1 trials with the 2 cm jaw; SGT: trial_pose, then
    # the trial with the jaw nearest the rectangle's. Both reach the same TrialScript.plan.
    view = DepthView(cam, depth)
    annotation = run_trials(scene, [grasp_pose(view, g, TrialConfig()) for g in [*wide, at_max]], jaw=0.02)
    sgt = run_trials(scene, [trial_pose(view, g, TrialConfig()) for g in [*wide, at_max]])
    sim = simulator_for(scene.obj, 0.02, PhysicsConfig(), gripper, TrialConfig())
    for g in wide:
        pose = g.to_3d(cam, depth)
        assert pose.opening > gripper.max_opening  # the pose keeps what is written …
        assert sim.plan(pose).half_opening == gripper.max_opening / 2  # … the gripper opens to its max
    # Annotation and SGT run the same trial, bit for bit; every opening from the gripper's maximum
    # up gives the same outcome (the closing axes differ in the last bits of their rounding).
    assert all(a.same_as(b) for a, b in zip(annotation, sgt, strict=True))
    assert all(r.success and r.steps == annotation[-1].steps for r in annotation)
    assert np.ptp([r.lift for r in annotation]) < 1e-6


# --- figures ---------------------------------------------------------------------------------------
def test_opening_figures_on_a_tiny_dataset(tiny_dataset):
    fig = opening_figures(tiny_dataset)
    assert fig["positions"] == 3 * 2  # two positions per scene
    assert {"ratio_q25", "ratio_median", "ratio_q75", "share_above_10cm"} <= fig.keys()
    assert 0.0 <= fig["share_above_10cm"] <= 1.0


def test_opening_figures_on_the_real_samples(samples_root):
    fig = opening_figures(samples_root)
    assert fig["positions"] == 1293
    assert fig["share_centre_off"] == 0.0 and fig["share_centre_in_gap"] == pytest.approx(0.118, abs=0.002)
    assert fig["ratio_q25"] == pytest.approx(1.404, abs=0.005)
    assert fig["ratio_median"] == pytest.approx(1.503, abs=0.005)
    assert fig["ratio_q75"] == pytest.approx(1.565, abs=0.005)
    assert fig["share_above_10cm"] == pytest.approx(0.286, abs=0.002)
