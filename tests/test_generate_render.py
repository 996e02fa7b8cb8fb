"""Generation with rendering: RGB and stereo depth written, peers load it, scenes re-render."""

from pathlib import Path

import numpy as np
import pytest

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate

from .conftest import peer_load
from .test_generate_sgt import run_cli

ARGS = ["--objects", "builtin:2", "--resolution", "64", "--candidates", "30", "--scenes-per-object", "1"]


def tiny_render_config() -> GenerateConfig:
    return GenerateConfig(resolution=64, scenes_per_object=1,
                          annotation=AnnotationConfig(sampler=SamplerConfig(candidates=30)),
                          render={"blender": {"samples": 2}})


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "data"
    r = run_cli("generate", *ARGS, "--out", str(out), "--config", str(_toml(out.parent)))
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def _toml(folder: Path) -> Path:
    p = folder / "render.toml"
    p.write_text("[render.blender]\nsamples = 2\n")
    return p


def test_rendered_scenes_have_every_jacquard_file(rendered):
    scenes = list(JacquardDataset(rendered))
    assert len(scenes) == 2
    for s in scenes:
        for kind in ("rgb", "perfect_depth", "stereo_depth", "mask", "grasps", "scene"):
            assert s.has(kind), (s.name, kind)
        assert s.rgb.shape == (64, 64, 3)
        stereo = s.stereo_depth
        assert ((stereo == -1.0) | (stereo > 0)).all()
        # The object is visible in RGB: its pixels differ from the table's.
        obj = s.rgb[s.mask].astype(float).mean(axis=0)
        table = s.rgb[~s.mask].astype(float).mean(axis=0)
        assert np.abs(obj - table).max() > 5 or s.rgb[s.mask].std() > 5


def test_output_loads_in_a_peer_style_loader(rendered):
    """Exactly as GG-CNN / GR-ConvNet read Jacquard: glob, suffix replacement, imageio, l[:-1]."""
    loaded = peer_load(rendered)
    assert len(loaded) == 2
    for item in loaded:
        shapes = {item[k].shape[:2] for k in ("perfect_depth.tiff", "RGB.png", "mask.png",
                                              "stereo_depth.tiff")}
        assert shapes == {(64, 64)}
        grs = item["grasps"]
        assert grs and all(0 <= x < 64 and 0 <= y < 64 for x, y, *_ in grs)


def test_rerender_in_place_and_at_another_resolution(rendered, tmp_path):
    scene = next(iter(JacquardDataset(rendered)))
    before = scene.path("rgb").read_bytes()
    untouched = {p: p.stat().st_mtime_ns for p in (scene.path("perfect_depth"), scene.path("grasps"))}
    r = run_cli("render", str(scene.path("scene")), "--config", str(_toml(rendered.parent)))
    assert r.returncode == 0, r.stderr
    assert scene.path("rgb").read_bytes() == before  # deterministic render
    assert {p: p.stat().st_mtime_ns for p in untouched} == untouched  # only rendered files rewritten
    r = run_cli("render", str(scene.path("scene")), "--resolution", "32", "--out", str(tmp_path / "small"))
    assert r.returncode == 0, r.stderr
    small = next(iter(JacquardDataset(tmp_path / "small")))
    assert small.rgb.shape == (32, 32, 3) and small.perfect_depth.shape == (32, 32)
    assert len(small.grasps) == len(scene.grasps)
    g0, s0 = scene.grasps[0], small.grasps[0]
    assert s0.x == pytest.approx((g0.x + 0.5) / 2 - 0.5, abs=1e-4)
    assert s0.opening == pytest.approx(g0.opening / 2, abs=1e-4)
    r = run_cli("render", str(scene.path("scene")), "--resolution", "32")
    assert r.returncode == 1 and "--out" in r.stderr


def test_render_failure_fails_that_scene_only(tmp_path, monkeypatch):
    import jacquard.render.images as images
    from jacquard.render.blender import RenderError

    class Broken:
        def render(self, record, obj):
            raise RenderError(record.name, "Cycles crashed (injected)")

    monkeypatch.setattr(images, "shared_renderer", lambda config: Broken())
    summary = generate("builtin:2", tmp_path / "d", tiny_render_config())
    assert [s.status for s in summary.scenes] == ["failed", "failed"]
    assert all("rendering failed: Cycles crashed" in s.error for s in summary.scenes)
    assert len(JacquardDataset(tmp_path / "d")) == 0
