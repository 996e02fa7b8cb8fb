"""Active-stereo depth: ray-cast IR pair, SGM, registration into the RGB view (small images only).

Accuracy is checked with the camera 0.6 m above the table and IR focal length 0.6 × the RGB one: at
256 px and Jacquard's 1.5 m, SGBM's 1/16-pixel disparity step alone is ~4 mm, so "within a few mm"
needs the table nearer; the wider IR view keeps the whole RGB view inside both IR views at that
range. The edge-band test uses the default rig at Jacquard's distance, where the claim is made.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from jacquard.camera import Camera, jacquard_camera
from jacquard.config.render import SGMConfig, StereoConfig
from jacquard.config.sim import GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.objects.types import PreparedObject
from jacquard.raycast import MeshRaycaster, pose_matrix
from jacquard.render.ir_raycast import first_hits, projector_pattern, render_ir_pair
from jacquard.render.rig import dot_pattern, ir_cameras, projector_pose
from jacquard.render.stereo import (
    disparity_range,
    fill_holes,
    register_depth,
    render_stereo_depth,
    scene_depth_range,
    stereo_depth,
    stereo_seed,
    textureless,
)
from jacquard.scene import SceneRecord
from jacquard.sim.settle import ObjectPose

RES = 256
NEAR = StereoConfig(ir_focal_scale=0.6)  # see the module docstring
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _box_scene(dims: tuple[float, float, float], xy: tuple[float, float] = (0.0, 0.0)):
    box = trimesh.creation.box(dims)
    pose = (np.array([xy[0], xy[1], dims[2] / 2]), IDENTITY)
    return box, MeshRaycaster(box.vertices, box.faces), pose


def _stereo(camera, config, raycaster=None, pose=None, vertices=None, seed=0):
    left, right = render_ir_pair(camera, config, raycaster, pose, seed=seed)
    world = None if vertices is None else vertices @ pose_matrix(pose)[:3, :3].T + pose[0]
    return stereo_depth(left, right, camera, config, scene_depth_range(camera, config, world))


@pytest.fixture(scope="module")
def near_camera():
    return jacquard_camera(RES, distance=0.6)


@pytest.fixture(scope="module")
def plane_result(near_camera):
    return _stereo(near_camera, NEAR), near_camera.plane_depth()


@pytest.fixture(scope="module")
def box_result(near_camera):
    box, rc, pose = _box_scene((0.12, 0.08, 0.06))
    depth, mask = rc.render(near_camera, pose)
    return _stereo(near_camera, NEAR, rc, pose, box.vertices), depth, mask


# --- IR images -------------------------------------------------------------------------------------


def test_pattern_is_the_sensors_own_and_cached():
    small = StereoConfig(pattern_resolution=128, dots=500)
    assert np.array_equal(dot_pattern(small, 1), dot_pattern(small, 2))  # fixed pattern seed
    drawn = small.model_copy(update={"fixed_pattern_seed": None})
    assert not np.array_equal(dot_pattern(drawn, 1), dot_pattern(drawn, 2))
    assert projector_pattern(small) is projector_pattern(small)


def test_ir_pair_shape_range_and_projector_shadow(near_camera):
    config = NEAR.model_copy(update={"noise_sigma": 0.0})
    _box, rc, pose = _box_scene((0.05, 0.05, 0.2))
    left, right = render_ir_pair(near_camera, config, rc, pose, seed=0)
    left_cam, _ = ir_cameras(near_camera, config)
    assert left.shape == right.shape == (left_cam.height, left_cam.width)
    assert left.dtype == np.float32 and left.min() >= 0.0 and left.max() <= 1.0
    # Plane points the box hides from the projector get the ambient term only.
    depth, mask = rc.render(left_cam, pose)
    pts = left_cam.unproject(left_cam.pixel_grid(), depth.astype(float)).reshape(-1, 3) + [0, 0, 1e-4]
    light, _ = projector_pose(near_camera, config)
    t, _ = first_hits(rc, pts, light - pts, pose_matrix(pose))
    shadow = (t < 1).reshape(depth.shape) & ~mask
    assert shadow.sum() > 50
    ambient_only = np.isclose(left[shadow], config.ambient * config.plane_albedo, rtol=1e-4)
    assert ambient_only.mean() > 0.97  # all but shadow-boundary pixels
    assert left[~shadow & ~mask].mean() > 3 * config.ambient * config.plane_albedo


def test_ray_supersampling_option(near_camera):
    config = NEAR.model_copy(update={"ray_supersampling": 2})
    left, _right = render_ir_pair(near_camera, config, seed=0)
    one, _ = render_ir_pair(near_camera, NEAR, seed=0)
    assert left.shape == one.shape and left.min() >= 0.0 and left.max() <= 1.0
    assert abs(float(left.mean()) - float(one.mean())) < 0.01  # same exposure, finer sampling


# --- depth -----------------------------------------------------------------------------------------


def test_plane_depth_within_a_few_mm(plane_result):
    stereo, truth = plane_result
    valid = stereo != -1.0
    assert valid.mean() > 0.98
    assert (valid & (np.abs(stereo - truth) < 0.005)).mean() > 0.9


def test_box_on_plane_depth_within_a_few_mm(box_result):
    stereo, truth, mask = box_result
    good = (stereo != -1.0) & (np.abs(stereo - truth) < 0.005)
    assert good[mask].mean() > 0.8
    assert good[~mask].mean() > 0.85


def test_invalid_pixels_are_exactly_minus_one(box_result):
    stereo, _, _ = box_result
    assert stereo.dtype == np.float32
    invalid = stereo == -1.0
    assert invalid.any()
    assert np.all(np.isfinite(stereo)) and np.all(stereo[~invalid] > 0)


@pytest.mark.parametrize("with_box", [False, True])
def test_no_invalid_band_at_image_edges(with_box):
    """The default rig at Jacquard's distance: the IR views cover the RGB view with room to spare
    (texture filter on: at 256 px the table's dots stand well above its noise-level threshold)."""
    camera = jacquard_camera(RES)
    config = StereoConfig()
    if with_box:
        box, rc, pose = _box_scene((0.3, 0.2, 0.1), xy=(-0.2, 0.0))  # near the left edge
        stereo = _stereo(camera, config, rc, pose, box.vertices)
    else:
        stereo = _stereo(camera, config)
    invalid = stereo == -1.0
    for edge in (invalid[:, :2], invalid[:, -2:], invalid[:2, :], invalid[-2:, :]):
        assert edge.mean() < 0.05


@pytest.mark.parametrize("resolution", [512, 1024])
def test_texture_filter_rejects_shadows_not_dim_dots(resolution):
    """The filter's threshold sits just above the sensor noise: a shadow (ambient light and noise
    only) is textureless at every resolution; the table lit at 40% of the projector's power (dots
    seen at ~66° incidence) is not, nor at full power; the same holds for full power at 256 px."""
    camera = jacquard_camera(resolution)
    sgm = SGMConfig()

    def textureless_fraction(camera, power_w):
        left, _right = render_ir_pair(camera, StereoConfig(projector_power_w=power_w), seed=0)
        return textureless(left, sgm).mean()

    assert textureless_fraction(camera, 1e-6) > 0.999
    assert textureless_fraction(camera, 0.4 * StereoConfig().projector_power_w) < 0.05
    assert textureless_fraction(camera, StereoConfig().projector_power_w) < 0.01
    small = jacquard_camera(256)
    assert textureless_fraction(small, 1e-6) > 0.999
    assert textureless_fraction(small, StereoConfig().projector_power_w) < 0.01
    assert not textureless(np.zeros((8, 8)), SGMConfig(texture_threshold=0.0)).any()  # 0: filter off


def test_registration_puts_the_box_where_the_rgb_camera_sees_it(box_result, near_camera):
    stereo, _truth, mask = box_result
    plane = near_camera.plane_depth()
    seen_raised = (stereo != -1.0) & (stereo < plane - 0.03)  # half the box height above the plane
    iou = (seen_raised & mask).sum() / (seen_raised | mask).sum()
    assert iou > 0.9
    # Unregistered, the left IR view's box would sit elsewhere (its view is wider and offset).
    left_cam, _ = ir_cameras(near_camera, NEAR)
    _box, rc, pose = _box_scene((0.12, 0.08, 0.06))
    _, ir_mask = rc.render(left_cam, pose)
    assert (ir_mask & mask).sum() / (ir_mask | mask).sum() < 0.7


def test_register_depth_identity_and_shift(near_camera):
    depth = near_camera.plane_depth().astype(np.float32)
    same = register_depth(depth, near_camera, near_camera)
    np.testing.assert_allclose(same, depth, rtol=1e-5)
    # A fronto-parallel wall at 0.5 m seen from 2 cm to the left moves f·b/z pixels left.
    wall = np.full_like(depth, 0.5)
    wall[:, : RES // 2] = np.nan
    shifted_cam = Camera(near_camera.intrinsics, near_camera.rotation,
                         near_camera.position - 0.02 * near_camera.rotation[:, 0])
    moved = register_depth(wall, near_camera, shifted_cam)
    shift = near_camera.intrinsics.fx * 0.02 / 0.5
    first_valid = np.argmax(np.isfinite(moved[RES // 2]))
    assert abs(first_valid - (RES // 2 + shift)) <= 1


def test_fill_holes_fills_cracks_not_steps():
    ramp = np.tile(np.linspace(1.0, 1.1, 20, dtype=np.float32), (5, 1))
    cracked = ramp.copy()
    cracked[2, 5] = np.nan  # 1 px
    cracked[2, 9:11] = np.nan  # 2 px
    cracked[2, 14:17] = np.nan  # 3 px: too wide
    cracked[[0, 1, 3, 4], 14:17] = np.nan
    out = fill_holes(cracked, 2, 0.01)
    np.testing.assert_allclose(out[2, [5, 9, 10]], ramp[2, [5, 9, 10]], rtol=1e-5)
    assert np.isnan(out[2, 14:17]).all()
    step = np.ones((3, 10), np.float32)
    step[:, 5:] = 1.2
    step[:, 4:6] = np.nan  # a 2 px gap at an occlusion edge stays invalid
    assert np.isnan(fill_holes(step, 2, 0.01)[:, 4:6]).all()


def test_disparity_range_covers_the_depths():
    lo, n = disparity_range(150.0, (0.6, 1.6), margin_px=2)
    assert n % 16 == 0 and lo <= 150.0 / 1.6 - 2 and lo + n >= 150.0 / 0.6 + 2
    with pytest.raises(ValueError, match="depth range must satisfy"):
        disparity_range(150.0, (1.6, 0.6))


def test_same_seed_same_output_other_seed_differs(near_camera):
    box, rc, pose = _box_scene((0.12, 0.08, 0.06))
    a = _stereo(near_camera, NEAR, rc, pose, box.vertices, seed=3)
    b = _stereo(near_camera, NEAR, rc, pose, box.vertices, seed=3)
    c = _stereo(near_camera, NEAR, rc, pose, box.vertices, seed=4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_opencv_thread_count_does_not_change_the_depth(near_camera, box_result):
    """Workers cap OpenCV at their share of the cores; the stereo depth must not depend on it."""
    box, rc, pose = _box_scene((0.12, 0.08, 0.06))
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        one = _stereo(near_camera, NEAR, rc, pose, box.vertices)
    finally:
        cv2.setNumThreads(threads)
    assert np.array_equal(one, box_result[0])


def test_occluded_region_is_invalid_rather_than_wrong(near_camera):
    """Table behind a tall box that one IR camera or the projector cannot see: mostly invalid."""
    box, rc, pose = _box_scene((0.05, 0.05, 0.2))
    depth, mask = rc.render(near_camera, pose)
    stereo = _stereo(near_camera, NEAR, rc, pose, box.vertices)
    pts = near_camera.unproject(near_camera.pixel_grid(), depth.astype(float)).reshape(-1, 3) + [0, 0, 1e-4]
    hidden = np.zeros(len(pts), bool)
    light, _ = projector_pose(near_camera, NEAR)
    for viewer in [c.position for c in ir_cameras(near_camera, NEAR)] + [light]:
        t, _ = first_hits(rc, pts, viewer - pts, pose_matrix(pose))
        hidden |= t < 1
    occluded = hidden.reshape(depth.shape) & ~mask
    assert occluded.sum() > 500
    invalid = stereo == -1.0
    wrong = ~invalid & (np.abs(stereo - depth) > 0.01)
    assert invalid[occluded].mean() > 0.6
    assert wrong[occluded].mean() < 0.15
    assert invalid[~occluded].mean() < 0.05


# --- the scene-level entry point -----------------------------------------------------------------


def _record_and_object(camera):
    box = trimesh.creation.box((0.12, 0.08, 0.06))
    obj = PreparedObject("box", "test", np.asarray(box.vertices), np.asarray(box.faces), [], 1.0, 0.1,
                         np.zeros(3), np.eye(3), "")
    record = SceneRecord("0_box", [{}], [ObjectPose(np.array([0.0, 0.0, 0.03]), IDENTITY)], camera,
                         PhysicsConfig(), GripperConfig(), TrialConfig(), SettleConfig(), seeds={"global": 0})
    return record, obj


def test_render_stereo_depth_raycast_and_custom_renderer(near_camera):
    record, obj = _record_and_object(near_camera)
    timings: dict[str, float] = {}
    depth = render_stereo_depth(record, obj, NEAR, timings=timings)
    assert set(timings) == {"ir", "sgm", "register"}
    assert np.array_equal(depth, render_stereo_depth(record, obj, NEAR))
    pose = (record.pose.position, record.pose.quaternion)
    pair = render_ir_pair(near_camera, NEAR, MeshRaycaster(obj.mesh_vertices, obj.mesh_faces), pose,
                          seed=stereo_seed(record))
    calls = []

    def renderer(rec, o, cfg):
        calls.append(rec.name)
        return pair

    assert np.array_equal(render_stereo_depth(record, obj, NEAR, renderer), depth)
    assert calls == ["0_box"]
    with pytest.raises(ValueError, match="renderer must be 'raycast' or a callable"):
        render_stereo_depth(record, obj, NEAR, "cycles")
