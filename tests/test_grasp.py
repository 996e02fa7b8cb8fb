import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jacquard.camera import jacquard_camera
from jacquard.grasp import Grasp, GraspPose, angle_difference, normalize_angle


def test_corners_follow_jacquard_convention():
    # θ = 0: closing along +x (image right), jaws vertical.
    g = Grasp(100, 50, 0, 40, 10)
    c = g.corners()
    np.testing.assert_allclose(c, [[80, 45], [80, 55], [120, 55], [120, 45]])
    # θ = +90: closing along +y, i.e. downwards on screen (clockwise from +x).
    d = Grasp(0, 0, 90, 2, 1).closing_direction
    np.testing.assert_allclose(d, [0, 1], atol=1e-12)
    jaw_a, _ = g.jaw_segments()
    assert np.linalg.norm(jaw_a[1] - jaw_a[0]) == pytest.approx(10)
    assert g.polygon().area == pytest.approx(400)


def test_angle_helpers():
    assert normalize_angle(90) == 90
    assert normalize_angle(-90) == 90
    assert normalize_angle(135) == -45
    assert normalize_angle(-181) == pytest.approx(-1)
    assert angle_difference(89, -89) == pytest.approx(2)
    assert angle_difference(0, 90) == pytest.approx(90)
    assert angle_difference(10, 190) == pytest.approx(0)


finite = st.floats(-500, 500, allow_nan=False)
grasps = st.builds(Grasp, finite, finite, st.floats(-180, 180), st.floats(0, 200), st.floats(0, 80))


def _same_rectangle(a: Grasp, b: Grasp) -> bool:
    """Same rectangle up to corner order (symmetric under θ + 180°)."""
    ca, cb = a.corners(), b.corners()
    return all(np.min(np.linalg.norm(cb - p, axis=1)) < 1e-6 for p in ca)


@given(grasps, st.floats(-360, 360), finite, finite)
def test_rotation_moves_corners_rigidly(g, angle, cx, cy):
    r = g.rotated(angle, (cx, cy))
    a = math.radians(angle)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    expected = (g.corners() - [cx, cy]) @ rot.T + [cx, cy]
    np.testing.assert_allclose(r.corners(), expected, atol=1e-6)


@given(grasps)
def test_flips_mirror_corners(g):
    h = g.flipped_horizontal(640)
    mirrored = g.corners() * [-1, 1] + [639, 0]
    assert _same_rectangle(h, Grasp(*np.mean(mirrored, axis=0), h.theta, g.opening, g.jaw))
    assert all(np.min(np.linalg.norm(h.corners() - p, axis=1)) < 1e-6 for p in mirrored)
    v = g.flipped_vertical(480)
    mirrored = g.corners() * [1, -1] + [0, 479]
    assert all(np.min(np.linalg.norm(v.corners() - p, axis=1)) < 1e-6 for p in mirrored)


@given(grasps, st.floats(0.1, 4))
def test_scaling_and_translation(g, f):
    np.testing.assert_allclose(g.scaled(f).corners(), g.corners() * f, atol=1e-6)
    np.testing.assert_allclose(g.translated(3, -4).corners(), g.corners() + [3, -4], atol=1e-9)


def test_normalized_keeps_rectangle():
    g = Grasp(10, 20, 170, 30, 8)
    assert g.normalized().theta == pytest.approx(-10)
    assert _same_rectangle(g, g.normalized())


def test_to_3d_on_the_plane():
    cam = jacquard_camera(512)
    depth = cam.plane_depth()
    g = Grasp(256, 300, 30, 40, 10)
    pose = g.to_3d(cam, depth)
    assert pose.center[2] == pytest.approx(0, abs=1e-9)
    np.testing.assert_allclose(pose.approach, [0, 0, -1], atol=1e-9)  # into the table
    assert abs(pose.closing @ pose.approach) < 1e-9
    # Pixel footprint at this depth: metres = px · z / f.
    z = depth[300, 256]
    assert pose.opening == pytest.approx(40 * z / cam.intrinsics.fx, rel=0.02)
    assert pose.jaw == pytest.approx(10 * z / cam.intrinsics.fx, rel=1e-9)
    # Image clockwise θ is a negative (clockwise seen from above) rotation on the table.
    assert math.degrees(math.atan2(pose.closing[1], pose.closing[0])) == pytest.approx(-30, abs=2)


def test_to_3d_and_back_roundtrip():
    cam = jacquard_camera(1024)
    depth = cam.plane_depth()
    depth[400:600, 400:600] -= 0.1  # a box top 10 cm above the table
    for g in (Grasp(500, 480, 12.5, 60, 26), Grasp(520, 510, -70, 30, 13)):
        pose = g.to_3d(cam, depth)
        np.testing.assert_allclose(pose.center, cam.unproject(g.center, depth[round(g.y), round(g.x)]))
        assert 0.09 < pose.center[2] < 0.1  # 10 cm nearer along the tilted optical axis
        back = pose.to_image(cam)
        assert back.x == pytest.approx(g.x, abs=1e-6)
        assert back.y == pytest.approx(g.y, abs=1e-6)
        assert angle_difference(back.theta, g.theta) < 1e-6
        assert back.opening == pytest.approx(g.opening, rel=1e-4)  # perspective: ends not symmetric
        assert back.jaw == pytest.approx(g.jaw, rel=1e-9)


def test_pose_dict_roundtrip_and_frame():
    p = GraspPose([0, 0, 0.1], [0, 0, -1], [1, 0, 0.3], 0.05, 0.02)
    assert p.closing @ p.approach == pytest.approx(0)
    r = p.rotation
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1)
    q = GraspPose.from_dict(p.to_dict())
    np.testing.assert_allclose(q.center, p.center)
    np.testing.assert_allclose(q.closing, p.closing)


def test_to_3d_rejects_pixels_outside_or_without_depth():
    cam = jacquard_camera(64)
    with pytest.raises(ValueError, match="outside"):
        Grasp(100, 10, 0, 5, 2).to_3d(cam, cam.plane_depth())
    with pytest.raises(ValueError, match="no valid depth"):
        Grasp(10, 10, 0, 5, 2).to_3d(cam, np.full((64, 64), -1.0))
