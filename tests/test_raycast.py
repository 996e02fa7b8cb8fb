"""Ray-cast depth and mask against analytic boxes and spheres on the table plane."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from jacquard.camera import JACQUARD_DISTANCE_M, JACQUARD_PITCH_DEG, jacquard_camera
from jacquard.raycast import MeshRaycaster, pose_matrix, quaternion_matrix, raycast_depth_mask

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _world_rays(camera):
    d = camera.rays(camera.pixel_grid()) @ camera.rotation.T  # z_cam = 1, so t is planar depth
    return camera.position, d


def _analytic_box(camera, lo, hi):
    """Slab test: planar depth of an axis-aligned box per pixel (inf where missed)."""
    o, d = _world_rays(camera)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
    near = np.minimum(t1, t2).max(axis=-1)
    far = np.maximum(t1, t2).min(axis=-1)
    return np.where((near <= far) & (near > 0), near, np.inf)


def _analytic_sphere(camera, centre, radius):
    o, d = _world_rays(camera)
    oc = o - np.asarray(centre)
    a = np.einsum("...i,...i", d, d)
    b = 2 * np.einsum("...i,i", d, oc)
    c = oc @ oc - radius**2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    return np.where(disc >= 0, t, np.inf)


def test_box_on_the_plane_matches_analytic_depth() -> None:
    camera = jacquard_camera(257)  # odd size: the centre pixel sits on the optical axis
    assert camera.intrinsics.cx == pytest.approx(128.0)
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    depth, mask = raycast_depth_mask(camera, box.vertices, box.faces, (np.array([0, 0, 0.05]), IDENTITY))
    assert depth.dtype == np.float32 and depth.shape == (257, 257) and mask.dtype == bool

    # The optical axis meets the plane at the origin: the top face (z = 0.1) is hit at D - 0.1 / cos(pitch).
    expected_centre = JACQUARD_DISTANCE_M - 0.1 / math.cos(math.radians(JACQUARD_PITCH_DEG))
    assert depth[128, 128] == pytest.approx(expected_centre, abs=1e-6)
    assert mask[128, 128]

    expected = _analytic_box(camera, (-0.05, -0.05, 0.0), (0.05, 0.05, 0.1))
    expected_mask = np.isfinite(expected)
    disagree = mask != expected_mask
    assert disagree.sum() <= 0.02 * expected_mask.sum()  # grazing rays at silhouette edges only
    both = mask & expected_mask
    assert np.abs(depth[both] - expected[both]).max() < 1e-5
    plane = camera.plane_depth()
    assert np.abs(depth[~mask] - plane[~mask]).max() < 1e-4


def test_mask_area_is_the_projected_footprint() -> None:
    camera = jacquard_camera(512)
    side = 0.1
    box = trimesh.creation.box((side, side, 0.002))  # a thin tile: area ≈ its top face's image
    _, mask = raycast_depth_mask(camera, box.vertices, box.faces, (np.array([0, 0, 0.001]), IDENTITY))
    f = camera.intrinsics.fx
    z = JACQUARD_DISTANCE_M
    # A small planar patch of area A tilted by the pitch images to about A cos(pitch) f² / z² pixels.
    expected = side**2 * math.cos(math.radians(JACQUARD_PITCH_DEG)) * (f / z) ** 2
    assert mask.sum() == pytest.approx(expected, rel=0.05)


def test_sphere() -> None:
    camera = jacquard_camera(200)
    radius, centre = 0.06, np.array([0.03, -0.02, 0.06])
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    depth, mask = raycast_depth_mask(camera, sphere.vertices, sphere.faces, (centre, IDENTITY))
    expected = _analytic_sphere(camera, centre, radius)
    expected_mask = np.isfinite(expected)
    iou = (mask & expected_mask).sum() / (mask | expected_mask).sum()
    assert iou > 0.98
    # The inscribed polyhedron lies up to ~15 µm inside the sphere, more along grazing rays.
    o, d = _world_rays(camera)
    normal = (o + np.where(expected_mask, expected, 0.0)[..., None] * d - centre) / radius
    facing = -np.einsum("...i,...i", normal, d) / np.linalg.norm(d, axis=-1)
    both = mask & expected_mask
    diff = depth - expected
    assert diff[both].min() > -1e-6
    assert diff[both & (facing > 0.5)].max() < 5e-5
    # A sphere resting on the plane: depth everywhere no farther than the plane.
    assert np.all(depth <= camera.plane_depth() + 1e-6)


def test_pose_forms_agree_and_rotation_is_applied() -> None:
    camera = jacquard_camera(96)
    bar = trimesh.creation.box((0.3, 0.05, 0.05))
    quat = Rotation.from_euler("z", 90, degrees=True).as_quat()  # x, y, z, w
    wxyz = np.roll(quat, 1)
    position = np.array([0.0, 0.0, 0.025])
    caster = MeshRaycaster(bar.vertices, bar.faces)
    d1, m1 = caster.render(camera, (position, 3.0 * wxyz))  # an unnormalised quaternion is fine
    d2, m2 = caster.render(camera, pose_matrix((position, wxyz)))
    assert np.array_equal(m1, m2) and np.allclose(d1, d2)
    turned = trimesh.creation.box((0.05, 0.3, 0.05))
    d3, m3 = raycast_depth_mask(camera, turned.vertices, turned.faces, (position, IDENTITY))
    assert (m1 != m3).sum() <= 2
    assert np.allclose(d1[m1 & m3], d3[m1 & m3], atol=1e-6)


def test_quaternion_matrix_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    for q in rng.normal(size=(5, 4)):
        expected = Rotation.from_quat(np.roll(q, -1)).as_matrix()
        assert np.allclose(quaternion_matrix(q), expected)


def test_any_resolution_and_hidden_or_absent_objects() -> None:
    camera = jacquard_camera().with_resolution(64, 48)
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    depth, mask = raycast_depth_mask(camera, box.vertices, box.faces, np.eye(4))
    assert depth.shape == mask.shape == (48, 64)
    assert mask.any()
    # Below the table: hidden by the plane.
    depth, mask = raycast_depth_mask(camera, box.vertices, box.faces, (np.array([0, 0, -1.0]), IDENTITY))
    assert not mask.any()
    assert np.allclose(depth, camera.plane_depth(), atol=1e-4)
    # No table: background is inf.
    depth, mask = raycast_depth_mask(camera, box.vertices, box.faces, np.eye(4), plane_height=None)
    assert np.isinf(depth[~mask]).all() and mask.any()


def test_bad_pose() -> None:
    with pytest.raises(ValueError, match="pose must be a 4×4 matrix"):
        pose_matrix(np.eye(3))
