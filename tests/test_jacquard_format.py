import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tifffile

from jacquard.errors import DataError
from jacquard.formats.jacquard import (
    JacquardDataset,
    copy_scene,
    format_grasps,
    format_number,
    group_grasps,
    open_scene,
    parse_grasps,
    write_scene,
)
from jacquard.grasp import Grasp

from .conftest import make_scene_arrays, peer_load


def test_number_format_matches_real_data():
    assert format_number(470.148154) == "470.14815"
    assert format_number(27.0) == "27.0"
    assert format_number(-6.71350) == "-6.7135"
    assert format_number(-0.000001) == "0.0"
    text = format_grasps([Grasp(1, 2.5, -3.25, 4, 5)])
    assert text == "1.0;2.5;-3.25;4.0;5.0\r\n"


def test_parse_crlf_lf_and_groups():
    text = "1;2;3;4;5\r\n1;2;3;4;2.5\r\n7;8;9;10;5\n\n"
    grasps = parse_grasps(text)
    assert len(grasps) == 3
    groups = group_grasps(grasps)
    assert [g.jaws for g in groups] == [(5.0, 2.5), (5.0,)]
    assert groups[0].grasps()[1] == Grasp(1, 2, 3, 4, 2.5)


@pytest.mark.parametrize(
    ("line", "reason"),
    [("1;2;3;4", "expected 5 values"), ("1;2;x;4;5", "not a number"), ("1;2;nan;4;5", "non-finite"),
     ("1;2;3;-4;5", "negative")],
)
def test_malformed_grasp_line_names_file_and_line(line, reason):
    with pytest.raises(DataError, match=reason) as e:
        parse_grasps("1;2;3;4;5\r\n" + line + "\r\n", "g.txt")
    assert e.value.line == 2
    assert str(e.value).startswith("g.txt:2:")


def test_write_read_roundtrip_generated(tiny_dataset, tmp_path):
    ds = JacquardDataset(tiny_dataset)
    assert ds.objects() == ["a" * 32, "b" * 31]
    names = [s.name for s in ds]
    assert names == [f"0_{'a' * 32}", f"1_{'a' * 32}", f"3_{'b' * 31}"]
    expected = make_scene_arrays(64, seed=1)
    s = ds.scene(f"1_{'a' * 32}")
    for key in ("rgb", "perfect_depth", "stereo_depth", "mask"):
        np.testing.assert_array_equal(getattr(s, key), expected[key])
    assert s.grasps == expected["grasps"]
    assert s.stereo_depth.dtype == np.float32 and (s.stereo_depth == -1.0).any()
    # Through our writer again: identical arrays and text.
    out = tmp_path / "copy"
    for scene in ds:
        c = copy_scene(scene, out)
        for key in ("rgb", "perfect_depth", "stereo_depth", "mask"):
            np.testing.assert_array_equal(getattr(c, key), getattr(scene, key))
        assert c.path("grasps").read_bytes() == scene.path("grasps").read_bytes()
    # Nothing temporary left behind.
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]


def test_written_files_are_what_peers_expect(tiny_dataset):
    s = next(iter(JacquardDataset(tiny_dataset)))
    raw = s.path("grasps").read_bytes()
    assert raw.endswith(b"\r\n") and raw.count(b"\r\n") == 3
    t = tifffile.TiffFile(s.path("perfect_depth"))
    assert t.pages[0].compression.name in ("ADOBE_DEFLATE", "DEFLATE")
    from PIL import Image

    with Image.open(s.path("mask")) as m:
        assert m.mode == "L"
        assert set(np.unique(np.asarray(m))) <= {0, 255}


def test_peer_loader_reads_our_output_unchanged(tiny_dataset):
    """Load the way GG-CNN / GR-ConvNet do: glob, suffix replacement, imageio, l[:-1].split(';')."""
    loaded = peer_load(tiny_dataset)
    assert len(loaded) == 3
    for item in loaded:
        depth, rgb = item["perfect_depth.tiff"], item["RGB.png"]
        assert depth.dtype == np.float32 and depth.shape == (64, 64)
        assert rgb.shape == (64, 64, 3)
        ours = open_scene(item["grasps_file"]).grasps
        assert item["grasps"] == [g.as_tuple() for g in ours]


def test_open_scene_by_prefix_or_file(tiny_dataset):
    obj = "a" * 32
    prefix = tiny_dataset / obj / f"0_{obj}"
    assert open_scene(prefix).name == f"0_{obj}"
    assert open_scene(str(prefix) + "_mask.png").k == 0
    with pytest.raises(DataError, match="no Jacquard scene files"):
        open_scene(tiny_dataset / obj / f"9_{obj}")


def _scene(tiny_dataset):
    return next(iter(JacquardDataset(tiny_dataset)))


def test_missing_file_error(tiny_dataset):
    s = _scene(tiny_dataset)
    s.path("stereo_depth").unlink()
    with pytest.raises(DataError, match="missing") as e:
        _ = s.stereo_depth
    assert e.value.path == str(s.path("stereo_depth"))


def test_truncated_tiff_error(tiny_dataset):
    s = _scene(tiny_dataset)
    p = s.path("perfect_depth")
    p.write_bytes(p.read_bytes()[:200])
    with pytest.raises(DataError, match="cannot read TIFF") as e:
        _ = s.perfect_depth
    assert str(p) in str(e.value)


def test_wrong_dtype_tiff_error(tiny_dataset):
    s = _scene(tiny_dataset)
    tifffile.imwrite(s.path("perfect_depth"), np.zeros((64, 64), np.uint16))
    with pytest.raises(DataError, match="expected float32"):
        _ = s.perfect_depth


def test_wrong_image_size_error(tiny_dataset):
    s = _scene(tiny_dataset)
    from jacquard.io import write_png

    write_png(s.path("mask"), np.zeros((32, 32), np.uint8))
    _ = s.rgb
    with pytest.raises(DataError, match="expected 64×64"):
        _ = s.mask
    ds = JacquardDataset(tiny_dataset, size=(128, 128))
    with pytest.raises(DataError, match="expected 128×128"):
        _ = next(iter(ds)).perfect_depth


def test_corrupt_png_error(tiny_dataset):
    s = _scene(tiny_dataset)
    s.path("rgb").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    with pytest.raises(DataError, match="cannot read image"):
        _ = s.rgb


def test_writer_refuses_inconsistent_input(tmp_path):
    with pytest.raises(ValueError, match="share a size"):
        write_scene(tmp_path, "obj", 0, rgb=np.zeros((8, 8, 3), np.uint8), mask=np.zeros((4, 4), bool))
    with pytest.raises(ValueError, match="object id"):
        write_scene(tmp_path, "a_b", 0, grasps=[])


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "jacquard.cli", *args], capture_output=True, text=True)


def test_cli_prints_bad_input_in_one_line(tiny_dataset, tmp_path):
    s = _scene(tiny_dataset)
    s.path("grasps").write_text("1;2;3;4;5\nbroken\n")
    r = _run_cli("show", str(s.prefix), "-o", str(tmp_path / "x.png"))
    assert r.returncode == 1
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"{s.path('grasps')}:2" in lines[0]
    r = _run_cli("stats", str(tmp_path / "nowhere"))
    assert r.returncode == 1 and "does not exist" in r.stderr and "Traceback" not in r.stderr


# --- the real samples ---------------------------------------------------------------------------

@pytest.mark.samples
def test_real_samples_read_and_roundtrip_losslessly(samples_root, tmp_path):
    ds = JacquardDataset(samples_root)
    scenes = list(ds)
    assert len(ds.objects()) == 10 and len(scenes) == 48
    assert sorted({len(o) for o in ds.objects()}) == [31, 32]
    out = tmp_path / "copy"
    for s in scenes:
        assert s.rgb.shape == (1024, 1024, 3) and s.rgb.dtype == np.uint8
        assert not np.isnan(s.perfect_depth).any() and (s.perfect_depth > 0).all()
        stereo = s.stereo_depth
        assert ((stereo == -1.0) | (stereo > 0)).all()
        c = copy_scene(s, out)
        for key in ("rgb", "perfect_depth", "stereo_depth", "mask"):
            assert np.array_equal(getattr(c, key), getattr(s, key)), (s.name, key)
        assert [np.round(g.as_tuple(), 5).tolist() for g in c.grasps] == [
            np.round(g.as_tuple(), 5).tolist() for g in s.grasps
        ]
    assert sum(1 for _ in JacquardDataset(out)) == 48


@pytest.mark.samples
def test_real_jaw_groups_start_with_2cm_and_keep_ratios(samples_root):
    for s in JacquardDataset(samples_root):
        for g in s.grasp_groups:
            unit = g.jaws[0] / 2
            ratios = sorted(round(j / unit, 3) for j in g.jaws)
            assert set(ratios) <= {1.0, 2.0, 3.0, 4.0, 6.0}, (s.name, g)


def test_no_samples_needed_for_layout(tmp_path):
    """The same reader works on a root whose object has a single scene with only some files."""
    write_scene(tmp_path, "x" * 31, 4, grasps=[Grasp(1, 2, 3, 4, 5)])
    scenes = list(JacquardDataset(tmp_path))
    assert [s.name for s in scenes] == [f"4_{'x' * 31}"]
    assert scenes[0].has("grasps") and not scenes[0].has("rgb")
    assert Path(scenes[0].path("grasps")).read_bytes() == b"1.0;2.0;3.0;4.0;5.0\r\n"
