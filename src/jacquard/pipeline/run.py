"""A whole generation run: plan jobs, skip finished scenes, run the rest, record and summarise.

Resume: a scene is finished when its files are all there (``grasps.txt`` is written last) or when the
manifest records it as ``no_grasps``/``failed``, or as ``crashed`` twice (``retry_failed`` redoes
those; see :mod:`jacquard.pipeline.failures`). A ``bug`` stops the run. A scene found on
disk without a manifest record (the run was killed between writing and recording) gets its record
back from its ``scene.json``. Temporary files of unfinished scenes (``atomic_path`` leaves them hidden
when killed mid-write) are deleted before those scenes are redone.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from contextlib import closing
from pathlib import Path

from jacquard.formats.jacquard import SCENE_FILES
from jacquard.generate import GenerateConfig, GenerateSummary, SceneOutcome
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.card import write_card
from jacquard.pipeline.executors import run_jobs
from jacquard.pipeline.failures import BUG, CRASHED, RunStopped, skip_on_resume
from jacquard.pipeline.jobs import SceneJob, parse_shard, plan_jobs
from jacquard.pipeline.manifest import ManifestWriter, read_manifest


def scene_on_disk(out: Path, job: SceneJob) -> Path | None:
    """The scene.json of a completely written scene, else None."""
    folder = out / job.ref.name
    grasps = folder / f"{job.name}_{SCENE_FILES['grasps']}"
    scene = folder / f"{job.name}_{SCENE_FILES['scene']}"
    return scene if grasps.is_file() and scene.is_file() else None


def remove_leftovers(out: Path, job: SceneJob) -> None:
    """Delete the hidden temporary files a killed run left for a scene about to be redone."""
    for leftover in (out / job.ref.name).glob(f".{job.name}_*.tmp"):
        leftover.unlink(missing_ok=True)


def recovered_outcome(job: SceneJob, scene_json: Path) -> SceneOutcome:
    info = json.loads(scene_json.read_text(encoding="utf-8"))
    stats = info.get("stats", {})
    obj = info.get("object", {})
    size = {**(obj.get("size") or {}), "graspable_width_m": obj.get("graspable_width_m")}
    return SceneOutcome(job.ref.name, job.k, "ok", stats.get("rows", len(info.get("grasps", []))),
                        stats.get("positions", 0), {}, stats=stats, size=size)


def generate_dataset(
    spec: str,
    out: str | Path,
    config: GenerateConfig | None = None,
    progress: Callable[[SceneOutcome], None] | None = None,
    *,
    workers: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    shard: str | None = None,
    retry_failed: bool = False,
    on_plan: Callable[[int, int], None] | None = None,
) -> GenerateSummary:
    """Generate (or finish) every scene of ``spec`` into ``out``; see the module docstring."""
    start = time.perf_counter()
    config = config or GenerateConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    refs = resolve_objects(spec, seed=config.seed)
    jobs = plan_jobs(refs, config.scenes_per_object, parse_shard(shard))
    records = read_manifest(out)
    todo: list[SceneJob] = []
    outcomes: list[SceneOutcome] = []
    with ManifestWriter(out) as manifest:
        for job in jobs:
            on_disk = scene_on_disk(out, job)
            rec = records.get(job.name)
            if on_disk is not None:
                done = recovered_outcome(job, on_disk)
                if rec is None or rec["status"] != "ok":
                    manifest.append(done)
                done.skipped = True
                outcomes.append(done)
            elif rec is not None and skip_on_resume(rec, retry_failed):
                outcomes.append(SceneOutcome(job.ref.name, job.k, rec["status"], error=rec.get("error"),
                                             skipped=True, crashes=rec.get("crashes", 0)))
            else:
                remove_leftovers(out, job)
                todo.append(job)
        if on_plan:
            on_plan(len(jobs), len(todo))
        bug = record_outcomes(run_jobs(todo, out, config, executor=executor, workers=workers,
                                       ray_address=ray_address), records, manifest, outcomes, progress)
    write_card(out, spec, config)
    summary = GenerateSummary(outcomes, time.perf_counter() - start)
    if bug is not None:
        raise RunStopped(f"{bug.k}_{bug.object}", bug.error or "", bug.traceback or "", summary)
    return summary


def record_outcomes(results: Iterator[SceneOutcome], records: dict[str, dict], manifest: ManifestWriter,
                    outcomes: list[SceneOutcome], progress: Callable[[SceneOutcome], None] | None
                    ) -> SceneOutcome | None:
    """Record each outcome as it arrives; stop at the first ``bug`` and return it.

    A ``crashed`` scene's count goes on from its earlier records (the manifest's retry counter).
    Stopping closes ``results``, which stops the workers; scenes they were running are redone by
    the next run.
    """
    with closing(results):
        for outcome in results:
            if outcome.status == CRASHED:
                earlier = records.get(f"{outcome.k}_{outcome.object}", {})
                outcome.crashes = earlier.get("crashes", 0) + 1
            manifest.append(outcome)
            outcomes.append(outcome)
            if progress:
                progress(outcome)
            if outcome.status == BUG:
                return outcome
    return None
