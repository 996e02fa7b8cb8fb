"""Resume is safe: other settings are refused before any work, a scene is finished only when every file
its settings ask for exists, a clock's timeout is retried, and written files are readable by others."""

from __future__ import annotations

import json
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest
import trimesh

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.config.objects import DecompositionConfig, ObjectConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate
from jacquard.pipeline.card import CARD, read_card
from jacquard.pipeline.manifest import MANIFEST, read_manifest
from jacquard.pipeline.settings import SettingsMismatch, output_settings, settings_hash
from tests.test_decompose import FAST
from tests.test_generate_sgt import run_cli

SPEC = "builtin:1"
TINY = ["--resolution", "64", "--candidates", "40", "--scenes-per-object", "1", "--workers", "1"]


def tiny_config(**kw) -> GenerateConfig:
    settings = {"resolution": 64, "scenes_per_object": 1, "seed": 0, "render": {"enabled": False},
                "annotation": AnnotationConfig(sampler=SamplerConfig(candidates=40)), **kw}
    return GenerateConfig(**settings)


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Every file and folder under ``root`` (hidden ones too) with its size and mtime in ns."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


@pytest.fixture(scope="module")
def geometry_only(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-scene geometry-only dataset (copied by each test that changes it)."""
    out = tmp_path_factory.mktemp("geometry") / "d"
    summary = generate(SPEC, out, tiny_config())
    assert summary.ok == 1
    return out


def copy_of(dataset: Path, tmp_path: Path) -> Path:
    out = tmp_path / "d"
    shutil.copytree(dataset, out)
    return out


def test_resume_with_other_settings_is_refused_and_writes_nothing(
    geometry_only: Path, tmp_path: Path
) -> None:
    out = copy_of(geometry_only, tmp_path)
    before = snapshot(out)
    r = run_cli("generate", "--no-render", "--objects", SPEC, "--out", str(out), *TINY,
                "--seed", "1", "--candidates", "30")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "seed: 0 → 1" in r.stderr and "annotation.sampler.candidates: 40 → 30" in r.stderr
    assert "resolution" not in r.stderr  # only what differs is listed
    assert snapshot(out) == before  # not a byte, not a manifest line, not the card

    with pytest.raises(SettingsMismatch) as info:
        generate("builtin:2", out, tiny_config(settle={"max_sim_time": 5.0}))
    assert sorted(d.split(":")[0] for d in info.value.differences) == ["objects_spec", "settle.max_sim_time"]
    assert snapshot(out) == before


def test_settings_that_do_not_change_output_resume(geometry_only: Path, tmp_path: Path) -> None:
    """Threads, the shard, the hull cache and the decomposition's time limits are not dataset settings."""
    out = copy_of(geometry_only, tmp_path)
    card = read_card(out)
    other = tiny_config(annotation=AnnotationConfig(sampler=SamplerConfig(candidates=40), threads=2),
                        objects=ObjectConfig(cache_dir=tmp_path / "cache", decomposition=DecompositionConfig(
                            time_limit_s=5.0)))
    assert settings_hash(output_settings(SPEC, other)) == card["settings_hash"]
    summary = generate(SPEC, out, other, shard="0/1")
    assert [s.skipped for s in summary.scenes] == [True]
    assert read_card(out)["settings_hash"] == card["settings_hash"]


def test_more_scenes_per_object_adds_scenes_and_keeps_the_others(geometry_only: Path, tmp_path: Path) -> None:
    out = copy_of(geometry_only, tmp_path)
    first = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name not in (CARD, MANIFEST)}
    summary = generate(SPEC, out, tiny_config(scenes_per_object=2))
    assert sorted((s.k, s.skipped) for s in summary.scenes) == [(0, True), (1, False)]
    assert all(p.read_bytes() == data for p, data in first.items())  # scene 0 untouched
    assert read_card(out)["config"]["scenes_per_object"] == 2
    fresh = tmp_path / "fresh"
    generate(SPEC, fresh, tiny_config(scenes_per_object=2))  # the same as made in one go
    scene_1 = sorted(p.name for p in (out / "builtin-0000-box").glob("1_*"))
    assert scene_1 and all((out / "builtin-0000-box" / n).read_bytes() ==
                           (fresh / "builtin-0000-box" / n).read_bytes() for n in scene_1)
    with pytest.raises(SettingsMismatch, match="scenes_per_object: 2 → 1"):  # fewer: refused
        generate(SPEC, out, tiny_config())


def test_shards_share_one_folder_and_one_card(tmp_path: Path) -> None:
    out = tmp_path / "d"
    config = tiny_config()
    first = generate("builtin:2", out, config, shard="1/3")  # the box (shards split objects by name)
    card = read_card(out)
    second = generate("builtin:2", out, config, shard="2/3")  # the cylinder
    assert len(first.scenes) == len(second.scenes) == 1
    assert {s.object for s in first.scenes} != {s.object for s in second.scenes}
    assert len(read_manifest(out)) == 2
    final = read_card(out)
    expected = settings_hash(output_settings("builtin:2", config))
    assert final["settings_hash"] == card["settings_hash"] == expected
    assert final["counts"]["scenes"] == sum(s.ok for s in (first, second))
    with pytest.raises(SettingsMismatch, match="seed: 0 → 5"):
        generate("builtin:2", out, tiny_config(seed=5), shard="0/3")


def test_card_without_a_settings_hash_is_checked_from_its_config(geometry_only: Path, tmp_path: Path) -> None:
    """A card from before the hash (version 1, settle.max_wall_time in its config) is still checked."""
    out = copy_of(geometry_only, tmp_path)
    card = read_card(out)
    old = {k: v for k, v in card.items() if k not in ("settings", "settings_hash")}
    old["version"] = 1
    old["config"]["settle"]["max_wall_time"] = 30.0
    (out / CARD).write_text(json.dumps(old))
    before = snapshot(out)
    with pytest.raises(SettingsMismatch, match="resolution: 64 → 80"):
        generate(SPEC, out, tiny_config(resolution=80))
    assert snapshot(out) == before
    assert generate(SPEC, out, tiny_config()).scenes[0].skipped
    assert read_card(out)["settings_hash"] == card["settings_hash"]


def test_geometry_only_dataset_is_completed_with_renders(geometry_only: Path, tmp_path: Path) -> None:
    """Rendering switched on renders the existing scenes, keeps their labels, equals a rendered run."""
    out = copy_of(geometry_only, tmp_path)
    (scene,) = JacquardDataset(out)
    labels = {kind: scene.path(kind) for kind in ("grasps", "perfect_depth", "mask", "scene")}
    kept = {kind: (p.read_bytes(), p.stat().st_mtime_ns) for kind, p in labels.items()}
    assert not scene.has("rgb") and not scene.has("stereo_depth")

    rendered = tiny_config(render={"enabled": True})
    summary = generate(SPEC, out, rendered)
    (done,) = summary.scenes
    assert done.status == "ok" and not done.skipped and "render_rgb" in done.seconds, done.error
    assert "annotate" not in done.seconds  # not labelled again
    assert {kind: (p.read_bytes(), p.stat().st_mtime_ns) for kind, p in labels.items()} == kept
    assert scene.has("rgb") and scene.has("stereo_depth")
    assert read_card(out)["settings"]["render"] is not None
    assert generate(SPEC, out, rendered).scenes[0].skipped  # now finished

    direct = tmp_path / "direct"
    generate(SPEC, direct, rendered)
    (reference,) = JacquardDataset(direct)
    assert np.array_equal(scene.rgb, reference.rgb)
    assert np.array_equal(scene.stereo_depth, reference.stereo_depth)
    assert scene.grasps == reference.grasps
    assert read_card(out)["settings_hash"] == read_card(direct)["settings_hash"]


def test_timeout_is_retried_by_every_run_and_counted(tmp_path: Path) -> None:
    """A decomposition past its limit writes nothing, is retried, and succeeds once the limit allows."""
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    a = trimesh.creation.box((1.0, 0.2, 0.2))
    b = trimesh.creation.box((0.2, 0.2, 1.0)).apply_translation((0.4, 0.0, 0.5))
    trimesh.boolean.union([a, b], engine="manifold").export(meshes / "ell.obj")
    out = tmp_path / "d"

    def config(limit: float) -> GenerateConfig:
        return tiny_config(objects=ObjectConfig(
            size_range_m=(0.08, 0.08), cache_dir=tmp_path / "cache",
            decomposition=DecompositionConfig(coacd=FAST, time_limit_s=limit)))

    for run in (1, 2):
        (scene,) = generate(str(meshes), out, config(0.01)).scenes
        assert scene.status == "timeout" and not scene.skipped and "ran past its 0.01 s" in scene.error
        assert read_manifest(out)["0_ell"]["timeouts"] == run
        assert not (out / "ell").exists()  # a clock leaves no result behind
        assert not list((tmp_path / "cache").glob("*"))  # and no marker that would decide the next run
    (scene,) = generate(str(meshes), out, config(60.0)).scenes  # the limit is not a dataset setting
    assert scene.status == "ok" and not scene.skipped
    record = read_manifest(out)["0_ell"]
    assert record["status"] == "ok" and record["timeouts"] == 2
    info = json.loads((out / "ell" / "0_ell_scene.json").read_text())
    assert info["object"]["decomposition"]["method"] == "coacd"  # the fine hulls, not a fallback


def test_generated_files_are_0644(geometry_only: Path) -> None:
    """Under the default umask 022 every file of a dataset (card, manifest and object store too) is
    rw-r--r--, and its folders rwxr-xr-x."""
    umask = os.umask(0)
    os.umask(umask)
    files = [p for p in geometry_only.rglob("*") if p.is_file()]
    stored = [p for p in files if p.relative_to(geometry_only).parts[0] == "objects"]
    assert {p.name for p in geometry_only.iterdir()} >= {CARD, MANIFEST}
    assert len(files) - len(stored) == 6 and stored and not [p for p in files if p.name.startswith(".")]
    modes = {stat.S_IMODE(p.stat().st_mode) for p in files}
    assert modes == {0o666 & ~umask}
    folders = {stat.S_IMODE(p.stat().st_mode) for p in geometry_only.rglob("*") if p.is_dir()}
    assert folders == {0o777 & ~umask}
    if umask == 0o022:
        assert modes == {0o644}
