"""Where scene jobs run: in this process, in a local process pool, or on a Ray cluster.

All three run the same :class:`~jacquard.pipeline.worker.Worker` code and yield outcomes as scenes
finish (in any order); outputs depend only on the job, never on where or when it ran.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

from jacquard.cpus import process_cpu_count
from jacquard.generate import GenerateConfig, SceneOutcome
from jacquard.pipeline.jobs import SceneJob
from jacquard.pipeline.worker import Worker, cores_per_worker, init_process, run_in_process

EXECUTORS = ("local", "ray")


def default_workers() -> int:
    """One worker per core: each runs one scene at a time, and its trials on one thread."""
    return process_cpu_count()


def run_sequential(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig) -> Iterator[SceneOutcome]:
    worker = Worker(out, config)
    for job in jobs:
        yield worker.run(job)


def run_local(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig, workers: int
              ) -> Iterator[SceneOutcome]:
    """A pool of spawned processes; at most ``2 × workers`` jobs queued, so a kill loses little."""
    ctx = multiprocessing.get_context("spawn")
    initargs = (str(out), config.model_dump_json(), cores_per_worker(workers))
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=init_process, initargs=initargs) as pool:
        pending = set()
        queue = iter(jobs)
        for job in queue:
            pending.add(pool.submit(run_in_process, job))
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
                nxt = next(queue, None)
                if nxt is not None:
                    pending.add(pool.submit(run_in_process, nxt))


def run_ray(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig, workers: int,
            address: str | None = None) -> Iterator[SceneOutcome]:
    """The same jobs on Ray actors (one warm Worker each); ``address=None`` starts a local Ray."""
    import ray
    from ray.util import ActorPool

    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        actor = ray.remote(num_cpus=1)(_RayWorker)
        pool = ActorPool([actor.remote(str(out), config.model_dump_json()) for _ in range(workers)])
        yield from pool.map_unordered(lambda a, job: a.run.remote(job), list(jobs))
    finally:
        if started:
            ray.shutdown()


class _RayWorker:
    def __init__(self, out: str, config_json: str) -> None:
        self.worker = Worker(out, GenerateConfig.model_validate_json(config_json), cores=1)  # num_cpus=1

    def run(self, job: SceneJob) -> SceneOutcome:
        return self.worker.run(job)


def run_jobs(jobs: Sequence[SceneJob], out: Path, config: GenerateConfig, *, executor: str = "local",
             workers: int = 1, ray_address: str | None = None) -> Iterator[SceneOutcome]:
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, not {executor!r}")
    if executor == "ray":
        return run_ray(jobs, out, config, workers, ray_address)
    if workers <= 1:
        return run_sequential(jobs, out, config)
    return run_local(jobs, out, config, workers)
