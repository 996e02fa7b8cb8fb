"""Scenes of several objects: drawn, settled together, labelled by the same trials, written and judged."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import ClutterConfig, GenerateConfig
from jacquard.errors import DataError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.jobs import CLUTTER_FOLDER, clutter_objects, plan_jobs
from jacquard.pipeline.settings import output_settings
from jacquard.scene import SceneRecord
from jacquard.sgt.predictions import Prediction
from jacquard.sgt.report import evaluate_sgt
from tests.conftest import peer_load

OBJECTS = "builtin:4"


def clutter_config(**kw) -> GenerateConfig:
    return GenerateConfig(resolution=128, scenes_per_object=1, seed=0, render={"enabled": False},
                          annotation=AnnotationConfig(sampler=SamplerConfig(candidates=60)),
                          clutter=ClutterConfig(objects_per_scene=3), **kw)


@pytest.fixture(scope="module")
def cluttered(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("clutter") / "data"
    summary = generate(OBJECTS, out, clutter_config())
    assert summary.ok >= 3, [(s.k, s.status, s.error) for s in summary.scenes]
    return out


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted((root / CLUTTER_FOLDER).iterdir())}


def test_objects_per_scene_parses_a_count_or_a_range_and_refuses_nonsense():
    assert ClutterConfig(objects_per_scene="3").objects_per_scene == (3, 3)
    assert ClutterConfig(objects_per_scene="2-5").objects_per_scene == (2, 5)
    assert not ClutterConfig().enabled and ClutterConfig(objects_per_scene=2).enabled
    for bad in ("0", "5-2", "a", "1-2-3"):
        with pytest.raises(ValueError, match="objects per scene"):
            ClutterConfig(objects_per_scene=bad)
    with pytest.raises(DataError, match="objects per scene"):
        GenerateConfig.load(None, {"clutter": {"objects_per_scene": "three"}})


def test_one_object_per_scene_keeps_the_settings_of_datasets_made_before_clutter():
    assert "clutter" not in output_settings("builtin", GenerateConfig())
    assert output_settings("builtin", clutter_config())["clutter"]["objects_per_scene"] == [3, 3]
    # Sleeping only changes models of several objects: one-object settings are as they always were.
    assert "sleep" not in output_settings("builtin", GenerateConfig())["physics"]
    assert output_settings("builtin", clutter_config())["physics"]["sleep"] is True
    # So are openings measured per object (only clutter has neighbours to tell apart).
    def opening(config: GenerateConfig) -> dict:
        return output_settings("builtin", config)["annotation"]["sampler"]["opening"]
    assert "clutter_width" not in opening(GenerateConfig())
    assert opening(clutter_config())["clutter_width"] == "object"
    assert "dedup_within" not in output_settings("builtin", GenerateConfig())["annotation"]


def test_scene_objects_are_drawn_by_the_scene_seed_without_repetition():
    refs = resolve_objects("builtin:6", seed=0)
    config = ClutterConfig(objects_per_scene="2-4")
    draws = [clutter_objects(refs, k, 0, config) for k in range(20)]
    assert draws == [clutter_objects(refs, k, 0, config) for k in range(20)]
    assert all(2 <= len(d) <= 4 and len({r.name for r in d}) == len(d) for d in draws)
    assert {len(d) for d in draws} == {2, 3, 4}
    jobs = plan_jobs(refs, 2, clutter=config)
    assert [j.k for j in jobs] == list(range(12)) and {j.folder for j in jobs} == {CLUTTER_FOLDER}
    shards = [plan_jobs(refs, 2, (i, 3), clutter=config) for i in range(3)]
    assert sorted(j.name for s in shards for j in s) == sorted(j.name for j in jobs)
    assert [j.refs for j in jobs] == [tuple(clutter_objects(refs, j.k, 0, config)) for j in jobs]


def test_a_cluttered_scene_is_written_with_its_objects_instances_and_the_object_each_grasp_lifted(cluttered):
    scenes = list(JacquardDataset(cluttered))
    assert scenes and all(s.obj_id == CLUTTER_FOLDER for s in scenes)
    hashes = set()
    for s in scenes:
        info = s.scene_info
        record = SceneRecord.from_dict(info)
        assert info["version"] == 3 and "object" not in info and record.clutter
        assert [o["id"] for o in info["objects"]] == [1, 2, 3]
        instances = s.instances
        assert instances.dtype == np.uint16 and set(np.unique(instances)) <= {0, 1, 2, 3}
        assert np.array_equal(instances > 0, s.mask)  # the mask is the union of the objects
        lifted = [g["object"] for g in info["grasps"]]
        assert len(lifted) == len(s.grasps) and set(lifted) <= {1, 2, 3}
        stats = info["stats"]
        assert sum(stats["positions_by_object"]) == stats["positions"]
        assert sum(stats["rows_by_object"]) == len(s.grasps)
        assert [lifted.count(i + 1) for i in range(3)] == stats["rows_by_object"]
        drops = info["settling"]["drops"]
        assert len(drops) == len(info["settling"]["stages"]) == 3 and info["settling"]["redraws"] >= 0
        hashes |= {o["object"]["hull_hash"] for o in info["objects"]}
    stored = {p.parent.name for p in (cluttered / "objects").rglob("*") if p.is_file()}
    assert len(stored) == len(hashes)  # every object of the dataset stored once


def test_peers_loaders_read_a_cluttered_dataset(cluttered):
    loaded = peer_load(cluttered)
    assert len(loaded) == len(list(JacquardDataset(cluttered)))
    for item in loaded:
        assert item["perfect_depth.tiff"] is not None and item["mask.png"] is not None
        assert item["grasps"] and all(len(g) == 5 for g in item["grasps"])


def test_a_cluttered_scene_is_the_same_on_any_number_of_workers(cluttered, tmp_path):
    again = tmp_path / "again"
    generate(OBJECTS, again, clutter_config(), workers=2)
    assert files(again) == files(cluttered)


def test_sgt_rebuilds_every_object_of_a_moved_cluttered_dataset_and_names_the_one_lifted(cluttered, tmp_path):
    moved = tmp_path / "moved"
    shutil.copytree(cluttered, moved)
    predictions, lifted = [], []
    for s in JacquardDataset(moved):
        records = s.scene_info["grasps"]
        for g, rec in zip(s.grasps, records, strict=True):
            predictions.append(Prediction(s.name, g, len(predictions)))
            lifted.append(rec["object"])
    report = evaluate_sgt(moved, predictions)
    assert [o.success for o in report.outcomes] == [True] * len(predictions)
    assert [o.object for o in report.outcomes] == lifted
    out = tmp_path / "outcomes.csv"
    report.write_csv(out)
    rows = out.read_text().splitlines()
    assert rows[0].endswith(",object") and rows[1].split(",")[-1] == str(lifted[0])


def test_a_scene_record_of_clutter_must_number_its_objects(cluttered):
    scene = next(iter(JacquardDataset(cluttered)))
    info = json.loads(json.dumps(scene.scene_info))
    info["objects"][0]["id"] = 7
    with pytest.raises(DataError, match="ids 1, 2"):
        SceneRecord.from_dict(info)


def test_the_service_judges_a_cluttered_scene_with_every_object(cluttered, tmp_path):
    from fastapi.testclient import TestClient

    from jacquard.service.app import create_app
    from jacquard.service.settings import ServiceSettings
    from tests.service_helpers import LOOPBACK, wait_until_done

    scene = next(iter(JacquardDataset(cluttered)))
    labels = scene.grasps[:20]
    lifted = [r["object"] for r in scene.scene_info["grasps"][:20]]
    settings = ServiceSettings(dataset=cluttered, db=tmp_path / "jobs.sqlite", workers=1)
    text = "".join(f"{scene.name}\n{';'.join(repr(v) for v in g.as_tuple())}\n" for g in labels)
    with TestClient(create_app(settings), base_url=LOOPBACK) as client:
        r = client.post("/api/v1/trials", json={"scene": scene.name,
                                                "grasps": [list(g.as_tuple()) for g in labels]})
        # A stored submission keeps the object each outcome lifted, as /trials answers it.
        posted = client.post("/api/v1/submissions", files={"file": ("out.txt", text)},
                             data={"format": "jacquard", "resolution": str(scene.mask.shape[1])})
        assert posted.status_code == 202, posted.text
        sid = posted.json()["id"]
        assert wait_until_done(client.get, sid)["status"] == "done"
        stored = client.get(f"/api/v1/submissions/{sid}/outcomes", params={"limit": 100}).json()
    assert r.status_code == 200, r.text
    outcomes = r.json()["outcomes"]
    assert [o["success"] for o in outcomes] == [True] * len(labels)
    assert [o["object"] for o in outcomes] == lifted
    assert [(o["success"], o["object"]) for o in stored["outcomes"]] == [(True, i) for i in lifted]


def test_a_cluttered_geometry_only_dataset_is_rendered_in_place_with_every_object(cluttered, tmp_path):
    rendered = tmp_path / "rendered"
    shutil.copytree(cluttered, rendered)
    before = files(rendered)
    config = clutter_config().model_copy(update={"render": GenerateConfig().render.model_copy(
        update={"blender": GenerateConfig().render.blender.model_copy(update={"samples": 2})})})
    summary = generate(OBJECTS, rendered, config)
    assert summary.ok == len(list(JacquardDataset(cluttered)))
    assert all(s.skipped for s in summary.failed)  # no new failure
    after = files(rendered)
    assert {k: v for k, v in after.items() if k in before} == before  # labels, depth, masks kept
    for s in JacquardDataset(rendered):
        rgb, instances = s.rgb.astype(float), s.instances
        assert s.stereo_depth.shape == instances.shape
        table = rgb[instances == 0].mean(axis=0)
        for i in np.unique(instances[instances > 0]):  # every object drawn where it lies
            assert np.abs(rgb[instances == i].mean(axis=0) - table).max() > 3, (s.name, i)


def test_jacquard_stats_and_upgrade_read_a_cluttered_dataset(cluttered, tmp_path):
    from jacquard.stats import dataset_stats
    from jacquard.upgrade import upgrade_dataset

    scenes = len(list(JacquardDataset(cluttered)))
    copy = tmp_path / "copy"
    shutil.copytree(cluttered, copy)
    before = files(copy)
    report = upgrade_dataset(copy)
    assert (report.current, report.upgraded, report.failed) == (scenes, 0, {}) and files(copy) == before
    assert dataset_stats(copy)["scenes"] == scenes


def test_the_clutter_baseline_grasps_the_largest_object(cluttered):
    from jacquard.learn.baseline import largest_object
    from jacquard.learn.evaluate import EvalData

    instances = np.array([[0, 1, 2], [2, 2, 1], [0, 3, 2]], np.uint16)
    assert largest_object(instances).tolist() == (instances == 2).tolist()
    assert not largest_object(np.zeros((2, 2), np.uint16)).any()
    data = EvalData(cluttered)
    for s in JacquardDataset(cluttered):
        ids, counts = np.unique(s.instances[s.instances > 0], return_counts=True)
        assert np.array_equal(data.truth(s.name).mask, s.instances == ids[np.argmax(counts)])
    # Training's held-out baseline reads the same object (its mask cropped and resized to the input).
    from jacquard.learn.data import GraspDataset, list_images, resize_mask, square_crop

    refs = list_images(cluttered, "jacquard")
    samples = GraspDataset(refs, input_kind="depth", size=64)
    for i, ref in enumerate(refs):
        scene = JacquardDataset(cluttered).scene(ref.name)
        largest = resize_mask(largest_object(scene.instances), square_crop(scene.mask.shape), 64)
        assert np.array_equal(samples[i].mask, largest)
        assert samples[i].mask.sum() < resize_mask(scene.mask, square_crop(scene.mask.shape), 64).sum()


def test_training_reads_a_cluttered_dataset_split_by_image(cluttered, tmp_path):
    from tests.test_generate_sgt import run_cli

    args = ["train", "--data", str(cluttered), "--iterations", "2", "--batch", "2", "--input-size", "64",
            "--input", "depth", "--folds", "2"]
    refused = run_cli(*args, "--out", str(tmp_path / "by-object"))
    assert refused.returncode == 1 and "--split image" in refused.stdout + refused.stderr
    ran = run_cli(*args, "--split", "image", "--out", str(tmp_path / "run"))
    assert ran.returncode == 0, ran.stdout + ran.stderr
    assert (tmp_path / "run" / "checkpoint.pt").is_file()
