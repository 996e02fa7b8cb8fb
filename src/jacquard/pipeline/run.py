"""A whole generation run: check settings, plan jobs, skip finished scenes, run the rest, record.

Before any work the run checks the folder's ``dataset.json`` (:func:`jacquard.pipeline.card.claim_dataset`):
a dataset made with other settings is refused with the list of differences, and nothing is written.

Resume: a scene is finished when every file its settings ask for is there (:func:`required_files`:
with rendering on, RGB and stereo depth too) or when the manifest records it as
``no_grasps``/``failed``, or as ``crashed`` twice (``retry_failed`` redoes those; see
:mod:`jacquard.pipeline.failures`). A ``bug`` stops the run. A labelled scene that lacks only its RGB
and stereo depth (made by a geometry-only run, now generated with rendering on) is rendered, its
labels kept (a ``render_only`` job). A ``timeout`` (a decomposition past its wall-clock limit) is
never final: every run retries it, and the manifest counts the runs that timed out (``timeouts``).
A scene found on disk without a manifest record (the run was killed between writing and recording)
gets its record back from its ``scene.json``. Temporary files of unfinished scenes (``atomic_path``
leaves them hidden when killed mid-write) are deleted before those scenes are redone, and the object
store's temporary entries once they are an hour old (:func:`jacquard.store.remove_stale_entries`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import closing
from dataclasses import replace
from pathlib import Path

from jacquard.config.generate import GenerateConfig
from jacquard.formats.jacquard import SCENE_FILES
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.card import claim_dataset, write_card
from jacquard.pipeline.executors import run_jobs
from jacquard.pipeline.failures import BUG, CRASHED, TIMEOUT, RunStopped, skip_on_resume
from jacquard.pipeline.jobs import SceneJob, parse_shard, plan_jobs
from jacquard.pipeline.manifest import ManifestWriter, read_manifest
from jacquard.pipeline.outcome import GenerateSummary, SceneOutcome, outcome_from_scene_json
from jacquard.store import remove_stale_entries

LABEL_FILES = ("perfect_depth", "mask", "scene", "grasps")
RENDER_FILES = ("rgb", "stereo_depth")
def required_files(config: GenerateConfig) -> tuple[str, ...]:
    """The files (``SCENE_FILES`` kinds) a finished scene has under ``config``."""
    labels = LABEL_FILES + ("instances",) if config.clutter.enabled else LABEL_FILES
    return labels + RENDER_FILES if config.render.enabled else labels


def scene_file(out: Path, job: SceneJob, kind: str) -> Path:
    return out / job.folder / f"{job.name}_{SCENE_FILES[kind]}"


def scene_on_disk(out: Path, job: SceneJob, config: GenerateConfig) -> Path | None:
    """The scene.json of a scene with every file ``config`` asks for, else None."""
    complete = all(scene_file(out, job, kind).is_file() for kind in required_files(config))
    return scene_file(out, job, "scene") if complete else None


def labelled_on_disk(out: Path, job: SceneJob) -> bool:
    """Whether the scene's labels, depth and mask are all written (renders aside)."""
    return all(scene_file(out, job, kind).is_file() for kind in LABEL_FILES)


def remove_leftovers(out: Path, job: SceneJob) -> None:
    """Delete the hidden temporary files a killed run left for a scene about to be redone."""
    for leftover in (out / job.folder).glob(f".{job.name}_*.tmp"):
        leftover.unlink(missing_ok=True)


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
    isolated: bool = False,
) -> GenerateSummary:
    """Generate (or finish) every scene of ``spec`` into ``out``; see the module docstring.

    ``isolated``: one worker runs in a process of its own too (as the CLI does), so that a native
    crash costs its scene, not the run; otherwise one worker runs in this process."""
    start = time.perf_counter()
    config = config or GenerateConfig()
    out = Path(out)
    refs = resolve_objects(spec, seed=config.seed)
    jobs = plan_jobs(refs, config.scenes_per_object, parse_shard(shard), config.clutter, config.seed)
    claim_dataset(out, spec, config)  # refuses other settings before anything is written
    remove_stale_entries(out)
    records = read_manifest(out)
    todo: list[SceneJob] = []
    outcomes: list[SceneOutcome] = []
    with ManifestWriter(out) as manifest:
        for job in jobs:
            on_disk = scene_on_disk(out, job, config)
            rec = records.get(job.name)
            if on_disk is not None:
                done = outcome_from_scene_json(job.folder, job.k, on_disk)
                if rec is None or rec["status"] != "ok":
                    manifest.append(done)
                done.skipped = True
                outcomes.append(done)
            elif rec is not None and skip_on_resume(rec, retry_failed):
                outcomes.append(SceneOutcome(job.folder, job.k, rec["status"], error=rec.get("error"),
                                             skipped=True, crashes=rec.get("crashes", 0)))
            else:
                remove_leftovers(out, job)
                todo.append(replace(job, render_only=labelled_on_disk(out, job)))
        if on_plan:
            on_plan(len(jobs), len(todo))
        bug = record_outcomes(run_jobs(todo, out, config, executor=executor, workers=workers,
                                       ray_address=ray_address, isolated=isolated),
                              records, manifest, outcomes, progress)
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
            earlier = records.get(f"{outcome.k}_{outcome.object}", {})
            if outcome.status == CRASHED:
                outcome.crashes = earlier.get("crashes", 0) + 1
            outcome.timeouts = int(earlier.get("timeouts", 0)) + (outcome.status == TIMEOUT)
            manifest.append(outcome)
            outcomes.append(outcome)
            if progress:
                progress(outcome)
            if outcome.status == BUG:
                return outcome
    return None
