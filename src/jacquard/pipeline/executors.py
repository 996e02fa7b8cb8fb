"""Where scene jobs run: in this process, in a local process pool, or on a Ray cluster.

All three run the same :class:`~jacquard.pipeline.worker.Worker` code and yield outcomes as scenes
finish (in any order); outputs depend only on the job, never on where or when it ran.

The local pool and Ray give each worker one job at a time, so the parent always knows which scene a
worker is running: a worker that dies (a signal, a segfault, the out-of-memory killer) costs that
scene alone, recorded as ``crashed`` with how it died, and a fresh worker takes its place
(:mod:`jacquard.pipeline.failures`). One worker runs in this process unless ``isolated`` (the CLI
always is): there a native crash ends the run.
"""

from __future__ import annotations

import multiprocessing
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from pathlib import Path

from jacquard.config.generate import EXECUTORS, GenerateConfig
from jacquard.cpus import process_cpu_count
from jacquard.pipeline.failures import CRASHED, crash_reason, stopped_from_outside
from jacquard.pipeline.jobs import SceneJob
from jacquard.pipeline.outcome import SceneOutcome
from jacquard.pipeline.worker import Worker, cores_per_worker, serve

STOP_GRACE_S = 10.0  # how long an idle worker may take to exit when told to


def default_workers() -> int:
    """One worker per core: each runs one scene at a time, and its trials on one thread."""
    return process_cpu_count()


def crashed_outcome(job: SceneJob, how: str) -> SceneOutcome:
    """The record of a scene whose worker died while running it."""
    return SceneOutcome(job.folder, job.k, CRASHED, error=f"{job.source}: {how} during this scene")


def run_sequential(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig) -> Iterator[SceneOutcome]:
    worker = Worker(out, config)
    for job in jobs:
        yield worker.run(job)


@dataclass
class _Slot:
    """One worker process of the local pool and the job it is running (None: starting or idle)."""

    process: BaseProcess
    conn: Connection
    ready: bool = False
    job: SceneJob | None = None


def run_local(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig, workers: int
              ) -> Iterator[SceneOutcome]:
    """Spawned worker processes, one job each at a time (a kill of the run loses only those)."""
    ctx = multiprocessing.get_context("spawn")
    args = (str(out), config.model_dump_json(), cores_per_worker(workers))
    queue = deque(jobs)
    requeued: set[SceneJob] = set()

    def start() -> _Slot:
        ours, theirs = ctx.Pipe()
        process = ctx.Process(target=serve, args=(theirs, *args), daemon=True, name="jacquard-worker")
        process.start()
        theirs.close()
        return _Slot(process, ours)

    def give(slot: _Slot) -> None:
        if queue:
            slot.job = queue.popleft()
            try:
                slot.conn.send(slot.job)
            except OSError:  # it just died: the job goes back, the death is handled next round
                queue.appendleft(slot.job)
                slot.job = None

    slots: list[_Slot | None] = [start() for _ in range(min(workers, len(queue)))]
    try:
        while queue or any(s.job is not None for s in slots):
            wait([s.conn for s in slots] + [s.process.sentinel for s in slots])
            for i, slot in enumerate(slots):
                if slot is None:
                    continue
                alive = slot.process.is_alive()  # before reading: a dead worker's last words are in
                while slot.conn.poll():
                    try:
                        kind, payload = slot.conn.recv()
                    except (EOFError, OSError):
                        break
                    if kind == "init-failed":
                        raise RuntimeError(f"a worker process could not start:\n{payload}")
                    if kind == "done":
                        slot.job = None
                        yield payload
                    slot.ready = True
                    give(slot)
                if alive:
                    continue
                slot.process.join()
                how = crash_reason(slot.process.exitcode)
                if not slot.ready:
                    raise RuntimeError(f"a {how} while starting")
                if (slot.job is not None and stopped_from_outside(slot.process.exitcode)
                        and slot.job not in requeued):  # once: a scene that stops itself is a crash
                    requeued.add(slot.job)
                    queue.appendleft(slot.job)
                elif slot.job is not None:
                    yield crashed_outcome(slot.job, how)
                slot.job = None
                slot.conn.close()
                slots[i] = start() if queue else None
            slots = [s for s in slots if s is not None]
    finally:
        _stop(slots)


def _stop(pool: list[_Slot | None]) -> None:
    """Idle workers are told to exit; busy ones (the run was stopped or interrupted) are terminated."""
    slots = [s for s in pool if s is not None]
    for slot in slots:
        if slot.process.is_alive():
            try:
                if slot.ready and slot.job is None:
                    slot.conn.send(None)
                else:
                    slot.process.terminate()
            except OSError:
                slot.process.terminate()
    for slot in slots:
        slot.process.join(STOP_GRACE_S)
        if slot.process.is_alive():
            slot.process.kill()
            slot.process.join()
        slot.conn.close()


def run_ray(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig, workers: int,
            address: str | None = None) -> Iterator[SceneOutcome]:
    """The same jobs on Ray actors (one warm Worker each); ``address=None`` starts a local Ray.

    An actor that dies costs its job (``crashed``, with Ray's reason) and is replaced.
    """
    import ray
    from ray.exceptions import RayActorError

    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        actor_class = ray.remote(num_cpus=1, max_restarts=0)(_RayWorker)
        queue = deque(jobs)
        running: dict = {}  # result ref → (actor, job)

        def give(actor) -> None:
            if queue:
                job = queue.popleft()
                running[actor.run.remote(job)] = (actor, job)

        for _ in range(min(workers, len(queue))):
            give(actor_class.remote(str(out), config.model_dump_json()))
        while running:
            [ref], _ = ray.wait(list(running), num_returns=1)
            actor, job = running.pop(ref)
            try:
                outcome = ray.get(ref)
            except RayActorError as e:
                reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                yield crashed_outcome(job, f"Ray actor died ({reason[:200]})")
                ray.kill(actor)
                actor = actor_class.remote(str(out), config.model_dump_json())
            else:
                yield outcome
            give(actor)
    finally:
        if started:
            ray.shutdown()


class _RayWorker:
    def __init__(self, out: str, config_json: str) -> None:
        self.worker = Worker(out, GenerateConfig.model_validate_json(config_json), cores=1)  # num_cpus=1

    def run(self, job: SceneJob) -> SceneOutcome:
        return self.worker.run(job)


def run_jobs(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig, *, executor: str = "local",
             workers: int = 1, ray_address: str | None = None, isolated: bool = False
             ) -> Iterator[SceneOutcome]:
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, not {executor!r}")
    if executor == "ray":
        return run_ray(jobs, out, config, workers, ray_address)
    if workers <= 1 and not isolated:
        return run_sequential(jobs, out, config)
    return run_local(jobs, out, config, max(1, workers))
