"""Framing like real Jacquard: the settled object moved in the table plane, whole and near the centre."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from jacquard.camera import jacquard_camera
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.config.objects import ObjectConfig
from jacquard.config.sim import FramingConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.framing import frame_pose, in_view, view_fit
from jacquard.generate import generate
from jacquard.masks import image_offset, touches_border
from jacquard.objects.mesh import ObjectError
from jacquard.objects.normalize import draw_size, footprint_and_height
from jacquard.objects.source import prepare_object, resolve_objects
from jacquard.pipeline.stages import prepare_scene_object
from jacquard.raycast import MeshRaycaster
from jacquard.scene import SceneRecord
from jacquard.sgt.predictions import Prediction
from jacquard.sgt.report import evaluate_sgt
from jacquard.sim.settle import ObjectPose, settle
from jacquard.stats import dataset_stats, framing_figures
from jacquard.yields import REAL_JACQUARD

RES = 128


def builtin(index: int, size: float | None = None):
    return prepare_object(resolve_objects(f"builtin:{index + 1}")[index], 3, longest_side=size)


def mask_at(obj, pose: ObjectPose, resolution: int = RES) -> np.ndarray:
    return MeshRaycaster(obj.mesh_vertices, obj.mesh_faces).render(
        jacquard_camera(resolution), (pose.position, pose.quaternion))[1]


@pytest.fixture(scope="module")
def box():
    obj = builtin(0, 0.2)
    return obj, settle(obj, 1).require().pose


def test_an_object_at_the_edge_of_the_view_is_framed_whole_at_the_drawn_offset(box):
    obj, settled = box
    at_edge = ObjectPose(settled.position + [0.36, 0.05, 0.0], settled.quaternion)
    assert touches_border(mask_at(obj, at_edge))  # cut off as it lies
    rng = np.random.default_rng(7)
    framed = frame_pose(obj, at_edge, jacquard_camera(RES), FramingConfig(), rng)
    mask = mask_at(obj, framed.pose)
    assert not touches_border(mask) and framed.kept == 1.0
    assert np.allclose(image_offset(mask), framed.target, atol=0.01)  # within a pixel or so at 128 px
    # Only moved in the table plane, by the recorded shift.
    assert np.allclose(framed.pose.position - at_edge.position, [*framed.shift_m, 0.0])
    assert np.array_equal(framed.pose.quaternion, at_edge.quaternion)
    again = frame_pose(obj, at_edge, jacquard_camera(RES), FramingConfig(), np.random.default_rng(7))
    assert again.record() == framed.record()  # deterministic


def test_an_offset_that_would_cut_the_object_is_shortened(box):
    obj, settled = box
    far = FramingConfig(offset_mean=(0.6, 0.0), offset_std=(0.0, 0.0))  # aims past the right border
    framed = frame_pose(obj, settled, jacquard_camera(RES), far, np.random.default_rng(0))
    assert 0.0 < framed.kept < 1.0
    vertices = obj.mesh_vertices @ framed.pose.rotation.T + framed.pose.position
    assert in_view(jacquard_camera(RES), vertices, far.margin)
    assert not touches_border(mask_at(obj, framed.pose))


def test_an_object_larger_than_the_view_cannot_be_framed(box):
    obj = builtin(0, 0.9)
    pose = settle(obj, 1).require().pose
    with pytest.raises(ObjectError, match="larger than the camera's view"):
        frame_pose(obj, pose, jacquard_camera(RES), FramingConfig(), np.random.default_rng(0))


def test_a_size_too_large_for_the_view_is_redrawn_and_recorded():
    fits = view_fit(jacquard_camera(), FramingConfig())
    assert fits(0.6, 0.05) and not fits(0.8, 0.05) and not fits(0.6, 0.3)  # footprint and height both count
    ref = resolve_objects("builtin:8")[7]  # a rod: long and thin
    for seed in range(20):  # a seed whose first draw is too long for the view
        config = GenerateConfig(seed=seed, objects=ObjectConfig(size_range_m=(0.5, 0.9)))
        plain = prepare_scene_object(ref, config.model_copy(update={"framing": FramingConfig(enabled=False)}))
        if plain.extra["size"]["longest_side_m"] > 0.75:
            break
    assert "fits_view" not in plain.extra["size"]  # framing off: the first draw, as before framing
    framed = prepare_scene_object(ref, config)
    size = framed.extra["size"]
    assert size["fits_view"] is True and size["redraws"] >= 1 and size["longest_side_m"] < 0.72
    assert fits(*footprint_and_height(framed.mesh_vertices))


def test_the_size_draw_redraws_until_the_view_fits():
    rule = ObjectConfig(size_law="uniform", size_range_m=(0.1, 0.9))
    rng = np.random.default_rng(0)
    draws = [draw_size(rng, rule, own_size_m=None, min_part_width=None, fits_view=lambda s: s <= 0.4)
             for _ in range(300)]
    assert all(d.longest_side <= 0.4 and d.fits_view for d in draws)
    assert any(d.redraws for d in draws) and max(d.longest_side for d in draws) > 0.35
    never = draw_size(rng, rule, own_size_m=None, min_part_width=None, fits_view=lambda s: False)
    assert never.fits_view is False and never.redraws == rule.max_size_redraws


@pytest.fixture(scope="module")
def framed_dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("framed") / "data"
    config = GenerateConfig(resolution=RES, scenes_per_object=2, seed=4, render={"enabled": False},
                            annotation=AnnotationConfig(sampler=SamplerConfig(candidates=60)))
    generate("builtin:1", out, config, workers=1)
    return out


def test_generated_scenes_are_framed_and_record_the_shift(framed_dataset):
    scenes = list(JacquardDataset(framed_dataset))
    assert scenes
    for s in scenes:
        record = SceneRecord.from_dict(s.scene_info)
        assert set(record.framing) == {"shift_m", "target_offset", "kept"}
        assert not touches_border(s.mask > 0)
        assert np.allclose(image_offset(s.mask > 0), record.framing["target_offset"], atol=0.01)


def test_sgt_of_a_moved_dataset_gives_identical_outcomes(framed_dataset, tmp_path):
    moved = tmp_path / "elsewhere" / "copy"
    shutil.copytree(framed_dataset, moved)
    preds = [Prediction(s.name, g, i) for s in JacquardDataset(framed_dataset)
             for i, g in enumerate(s.grasps)]
    here, there = evaluate_sgt(framed_dataset, preds), evaluate_sgt(moved, preds)
    assert here.success_rate == 1.0  # every label succeeds again in the framed scene
    assert here.outcomes == there.outcomes  # success, reason and lift, bit for bit


def test_a_record_without_framing_reads_and_writes_as_before(framed_dataset):
    info = next(iter(JacquardDataset(framed_dataset))).scene_info
    older = json.loads(json.dumps(info))
    del older["framing"]
    record = SceneRecord.from_dict(older)
    assert record.framing is None and "framing" not in record.to_dict()
    assert record.pose.to_dict() == SceneRecord.from_dict(info).pose.to_dict()  # the pose it was made with


def test_framing_figures_count_border_scenes_and_offsets():
    rows = [{"framing": (0.05, 0.01, False, 0.02)}, {"framing": (-0.02, 0.07, True, 0.04)}, {}]
    f = framing_figures(rows)
    assert f["scenes"] == 2 and f["touching_border"] == 1
    assert f["offset_pct_max"] == pytest.approx(7.0) and f["dx_pct_mean"] == pytest.approx(1.5)
    assert framing_figures([{}]) is None


def test_the_real_samples_framing_is_the_recorded_reference(samples_root):
    f = dataset_stats(samples_root)["framing"]
    ref = REAL_JACQUARD["framing"]
    assert f["touching_border"] == 0 == ref["touching_border"]
    for key in ("offset_pct_p50", "offset_pct_p95", "offset_pct_max", "dx_pct_mean", "dy_pct_mean"):
        assert f[key] == pytest.approx(ref[key], abs=0.01), key
    assert FramingConfig().offset_mean[0] * 100 == pytest.approx(f["dx_pct_mean"], abs=0.01)  # their law
