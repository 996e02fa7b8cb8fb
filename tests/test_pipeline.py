"""Generation at scale: executors, shards, resume, kill safety, manifest and card."""

import json
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.formats.jacquard import JacquardDataset, write_scene
from jacquard.generate import generate
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.card import read_card
from jacquard.pipeline.jobs import parse_shard, plan_jobs, shard_of
from jacquard.pipeline.manifest import read_manifest
from jacquard.pipeline.worker import cores_per_worker, with_render_threads

from .test_generate_sgt import small_config

SPEC = "builtin:3"
ARGS = ["--no-render", "--objects", SPEC, "--resolution", "64", "--candidates", "30",
        "--scenes-per-object", "2", "--seed", "0"]


def same_as_cli():
    return small_config(scenes_per_object=2, resolution=64,
                        annotation=AnnotationConfig(sampler=SamplerConfig(candidates=30)))


def scene_files(root: Path) -> dict[str, bytes]:
    """Every scene file under ``root`` (not the manifest or the card, which hold timings)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.glob("*/*")) if p.is_file()}


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "300"}
    return subprocess.run([sys.executable, "-m", "jacquard.cli", *args], capture_output=True, text=True,
                          env=env, **kw)


def expected_exit(root: Path, shard: tuple[int, int] = (0, 1)) -> int:
    """The exit code a generation of ``root`` (or of one ``shard`` of it) must end with, from its
    manifest: 0 if every scene of the shard's objects got grasps, 2 if some did, 1 if none did."""
    i, n = shard
    statuses = [r["status"] for r in read_manifest(root).values() if shard_of(r["object"], n) == i]
    if all(s == "ok" for s in statuses):
        return 0
    return 2 if "ok" in statuses else 1


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "data"
    r = cli("generate", *ARGS, "--out", str(out))
    assert r.returncode == expected_exit(out) and read_manifest(out), r.stdout + r.stderr
    return out


def test_reference_has_scenes_manifest_and_card(reference):
    files = scene_files(reference)
    assert any(k.endswith("_grasps.txt") for k in files)
    records = read_manifest(reference)
    assert len(records) == 6
    assert {r["status"] for r in records.values()} <= {"ok", "no_grasps"}
    ok = [r for r in records.values() if r["status"] == "ok"]
    assert ok
    assert all(set(r["seconds"]) >= {"settle", "raycast", "annotate", "write"} for r in ok)
    card = read_card(reference)
    assert card["counts"]["scenes"] == len(ok) == len(JacquardDataset(reference))
    assert card["config"]["resolution"] == 64 and card["camera"]["width"] == 64
    assert card["versions"]["mujoco"].startswith("4.0")
    assert card["machine"]["cpu"] != "unknown" and card["machine"]["machine"] == platform.machine()
    r = cli("stats", str(reference), "--json")
    stats = json.loads(r.stdout)
    assert stats["manifest"]["scenes_by_status"]["ok"] == len(ok)
    assert stats["card"]["objects"] == SPEC


def test_same_dataset_with_two_workers(reference, tmp_path):
    out = tmp_path / "w2"
    r = cli("generate", *ARGS, "--out", str(out), "--workers", "2")
    assert r.returncode == expected_exit(reference), r.stderr
    assert scene_files(out) == scene_files(reference)


def test_same_dataset_from_three_shards(reference, tmp_path):
    out = tmp_path / "shards"
    assert len({shard_of(r["object"], 3) for r in read_manifest(reference).values()}) > 1  # a real split
    for shard in ("0/3", "1/3", "2/3"):
        r = cli("generate", *ARGS, "--out", str(out), "--shard", shard)
        assert r.returncode == expected_exit(reference, parse_shard(shard)), r.stderr  # its own scenes
    assert scene_files(out) == scene_files(reference)
    assert len(read_manifest(out)) == 6


@pytest.mark.slow
def test_same_dataset_on_ray(reference, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    r = cli("generate", *ARGS, "--out", str(out), "--executor", "ray", "--workers", "2")
    assert r.returncode == expected_exit(reference), r.stdout + r.stderr
    assert scene_files(out) == scene_files(reference)


def test_resume_skips_finished_scenes(reference, tmp_path):
    out = tmp_path / "resume"
    first = generate(SPEC, out, same_as_cli())
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("*/*")}
    again = generate(SPEC, out, same_as_cli())
    assert all(s.skipped for s in again.scenes) and len(again.scenes) == len(first.scenes)
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/*")} == mtimes
    assert again.ok == first.ok


def test_half_written_scene_is_invisible_and_redone(reference, tmp_path):
    out = tmp_path / "half"
    generate(SPEC, out, same_as_cli())
    victim = next(iter(JacquardDataset(out)))
    victim.path("grasps").unlink()  # as if killed before the last rename
    leftover = victim.path("grasps").parent / f".{victim.name}_grasps.txt.k1ll3d.tmp"
    leftover.write_text("half a line")  # what atomic_path leaves when killed mid-write
    (out / "manifest.jsonl").unlink()
    assert victim.name not in [s.name for s in JacquardDataset(out)]
    summary = generate(SPEC, out, same_as_cli())
    redone = [s for s in summary.scenes if not s.skipped]
    assert [f"{s.k}_{s.object}" for s in redone if s.status == "ok"] == [victim.name]
    assert len(read_manifest(out)) == 6  # records of scenes found on disk were recovered
    assert not leftover.exists()
    assert scene_files(out) == scene_files(reference)


def _kill_when(proc: subprocess.Popen, manifest: Path, records: int, timeout: float = 120) -> int:
    """SIGKILL the run once the manifest holds ``records`` lines; the lines it held then."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        if manifest.is_file() and manifest.read_text().count("\n") >= records:
            break
        assert proc.poll() is None, "the run ended before it could be killed"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    return manifest.read_text().count("\n") if manifest.is_file() else 0


def test_sigkill_twice_then_resume_equals_uninterrupted(reference, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "jacquard.cli", "generate", *ARGS, "--out", str(out), "--workers", "2"]
    for records in (1, 3):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        assert _kill_when(proc, out / "manifest.jsonl", records) < 6  # killed with work left
    r = cli("generate", *ARGS, "--out", str(out))
    assert r.returncode == expected_exit(reference), r.stderr
    assert scene_files(out) == scene_files(reference)
    assert len(JacquardDataset(out)) == len(JacquardDataset(reference))


def test_shards_split_objects_deterministically():
    refs = resolve_objects("builtin:20")
    jobs = [plan_jobs(refs, 2, (i, 3)) for i in range(3)]
    names = [j.name for part in jobs for j in part]
    assert sorted(names) == sorted(j.name for j in plan_jobs(refs, 2))
    assert len(set(names)) == len(names)
    for part in jobs:  # all scenes of an object in one shard
        objs = {j.ref.name for j in part}
        assert all(shard_of(o, 3) == jobs.index(part) for o in objs)
    assert parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "a/b", "1"):
        with pytest.raises(ValueError, match=f"shard.*{bad!r}"):
            parse_shard(bad)


def test_visible_scene_needs_grasps_file(tmp_path):
    write_scene(tmp_path, "obj", 0, mask=np.array([[0, 1]]), scene_info={"x": 1})
    assert len(JacquardDataset(tmp_path)) == 0


def test_workers_share_the_cores_without_changing_the_configuration() -> None:
    config = small_config()
    assert cores_per_worker(1) == (os.cpu_count() or 1)
    assert cores_per_worker(10 * (os.cpu_count() or 1)) == 1
    threaded = with_render_threads(config, 3)
    assert threaded.render.blender.threads == 3
    assert threaded.model_dump(exclude={"render"}) == config.model_dump(exclude={"render"})
    assert config.render.blender.threads == 0  # the original is untouched
    named = with_render_threads(threaded, 1)  # a count the user set is kept
    assert named.render.blender.threads == 3


def test_an_object_is_prepared_once_per_worker_and_its_stage_says_so(tmp_path):
    """The first scene of an object in a worker pays its preparation (``prepare``) and store entry
    (``store``); later scenes of it reuse both, so a benchmark can share them among an object's
    scenes instead of charging every scene."""
    from jacquard.pipeline.jobs import SceneJob
    from jacquard.pipeline.worker import Worker

    ref = resolve_objects("builtin:1")[0]
    worker = Worker(tmp_path / "data", same_as_cli(), cores=1)
    first, second = (worker.run(SceneJob(ref, k)) for k in (0, 1))
    assert first.status == second.status == "ok", (first.error, second.error)
    assert first.seconds["prepare"] > 0 and "prepare" not in second.seconds
    assert first.seconds["store"] > second.seconds["store"]  # the second finds its entry written
    assert first.cpu_seconds > first.seconds["prepare"]
