"""Cornell format: rectangle convention, round trips, PCD → depth, dataset reader, error messages."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from jacquard.errors import DataError
from jacquard.formats.cornell import (
    CORNELL_SHAPE,
    CornellDataset,
    depth_from_pcd,
    grasp_to_rectangle,
    inpaint_depth,
    read_pcd,
    read_rectangle_points,
    read_rectangles,
    rectangle_to_grasp,
    write_pcd,
    write_rectangles,
    write_sample,
)
from jacquard.grasp import Grasp, angle_difference

PCD_HEADER = """# .PCD v.7 - Point Cloud Data file format
FIELDS x y z rgb index
SIZE 4 4 4 4 4
TYPE F F F F U
COUNT 1 1 1 1 1
WIDTH {n}
HEIGHT 1
POINTS {n}
DATA ascii
"""


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _pcd(path: Path, lines: list[str]) -> Path:
    return _write(path, PCD_HEADER.format(n=len(lines)) + "".join(f"{x}\n" for x in lines))


# --- the rectangle convention ---------------------------------------------------------------------


def test_horizontal_first_edge_is_theta_zero():
    g = rectangle_to_grasp(np.array([[0, 0], [10, 0], [10, 5], [0, 5]]))
    assert g.as_tuple() == pytest.approx((5.0, 2.5, 0.0, 10.0, 5.0))


def test_first_edge_down_right_is_plus_45():
    # On screen (y down) p0 → p1 goes right and down: clockwise, so +45° in jacquard's convention.
    h = 5 / math.sqrt(2)
    pts = np.array([[0, 0], [10, 10], [10 - h, 10 + h], [-h, h]])
    g = rectangle_to_grasp(pts)
    assert g.theta == pytest.approx(45.0)
    assert g.opening == pytest.approx(math.hypot(10, 10)) and g.jaw == pytest.approx(5.0)
    assert (g.x, g.y) == pytest.approx(tuple(pts.mean(axis=0)))


def test_second_edge_option():
    g = rectangle_to_grasp(np.array([[0, 0], [10, 0], [10, 5], [0, 5]]), closing_edge="second")
    assert g.as_tuple() == pytest.approx((5.0, 2.5, 90.0, 5.0, 10.0))
    with pytest.raises(ValueError, match="closing_edge must be"):
        rectangle_to_grasp(np.zeros((4, 2)), closing_edge="third")  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", range(5))
def test_theta_is_minus_ggcnn_angle(seed):
    """Same rectangle through GG-CNN's GraspRectangle.angle formula (points as [row, col])."""
    rng = np.random.default_rng(seed)
    g = Grasp(*rng.uniform(50, 400, 2), rng.uniform(-180, 180), rng.uniform(5, 80), rng.uniform(5, 40))
    pts = grasp_to_rectangle(g)
    dx, dy = pts[1, 0] - pts[0, 0], pts[1, 1] - pts[0, 1]
    ggcnn_angle = (math.atan2(-dy, dx) + math.pi / 2) % math.pi - math.pi / 2
    ggcnn_length = math.hypot(dx, dy)
    ggcnn_width = math.hypot(*(pts[2] - pts[1]))
    ours = rectangle_to_grasp(pts)
    assert angle_difference(ours.theta, -math.degrees(ggcnn_angle)) == pytest.approx(0.0, abs=1e-9)
    assert (ours.opening, ours.jaw) == pytest.approx((ggcnn_length, ggcnn_width))


@pytest.mark.parametrize("edge", ["first", "second"])
def test_rectangle_round_trip(edge):
    rng = np.random.default_rng(1)
    for _ in range(20):
        g = Grasp(*rng.uniform(0, 640, 2), rng.uniform(-180, 180), rng.uniform(1, 100), rng.uniform(1, 50))
        back = rectangle_to_grasp(grasp_to_rectangle(g, edge), edge)
        assert back.as_tuple() == pytest.approx(g.normalized().as_tuple(), abs=1e-9)
        # Both vertex orders describe the rectangle of Grasp.polygon().
        same = Polygon(grasp_to_rectangle(g, edge)).symmetric_difference(g.polygon())
        assert same.area == pytest.approx(0.0, abs=1e-6)


def test_file_round_trip(tmp_path):
    grasps = [Grasp(100.5, 200.25, -30.0, 50.0, 20.0), Grasp(320, 240, 89.5, 12.3, 45.6)]
    path = write_rectangles(tmp_path / "pcd0100cpos.txt", grasps)
    lines = path.read_text().splitlines()
    assert len(lines) == 8 and all(len(line.split()) == 2 for line in lines)
    back = read_rectangles(path)
    for a, b in zip(back, grasps, strict=True):
        assert a.as_tuple() == pytest.approx(b.normalized().as_tuple(), abs=1e-9)
    # Raw vertex arrays are written as they are.
    pts = np.array([[1.5, 2], [3, 4], [5, 6], [7, 8.25]])
    write_rectangles(tmp_path / "raw.txt", [pts])
    assert np.array_equal(read_rectangle_points(tmp_path / "raw.txt")[0], pts)
    write_rectangles(tmp_path / "empty.txt", [])
    assert read_rectangles(tmp_path / "empty.txt") == []


def test_nan_rectangle_is_skipped(tmp_path):
    text = "0 0\n10 0\n10 5\n0 5\nNaN NaN\nNaN NaN\n3 4\n5 6\n1 1\n11 1\n11 6\n1 6\n\n"
    path = _write(tmp_path / "pcd0132cpos.txt", text)
    grasps = read_rectangles(path)
    assert len(grasps) == 2
    assert grasps[1].as_tuple() == pytest.approx((6.0, 3.5, 0.0, 10.0, 5.0))


# --- rectangle file errors ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("0 0\n10 0\n10 5 7\n0 5\n", 3, "2 numbers"),
        ("0 0\n10 0\n10 five\n0 5\n", 3, "not a number"),
        ("0 0\n10 0\n10 5\n0 5\n1 1\n2 2\n3 3\n", 5, "3 of 4"),
    ],
)
def test_rectangle_errors_name_file_and_line(tmp_path, text, line, words):
    path = _write(tmp_path / "pcd0001cpos.txt", text)
    with pytest.raises(DataError) as err:
        read_rectangles(path)
    assert err.value.line == line and words in str(err.value)
    assert str(err.value).startswith(f"{path}:{line}: ")


def test_missing_rectangle_file(tmp_path):
    with pytest.raises(DataError, match="not found") as err:
        read_rectangles(tmp_path / "nope.txt")
    assert err.value.path == str(tmp_path / "nope.txt")


# --- point clouds and depth -----------------------------------------------------------------------


def test_pcd_to_depth_pixels_and_values(tmp_path):
    # (300, 400, 1200) mm is 1300 mm from the sensor; (0, 0, 500) is 500 mm.
    lines = ["300 400 1200 4.8e-39 3207", "0 0 500 0 0", "-30 -40 0 0 307199"]
    path = _pcd(tmp_path / "pcd0100.txt", lines)
    raw = depth_from_pcd(path, inpaint=False)
    assert raw.shape == CORNELL_SHAPE and raw.dtype == np.float32
    assert raw[5, 7] == pytest.approx(1.3)  # index 3207 = 5 · 640 + 7
    assert raw[0, 0] == pytest.approx(0.5)
    assert raw[479, 639] == pytest.approx(0.05)
    assert np.count_nonzero(raw) == 3
    z = depth_from_pcd(path, inpaint=False, mode="z")
    assert z[5, 7] == pytest.approx(1.2)


def test_holes_are_inpainted(tmp_path):
    shape = (24, 32)
    rows, cols = np.mgrid[: shape[0], : shape[1]]
    depth_mm = 1000.0 + 2.0 * cols  # a slanted plane, range = z here (x = y = 0)
    hole = (rows >= 8) & (rows < 14) & (cols >= 10) & (cols < 20)
    hole[0, :5] = True  # holes at the image edge too
    keep = ~hole
    pts = np.stack([np.zeros(keep.sum()), np.zeros(keep.sum()), depth_mm[keep]], axis=1)
    path = tmp_path / "pcd0101.txt"
    write_pcd(path, pts, (rows * shape[1] + cols)[keep])
    raw = depth_from_pcd(path, shape=shape, inpaint=False)
    assert (raw[hole] == 0).all()
    filled = depth_from_pcd(path, shape=shape)
    assert np.isfinite(filled).all()
    assert np.allclose(filled[keep], depth_mm[keep] / 1000.0, atol=1e-6)  # valid pixels untouched
    assert (filled[hole] > 1.0).all() and (filled[hole] < 1.07).all()
    assert np.abs(filled[hole] - depth_mm[hole] / 1000.0).max() < 0.02


def test_real_size_sparse_cloud_inpaints(tmp_path):
    path = _pcd(tmp_path / "pcd0102.txt", ["0 0 700 0 1000", "0 0 900 0 200000"])
    depth = depth_from_pcd(path)
    assert depth.shape == (480, 640) and np.isfinite(depth).all()
    assert depth.min() >= 0.7 - 1e-6 and depth.max() <= 0.9 + 1e-6


def test_duplicate_index_last_point_wins(tmp_path):
    path = _pcd(tmp_path / "pcd0103.txt", ["0 0 500 0 10", "0 0 800 0 10"])
    assert depth_from_pcd(path, inpaint=False)[0, 10] == pytest.approx(0.8)


def test_inpaint_depth_needs_a_valid_pixel():
    with pytest.raises(ValueError, match="no valid pixel"):
        inpaint_depth(np.zeros((4, 4)))
    d = np.ones((4, 4))
    assert np.array_equal(inpaint_depth(d), d)


def test_pcd_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-500, 1500, (50, 3))
    index = rng.integers(0, 640 * 480, 50)
    rgb = rng.uniform(0, 1e-38, 50)
    cloud = read_pcd(write_pcd(tmp_path / "pcd0104.txt", pts, index, rgb))
    assert np.array_equal(cloud.points, pts) and np.array_equal(cloud.index, index)
    assert np.array_equal(cloud.rgb, rgb) and len(cloud) == 50


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        (PCD_HEADER.format(n=1).replace("DATA ascii", "DATA binary") + "x\n", 9, "ascii"),
        (PCD_HEADER.format(n=1).replace("DATA ascii\n", "") + "1 2 3 0 0\n", 9, "unexpected PCD header"),
        (PCD_HEADER.format(n=1).replace("rgb index", "rgb label") + "1 2 3 0 0\n", 2, "lack 'index'"),
        (PCD_HEADER.format(n=1).replace("WIDTH 1", "WIDTH one") + "1 2 3 0 0\n", 6, "WIDTH"),
        (PCD_HEADER.format(n=1).replace("POINTS 1", "POINTS 2") + "1 2 3 0 0\n1 2 3 0 1\n", 8, "WIDTH 1"),
        (PCD_HEADER.format(n=2) + "1 2 3 0 0\n", 10, "POINTS 2"),
        (PCD_HEADER.format(n=2) + "1 2 3 0 0\n1 2 3 0\n", 11, "4 values"),
        (PCD_HEADER.format(n=2) + "1 2 3 0 0\n1 2 z 0 1\n", 11, "not a number: 'z'"),
        (PCD_HEADER.format(n=2) + "1 2 3 0 0\n1 2 3 0 1.5\n", 11, "non-negative integer"),
        (PCD_HEADER.format(n=1).replace("COUNT 1 1 1 1 1", "COUNT 1 1 1 1") + "1 2 3 0 0\n", 5, "has 4"),
    ],
)
def test_pcd_errors_name_file_and_line(tmp_path, text, line, words):
    path = _write(tmp_path / "pcd0200.txt", text)
    with pytest.raises(DataError) as err:
        read_pcd(path)
    assert err.value.line == line, str(err.value)
    assert words in str(err.value) and str(err.value).startswith(f"{path}:{line}: ")


def test_pcd_without_data_line_or_points(tmp_path):
    no_data = _write(tmp_path / "a.txt", "# .PCD v.7\nFIELDS x y z rgb index\n")
    with pytest.raises(DataError, match="no 'DATA ascii' line"):
        read_pcd(no_data)
    outside = _pcd(tmp_path / "b.txt", ["0 0 500 0 307200"])
    with pytest.raises(DataError, match="outside a 640×480 image") as err:
        depth_from_pcd(outside)
    assert err.value.path == str(outside)
    empty = _pcd(tmp_path / "c.txt", [])
    with pytest.raises(DataError, match="no valid pixel"):
        depth_from_pcd(empty)


# --- the dataset ----------------------------------------------------------------------------------


def _make_root(root: Path) -> None:
    rgb = np.zeros((480, 640, 3), dtype=np.uint8)
    rgb[10, 20] = (255, 128, 0)
    g = Grasp(320, 240, 30, 60, 20)
    write_sample(
        root / "02",
        "pcd0200",
        rgb=rgb,
        points=[[0, 0, 600], [0, 0, 650]],
        index=[0, 640 * 480 - 1],
        positives=[g, g.translated(5, 0)],
        negatives=[g.rotated(90, (320, 240))],
    )
    write_sample(root / "01", "pcd0100", positives=[g])
    (root / "01" / "notes.txt").write_text("not a sample")


def test_dataset_finds_samples_in_subfolders_and_loads_lazily(tmp_path):
    _make_root(tmp_path)
    ds = CornellDataset(tmp_path)
    assert len(ds) == 2 and ds.ids == ["pcd0100", "pcd0200"]
    first, second = ds
    assert first.folder == tmp_path / "01" and ds[1] is second
    assert second.rgb().shape == (480, 640, 3) and tuple(second.rgb()[10, 20]) == (255, 128, 0)
    depth = second.depth()
    assert depth.shape == (480, 640) and depth[0, 0] == pytest.approx(0.6)
    assert np.isfinite(depth).all()
    pos, neg = second.positive_grasps(), second.negative_grasps()
    assert len(pos) == 2 and len(neg) == 1
    assert pos[0].as_tuple() == pytest.approx((320, 240, 30, 60, 20))
    assert neg[0].theta == pytest.approx(-60.0)
    # pcd0100 has no image or point cloud: only accessing them fails, naming the file.
    assert len(first.positive_grasps()) == 1
    with pytest.raises(DataError, match="not found") as err:
        first.rgb()
    assert err.value.path == str(first.rgb_path)
    with pytest.raises(DataError, match="not found"):
        first.depth()
    first.negative_path.unlink()
    with pytest.raises(DataError, match=r"pcd0100cneg\.txt"):
        first.negative_grasps()


def test_dataset_closing_edge_option(tmp_path):
    _make_root(tmp_path)
    g = CornellDataset(tmp_path, closing_edge="second")[1].positive_grasps()[0]
    assert g.as_tuple() == pytest.approx((320, 240, -60, 20, 60))


def test_dataset_root_errors(tmp_path):
    with pytest.raises(DataError, match="not a directory"):
        CornellDataset(tmp_path / "missing")
    with pytest.raises(DataError, match="no pcd"):
        CornellDataset(tmp_path)
    bad = tmp_path / "03"
    bad.mkdir()
    (bad / "pcd0300r.png").write_bytes(b"not a png")
    write_rectangles(bad / "pcd0300cpos.txt", [])
    with pytest.raises(DataError, match="cannot read image"):
        CornellDataset(tmp_path)[0].rgb()
