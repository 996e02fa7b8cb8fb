"""Failure containment: bad input fails its object, a bug stops the run, a dead worker costs its scene.

Faults reach the local pool's spawned workers through ``tests/inject_faults.py`` (see its docstring):
a real SIGSEGV of the worker process, a real TypeError raised inside the worker.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import trimesh

import jacquard.pipeline.worker as worker_module
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.errors import DataError
from jacquard.generate import generate
from jacquard.objects.mesh import ObjectError
from jacquard.pipeline.failures import (
    EXIT_BUG,
    MAX_CRASHES,
    RunStopped,
    crash_reason,
    is_bad_input,
    skip_on_resume,
)
from jacquard.pipeline.manifest import read_manifest

from .test_generate_sgt import small_config
from .test_pipeline import scene_files

INJECT = Path(__file__).with_name("inject_faults.py")
SPEC = "builtin:2"
BOX, CYLINDER = "builtin-0000-box", "builtin-0001-cylinder"
ARGS = ["generate", "--no-render", "--objects", SPEC, "--resolution", "64", "--candidates", "30",
        "--scenes-per-object", "2", "--seed", "0"]


def config():
    """The configuration ``ARGS`` give."""
    return small_config(scenes_per_object=2, resolution=64,
                        annotation=AnnotationConfig(sampler=SamplerConfig(candidates=30)))


def run_with_faults(out: Path, *, segfault: str = "", bug: str = "", sigterm_once: str = "",
                    workers: int = 2) -> subprocess.CompletedProcess:
    """``jacquard generate`` (ARGS) into ``out`` with the named scenes made to crash or raise."""
    env = {**os.environ, "COLUMNS": "300", "JACQUARD_TEST_SEGFAULT": segfault, "JACQUARD_TEST_BUG": bug,
           "JACQUARD_TEST_SIGTERM_ONCE": sigterm_once}
    return subprocess.run([sys.executable, str(INJECT), *ARGS, "--out", str(out), "--workers", str(workers)],
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The same dataset made without any fault, in this process."""
    out = tmp_path_factory.mktemp("contain-ref") / "data"
    summary = generate(SPEC, out, config())
    assert len(summary.scenes) == 4 and summary.ok >= 2
    return out


def test_classification_and_skip_rule():
    assert is_bad_input(ObjectError("a.obj", "empty file")) and is_bad_input(DataError("m.csv", "bad"))
    assert not is_bad_input(TypeError("x")) and not is_bad_input(KeyError("k"))
    assert crash_reason(-signal.SIGSEGV) == "worker process killed by SIGSEGV"
    assert "SIGKILL" in crash_reason(-signal.SIGKILL) and "out of memory" in crash_reason(-signal.SIGKILL)
    assert crash_reason(3) == "worker process exited with code 3"
    assert not skip_on_resume({"status": "crashed", "crashes": 1})  # retried once
    assert skip_on_resume({"status": "crashed", "crashes": MAX_CRASHES})
    assert not skip_on_resume({"status": "crashed", "crashes": MAX_CRASHES}, retry_failed=True)
    assert not skip_on_resume({"status": "bug"})  # redone after the fix
    assert skip_on_resume({"status": "failed"}) and skip_on_resume({"status": "no_grasps"})


def test_segfaulting_worker_costs_one_scene_and_resume_retries_it_once(reference, tmp_path):
    out = tmp_path / "crash"
    victim = f"0_{BOX}"
    first = run_with_faults(out, segfault=victim)
    assert first.returncode == 2, first.stdout + first.stderr  # some scenes failed, none stopped the run
    records = read_manifest(out)
    assert set(records) == set(read_manifest(reference))  # every other scene was run, after the crash
    assert records[victim]["status"] == "crashed" and records[victim]["crashes"] == 1
    assert "killed by SIGSEGV" in records[victim]["error"], records[victim]
    assert "1 will be retried by the next run" in first.stdout
    expected = {k: v for k, v in scene_files(reference).items() if not Path(k).name.startswith(victim)}
    assert scene_files(out) == expected  # the others are written, identical to a run without crash

    second = run_with_faults(out, segfault=victim)  # resume: the crashed scene is retried once...
    assert second.returncode == 2, second.stdout + second.stderr
    assert read_manifest(out)[victim]["crashes"] == 2

    third = generate(SPEC, out, config())  # ... then skipped, even though it would work now
    by_name = {f"{s.k}_{s.object}": s for s in third.scenes}
    assert all(s.skipped for s in third.scenes)
    assert by_name[victim].status == "crashed" and by_name[victim].crashes == 2

    generate(SPEC, out, config(), retry_failed=True)  # asked for: done, and like the reference
    assert read_manifest(out)[victim]["status"] == read_manifest(reference)[victim]["status"]
    assert scene_files(out) == scene_files(reference)


def test_with_one_worker_too_a_segfault_costs_only_its_scene(reference, tmp_path):
    out = tmp_path / "crash-one"
    victim = f"1_{BOX}"
    r = run_with_faults(out, segfault=victim, workers=1)
    assert r.returncode == 2, r.stdout + r.stderr
    records = read_manifest(out)
    assert set(records) == set(read_manifest(reference))
    assert records[victim]["status"] == "crashed" and "killed by SIGSEGV" in records[victim]["error"]
    expected = {k: v for k, v in scene_files(reference).items() if not Path(k).name.startswith(victim)}
    assert scene_files(out) == expected


@pytest.mark.slow
def test_worker_stopped_by_sigterm_is_not_a_crash(reference, tmp_path):
    out = tmp_path / "term"
    marker = tmp_path / "terminated-once"
    r = run_with_faults(out, sigterm_once=f"1_{BOX}:{marker}")
    assert marker.exists()  # the worker running that scene was sent SIGTERM
    assert r.returncode in (0, 2), r.stdout + r.stderr
    records = read_manifest(out)
    assert not [rec for rec in records.values() if rec["status"] == "crashed"]  # redone, not charged
    assert scene_files(out) == scene_files(reference)


def test_bug_in_process_stops_the_run_with_traceback_keeping_finished_scenes(reference, tmp_path,
                                                                              monkeypatch):
    out = tmp_path / "bug"
    real = worker_module.generate_scene
    victim = f"0_{CYLINDER}"  # the third job: two scenes finish before it, one is never started

    def buggy(obj, k, out_, cfg):
        if f"{k}_{obj.name}" == victim:
            return len(None)  # a TypeError, as a programming error would raise
        return real(obj, k, out_, cfg)

    monkeypatch.setattr(worker_module, "generate_scene", buggy)
    with pytest.raises(RunStopped) as stopped:
        generate(SPEC, out, config())
    stop = stopped.value
    assert stop.scene == victim and "TypeError" in stop.error
    assert "Traceback" in stop.traceback and "len(None)" in stop.traceback
    records = read_manifest(out)
    assert set(records) == {f"0_{BOX}", f"1_{BOX}", victim}  # stopped: the fourth never ran
    assert records[victim]["status"] == "bug" and "len(None)" in records[victim]["traceback"]
    assert [f"{s.k}_{s.object}" for s in stop.summary.scenes] == [f"0_{BOX}", f"1_{BOX}", victim]
    kept = scene_files(out)
    assert kept and all(Path(k).parts[0] == BOX for k in kept)

    monkeypatch.setattr(worker_module, "generate_scene", real)  # the fix: resume finishes the rest
    again = generate(SPEC, out, config())
    assert sorted(f"{s.k}_{s.object}" for s in again.ran) == sorted([victim, f"1_{CYLINDER}"])
    assert scene_files(out) == scene_files(reference)


def test_bug_in_pool_worker_stops_the_cli_with_traceback(reference, tmp_path):
    out = tmp_path / "bug-pool"
    victim = f"1_{CYLINDER}"  # the last job: starts only after one of the first two finished
    r = run_with_faults(out, bug=victim)
    assert r.returncode == EXIT_BUG, r.stdout + r.stderr
    assert "Traceback (most recent call last)" in r.stderr
    assert f"TypeError: injected bug in scene {victim}" in r.stderr
    assert f"bug: scene {victim}" in r.stderr and "the same command resumes" in r.stderr
    records = read_manifest(out)
    assert records[victim]["status"] == "bug" and "inject_faults.py" in records[victim]["traceback"]
    finished = {name for name, rec in records.items() if rec["status"] == "ok"}
    assert finished, records  # a scene that finished before the bug stays, with its files
    ref_files = scene_files(reference)
    kept = scene_files(out)
    assert kept and all(ref_files[k] == v for k, v in kept.items())
    assert json.loads((out / "dataset.json").read_text())["counts"]["scenes_by_status"]["bug"] == 1

    resumed = run_with_faults(out)  # fixed: the bug scene is redone, not skipped
    assert resumed.returncode in (0, 2), resumed.stdout + resumed.stderr
    assert read_manifest(out)[victim]["status"] == read_manifest(reference)[victim]["status"]
    assert scene_files(out) == ref_files


def test_broken_mesh_fails_only_its_object_naming_the_file(tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    trimesh.creation.box((0.06, 0.05, 0.04)).export(folder / "good.stl")
    broken = folder / "broken.ply"
    broken.write_text("this is not a mesh\n")
    summary = generate(str(folder), tmp_path / "out", small_config(resolution=64, annotation=AnnotationConfig(
        sampler=SamplerConfig(candidates=30))))  # no RunStopped: bad input is not a bug
    status = {s.object: s for s in summary.scenes}
    assert status["broken"].status == "failed" and str(broken) in status["broken"].error
    assert status["broken"].traceback is None
    assert status["good"].status != "failed"
    record = read_manifest(tmp_path / "out")["0_broken"]
    assert record["status"] == "failed" and skip_on_resume(record)
