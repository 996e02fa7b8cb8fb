import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from jacquard.formats.jacquard import JacquardDataset
from jacquard.grasp import Grasp
from jacquard.stats import dataset_stats, grasp_spread, near_pairs, spread_figures
from jacquard.visualize import colorize, draw_grasps, grasp_colour, show
from jacquard.yields import REAL_JACQUARD


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "jacquard.cli", *args], capture_output=True, text=True)


def test_stats_on_generated_dataset(tiny_dataset):
    s = dataset_stats(tiny_dataset)
    assert (s["objects"], s["scenes"], s["grasps"], s["positions"]) == (2, 3, 9, 6)
    assert s["variants_per_position_mean"] == pytest.approx(1.5)
    assert sum(s["opening_histogram_px"].values()) == 6
    assert sum(s["jaw_size_histogram_cm"].values()) == 9
    assert 0.005 < s["stereo_invalid_fraction_mean"] < 0.02
    lo, hi = s["perfect_depth_range_m"]
    assert 1.3 < lo < hi < 1.6


def test_stats_cli_json_and_table(tiny_dataset):
    r = _cli("stats", str(tiny_dataset), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert {"objects", "scenes", "grasps", "positions"} <= set(s)
    assert s["framing"]["scenes"] == s["scenes"] and s["framing"]["touching_border"] >= 0
    r = _cli("stats", str(tiny_dataset))
    assert r.returncode == 0 and "positions" in r.stdout and "jaw sizes" in r.stdout
    assert "framing" in r.stdout  # the framing table, beside the real samples


@pytest.mark.samples
def test_stats_on_real_samples(samples_root):
    r = _cli("stats", str(samples_root), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert (s["objects"], s["scenes"], s["grasps"], s["positions"]) == (10, 48, 4832, 1293)
    assert s["positions_per_scene_median"] == 30.5
    # Every position's first row is a 2 cm jaw: the 2 cm class counts one row per position.
    assert s["jaw_size_histogram_cm"]["2 cm"] == 1293
    assert s["near_pairs_per_position"] == pytest.approx(273 / 1293)


def test_grasp_spread_tells_short_span_labels_from_end_to_end_ones():
    mask = np.zeros((60, 200), dtype=bool)
    mask[25:35, 20:180] = True  # a 160 x 10 px bar along x
    middle = np.array([[x, 30.0] for x in np.linspace(90, 110, 21)])
    along = np.array([[x, 30.0] for x in np.linspace(25, 175, 31)])
    aspect, share_middle, rms_middle = grasp_spread(mask, middle)
    assert aspect > 10
    assert share_middle == pytest.approx(18 / 159, abs=0.01) and rms_middle < 0.2
    _, share_along, rms_along = grasp_spread(mask, along)
    assert share_along == pytest.approx(135 / 159, abs=0.01) and rms_along == pytest.approx(0.94, abs=0.03)
    assert grasp_spread(mask, np.zeros((0, 2))) is None
    # near pairs: 10 px apart at 512 px is 20 px at 1024 (not near); 9 px is; 30° apart never is
    a, b, c = Grasp(100, 30, 0, 20, 5), Grasp(109, 30, 10, 20, 5), Grasp(100, 30, 40, 20, 5)
    assert near_pairs([a, b, c], 512) == 1
    assert near_pairs([a, Grasp(110, 30, 0, 20, 5)], 512) == 0
    square = np.zeros((60, 60), dtype=bool)
    square[10:50, 10:50] = True
    figures = spread_figures([{"grasp_spread": grasp_spread(mask, middle)},
                              {"grasp_spread": grasp_spread(mask, along)},
                              {"grasp_spread": grasp_spread(square, middle[:, ::-1] / 4 + 5)}, {}])
    assert figures["all"]["scenes"] == 3
    assert figures["elongated"]["scenes"] == 2 and figures["elongated"]["short_span"] == 1


@pytest.mark.samples
def test_real_samples_are_labelled_end_to_end(samples_root):
    """The reference figures of REAL_JACQUARD are what jacquard.stats measures on the samples."""
    s = dataset_stats(samples_root)["grasp_spread"]
    for kind in ("all", "elongated"):
        ref = REAL_JACQUARD["grasp_spread"][kind]
        assert s[kind]["scenes"] == ref["scenes"]
        assert s[kind]["range_share_median"] == pytest.approx(ref["range_share_median"], abs=0.005)
        assert s[kind]["rms_ratio_median"] == pytest.approx(ref["rms_ratio_median"], abs=0.005)
    assert s["elongated"]["short_span"] == 0


def test_draw_grasps_marks_jaw_sides_darker():
    img = np.full((100, 100, 3), 200, np.uint8)
    g = Grasp(50, 50, 0, 40, 20)
    out = draw_grasps(img, [g], width=1)
    bright, dark = grasp_colour(0)
    assert tuple(out[50, 30]) == dark  # jaw side at x = 30
    assert tuple(out[40, 50]) == bright  # opening side at y = 40
    assert tuple(out[50, 50]) == (200, 200, 200)  # inside untouched
    assert (img == 200).all()  # input not modified


def test_colorize_orders_near_and_far():
    depth = np.linspace(1.0, 2.0, 100).reshape(10, 10)
    rgb = colorize(depth, valid=depth < 1.95)
    assert rgb[0, 0].sum() > rgb[9, 0].sum()  # near is bright
    assert tuple(rgb[9, 9]) == (0, 0, 0)


def test_show_scene_and_object_folder(tiny_dataset, tmp_path):
    scene = next(iter(JacquardDataset(tiny_dataset)))
    out = show(scene.prefix, tmp_path / "scene.png", size=64)
    with Image.open(out) as im:
        assert im.size == (4 * 64, 64)
        panel = np.asarray(im)[:, :64]
    # Rectangles drawn: the RGB panel differs from the original near the first grasp's jaw.
    assert not np.array_equal(panel, scene.rgb)
    out = show(tiny_dataset / ("a" * 32), tmp_path / "object.png", size=32)
    with Image.open(out) as im:
        assert im.size == (4 * 32, 2 * 32)  # one row per scene
    r = _cli("show", str(scene.prefix), "-o", str(tmp_path / "cli.png"))
    assert r.returncode == 0 and (tmp_path / "cli.png").is_file()


def test_show_geometry_only_scene_draws_on_depth(tmp_path):
    from jacquard.formats.jacquard import write_scene

    from .conftest import make_scene_arrays

    a = make_scene_arrays(64, 0)
    write_scene(tmp_path, "geo", 0, perfect_depth=a["perfect_depth"], mask=a["mask"], grasps=a["grasps"])
    out = show(tmp_path / "geo" / "0_geo", tmp_path / "g.png", size=64)
    with Image.open(out) as im:
        arr = np.asarray(im)
    assert arr[:, :64].std() > 10  # a real picture, not the grey "missing" panel
    assert (arr[20:40, 2 * 64 + 20 : 2 * 64 + 40] == 90).all()  # stereo panel greyed


@pytest.mark.samples
def test_show_real_scene_rectangles_lie_on_object(samples_root, tmp_path):
    scene = next(iter(JacquardDataset(samples_root)))
    out = show(scene.prefix, tmp_path / "real.png")
    assert out.stat().st_size > 10_000
    centres_on_object = [scene.mask[round(g.y), round(g.x)] for g in scene.grasps]
    assert np.mean(centres_on_object) > 0.9
