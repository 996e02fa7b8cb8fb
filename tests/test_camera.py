import math

import numpy as np
import pytest

from jacquard.camera import Camera, Intrinsics, jacquard_camera


def test_project_unproject_roundtrip():
    cam = jacquard_camera(256)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.3, -0.3, 0.0], [0.3, 0.3, 0.4], (100, 3))
    uv, z = cam.project(pts)
    np.testing.assert_allclose(cam.unproject(uv, z), pts, atol=1e-12)


def test_default_camera_geometry():
    cam = jacquard_camera()
    assert (cam.width, cam.height) == (1024, 1024)
    # The optical axis hits the world origin 1.5 m away, pitched about 9.9° from vertical.
    uv, z = cam.project(np.zeros(3))
    np.testing.assert_allclose(uv, [511.5, 511.5], atol=1e-9)
    assert z == pytest.approx(1.49997, abs=1e-6)
    forward = cam.rotation[:, 2]
    assert math.degrees(math.acos(-forward[2])) == pytest.approx(9.944, abs=1e-6)
    # Image right is world +x; the top row sees farther than the bottom row, as in the samples.
    assert cam.rotation[:, 0] == pytest.approx([1, 0, 0])
    plane = cam.plane_depth()
    assert plane[0, 0] > plane[511, 0] > plane[1023, 0]
    assert np.ptp(plane, axis=1).max() < 1e-9  # constant along rows: no roll


def test_plane_depth_values_match_real_jacquard_rows():
    # Figures measured on the real Jacquard samples: row 0, centre and row 1023.
    plane = jacquard_camera().plane_depth()
    assert plane[0, 100] == pytest.approx(1.5743, abs=1e-3)
    assert plane[512, 100] == pytest.approx(1.4999, abs=1e-3)
    assert plane[1023, 100] == pytest.approx(1.4324, abs=1e-3)


def test_resolution_scaling_keeps_field_of_view():
    big, small = jacquard_camera(1024), jacquard_camera(256)
    assert small.intrinsics.fx == pytest.approx(big.intrinsics.fx / 4)
    # The same world point lands on the same relative image position.
    p = np.array([0.05, -0.02, 0.03])
    (ub, _), (us, _) = big.project(p), small.project(p)
    np.testing.assert_allclose((ub + 0.5) / 1024, (us + 0.5) / 256, atol=1e-12)
    np.testing.assert_allclose(small.plane_depth()[::1, 0], big.plane_depth()[1::4, 0], atol=2e-4)


def test_depth_to_points_lies_on_plane_and_skips_invalid():
    cam = jacquard_camera(64)
    depth = cam.plane_depth()
    depth[3, 4] = -1.0
    pts = cam.depth_to_points(depth)
    assert np.isnan(pts[3, 4]).all()
    ok = ~np.isnan(pts[..., 2])
    np.testing.assert_allclose(pts[ok][:, 2], 0.0, atol=1e-9)


def test_normals_from_depth_plane_and_tilted_surface():
    cam = jacquard_camera(64)
    n = cam.normals_from_depth(cam.plane_depth())
    np.testing.assert_allclose(n.reshape(-1, 3), np.tile([0, 0, 1.0], (64 * 64, 1)), atol=1e-6)
    # A plane tilted 30° about world x: normal (0, -sin30, cos30).
    k = Intrinsics.centred(64, 64, 120.0)
    top = Camera.look_at(k, [0, 0, 1.0], [0, 0, 0], up=[0, 1, 0])
    t = math.radians(30)
    normal = np.array([0, -math.sin(t), math.cos(t)])
    rays = top.rays(top.pixel_grid()) @ top.rotation.T
    depth = ((0 - top.position) @ normal) / (rays @ normal)
    n = top.normals_from_depth(depth)
    np.testing.assert_allclose(n[5:-5, 5:-5].reshape(-1, 3) @ normal, 1.0, atol=1e-6)


def test_camera_dict_roundtrip():
    cam = jacquard_camera(128)
    back = Camera.from_dict(cam.to_dict())
    np.testing.assert_array_equal(back.rotation, cam.rotation)
    np.testing.assert_array_equal(back.position, cam.position)
    assert back.intrinsics == cam.intrinsics


def test_wrong_depth_shape_rejected():
    with pytest.raises(ValueError, match="depth image"):
        jacquard_camera(64).depth_to_points(np.ones((10, 10)))
