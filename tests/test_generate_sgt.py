"""End to end on the built-in objects: geometry-only generation, determinism, SGT self-consistency."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.errors import DataError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate
from jacquard.grasp import Grasp
from jacquard.scene import SceneRecord
from jacquard.seeds import derive_seed
from jacquard.sgt.predictions import Prediction
from jacquard.sgt.report import evaluate_sgt

SMALL = ["--resolution", "128", "--candidates", "60", "--scenes-per-object", "1", "--seed", "0"]


def small_config(**kw) -> GenerateConfig:
    settings = {"resolution": 128, "scenes_per_object": 1, "seed": 0, "render": {"enabled": False},
                "annotation": AnnotationConfig(sampler=SamplerConfig(candidates=60)), **kw}
    return GenerateConfig(**settings)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "300"}  # rich wraps long paths in narrow terminals
    return subprocess.run([sys.executable, "-m", "jacquard.cli", *args], capture_output=True, text=True,
                          env=env)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "data"
    r = run_cli("generate", "--no-render", "--objects", "builtin:1", "--out", str(out), *SMALL)
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def test_geometry_only_dataset_layout(dataset):
    ds = JacquardDataset(dataset)
    scenes = list(ds)
    assert [s.name for s in scenes] == ["0_builtin-0000-box"]
    s = scenes[0]
    assert s.has("perfect_depth") and s.has("mask") and s.has("grasps") and s.has("scene")
    assert not s.has("rgb") and not s.has("stereo_depth")
    assert s.perfect_depth.shape == (128, 128) and s.mask.any()
    assert len(s.grasps) > 0
    record = SceneRecord.from_dict(s.scene_info)
    assert len(record.grasps) == len(s.grasps)  # one 3D pose per row
    assert record.object["hull_hash"] and record.versions["mujoco"].startswith("4.0")


def test_a_scene_record_without_the_islands_setting_is_read_with_islands_on(dataset):
    """Records written before ``physics.islands`` existed ran with islands: SGT rebuilds them so."""
    info = next(iter(JacquardDataset(dataset))).scene_info
    assert info["physics"]["islands"] is False  # written by this version, with its default
    older = json.loads(json.dumps(info))
    del older["physics"]["islands"]
    assert SceneRecord.from_dict(older).physics.islands is True
    assert SceneRecord.from_dict(info).physics.islands is False


def test_rows_are_in_jacquard_order(dataset):
    s = next(iter(JacquardDataset(dataset)))
    record = SceneRecord.from_dict(s.scene_info)
    f = record.camera.intrinsics.fx
    for group in s.grasp_groups:
        z = s.perfect_depth[round(group.y), round(group.x)]
        sizes = [round(j * z / f, 4) for j in group.jaws]
        assert sizes[0] == 0.02  # the first row of a position is the 2 cm jaw
        assert sizes[1:] == sorted(sizes[1:]) and 0.02 not in sizes[1:]
        assert set(sizes) <= {0.01, 0.02, 0.03, 0.04, 0.06}


def test_cli_output_is_deterministic_across_processes(dataset, tmp_path):
    again = tmp_path / "again"
    r = run_cli("generate", "--no-render", "--objects", "builtin:1", "--out", str(again), *SMALL)
    assert r.returncode == 0, r.stderr
    for suffix in ("grasps.txt", "scene.json", "mask.png", "perfect_depth.tiff"):
        a = dataset / "builtin-0000-box" / f"0_builtin-0000-box_{suffix}"
        b = again / "builtin-0000-box" / f"0_builtin-0000-box_{suffix}"
        assert a.read_bytes() == b.read_bytes(), suffix


def test_sgt_reproduces_every_written_grasp_in_a_fresh_process(dataset, tmp_path):
    s = next(iter(JacquardDataset(dataset)))
    preds = tmp_path / "preds.txt"
    # The peers' --jacquard-output format, at full precision.
    preds.write_text("".join(f"{s.name}\n{';'.join(repr(v) for v in g.as_tuple())}\n" for g in s.grasps))
    out = tmp_path / "outcomes.csv"
    r = run_cli("sgt", "--dataset", str(dataset), "--predictions", str(preds), "--json", "--out", str(out),
                "--resolution-of-predictions", "128")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["trials"] == len(s.grasps)
    assert report["success_rate"] == 1.0
    assert len(out.read_text().splitlines()) == len(s.grasps) + 1


def test_sgt_random_rectangles_mostly_fail_off_image_fails_unknown_scene_is_unjudged(dataset):
    s = next(iter(JacquardDataset(dataset)))
    rng = np.random.default_rng(0)
    preds = [Prediction(s.name, Grasp(*rng.uniform([0, 0, -90, 5, 3], [127, 127, 90, 20, 8])), i)
             for i in range(20)]
    preds.append(Prediction("0_nosuchobject", Grasp(10, 10, 0, 10, 5), 20))
    preds.append(Prediction(s.name, Grasp(500, 10, 0, 10, 5), 21))  # outside the image
    report = evaluate_sgt(dataset, preds)
    assert (report.trials, report.unjudged) == (21, 1)
    assert report.success_rate < 0.3
    assert report.outcomes[20].reason == "unknown_scene" and not report.outcomes[20].judged
    assert report.outcomes[21].reason == "no_surface" and report.outcomes[21].judged


def test_scene_record_detects_changed_geometry(dataset):
    s = next(iter(JacquardDataset(dataset)))
    d = s.scene_info
    d["object"]["hull_hash"] = "0" * 64
    with pytest.raises(DataError, match="hash differs"):
        SceneRecord.from_dict(d).rebuild_object(dataset)
    with pytest.raises(DataError, match="schema version"):
        SceneRecord.from_dict({**s.scene_info, "version": 99})


def test_broken_meshes_fail_alone(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(meshes / "good.stl")
    # Not watertight (one face of 320 missing) but fine: mass properties come from its hull.
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    trimesh.Trimesh(sphere.vertices, sphere.faces[1:], process=False).export(meshes / "open.obj")
    (meshes / "empty.obj").write_text("")
    (meshes / "garbage.ply").write_bytes(b"ply\nformat nonsense\n")
    (meshes / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\n"
                                    "f 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    (meshes / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n")
    trimesh.creation.box((1e-9, 1e-9, 1e-9)).export(meshes / "tiny.stl")
    out = tmp_path / "data"
    cfg = small_config(objects={"size_range_m": (0.06, 0.06)})
    summary = generate(str(meshes), out, cfg)
    status = {s.object: s.status for s in summary.scenes}
    assert status.pop("good") == "ok"
    assert status.pop("open") in ("ok", "no_grasps")
    assert status == dict.fromkeys(("empty", "garbage", "nan", "flat", "tiny"), "failed")
    for s in summary.failed:
        if s.status == "failed":
            assert str(meshes / s.object) in s.error, s.error
    assert "0_good" in [sc.name for sc in JacquardDataset(out)]


def test_settling_time_limit_fails_the_scene_only(tmp_path):
    cfg = small_config(settle={"max_sim_time": 0.01}, scenes_per_object=2)
    summary = generate("builtin:1", tmp_path / "d", cfg)
    assert [s.status for s in summary.scenes] == ["failed", "failed"]
    assert all("did not come to rest" in s.error for s in summary.scenes)


def test_cli_exit_code_reports_partial_failure(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.03)).export(meshes / "good.stl")
    (meshes / "broken.stl").write_bytes(b"solid x\nfacet normal nan\n")
    config = tmp_path / "small.toml"
    config.write_text("[objects]\nsize_range_m = [0.06, 0.06]\n")
    r = run_cli("generate", "--no-render", "--objects", str(meshes), "--out", str(tmp_path / "d"), *SMALL,
                "--config", str(config))
    assert r.returncode == 2, r.stdout + r.stderr
    assert "broken.stl" in r.stdout and "1 failed scenes" in r.stdout


def test_config_file_and_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("seed = 3\nresolution = 256\n[gripper]\ngrip_force = 15.0\n"
                 "[annotation.sampler]\ncandidates = 9\n")
    overrides = {"seed": None, "resolution": 128, "annotation": {"sampler": {"candidates": None}}}
    c = GenerateConfig.load(f, overrides)
    assert (c.seed, c.resolution, c.gripper.grip_force, c.annotation.sampler.candidates) == (3, 128, 15.0, 9)
    f.write_text("[gripper]\ngrip_farce = 1\n")
    with pytest.raises(DataError, match=r"gripper\.grip_farce"):
        GenerateConfig.load(f)


def test_derive_seed_is_stable():
    # The same in a fresh process with another string-hash seed: nothing rests on Python's hash().
    code = "from jacquard.seeds import derive_seed; print(derive_seed(0, 'a', 1))"
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={**os.environ, "PYTHONHASHSEED": "12345"})
    assert int(fresh.stdout) == derive_seed(0, "a", 1)
    assert len({derive_seed(0, "a", 1), derive_seed(0, "a", 2), derive_seed(1, "a", 1)}) == 3
    assert derive_seed(3, "builtin-0000-box", 0, "settle") == 2418055993053915405
