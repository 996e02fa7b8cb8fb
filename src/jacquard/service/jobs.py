"""Trial workers: the processes (or Ray actors) that run grasp trials for the service.

Work comes in *units*: some grasps of one scene, either a chunk of a submission's predictions or one
``/trials`` request. Each worker keeps its rebuilt scenes warm (:class:`~jacquard.sgt.judge.
SceneCache`) and its compiled MuJoCo models (``run_trials``' own cache), so a one-grasp request on a
warm scene costs its trial only.

:class:`JobRunner` feeds submissions to the workers at most one unit per worker in flight, so a
``/trials`` request waits behind at most one short unit per worker, and takes each unit from the
client the fair share picks (:mod:`jacquard.service.fairqueue`), so no client's submission waits
behind another's; a job's units are read from the store a page at a time, and outcomes are stored as
each unit finishes (one transaction per unit). On start it resumes every submission queued or running
with only the predictions that have no outcome yet; a unit that ran before a crash and runs again
stores nothing twice (:mod:`jacquard.service.db`).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from jacquard.config.generate import EXECUTORS
from jacquard.errors import UnknownSceneError
from jacquard.grasp import Grasp
from jacquard.service.dataset import ServiceDataset
from jacquard.service.db import StoredOutcome, SubmissionDB
from jacquard.service.fairqueue import DEFAULT_SKIPS, FairQueue, Job
from jacquard.sgt.judge import GraspOutcome, SceneCache, unjudged_outcomes

log = logging.getLogger("jacquard.service")

UNIT_GRASPS = 16  # a submission's unit: at most this many grasps (~0.5 s of trials), so requests interleave
LOAD_PAGE = 4096  # predictions read from the store at a time into a job's units


class Overloaded(Exception):
    """The trial queue is full: the request is refused (503), nothing is lost."""


class WorkerLost(Exception):
    """A worker process died while running a unit (it is replaced; the unit may be retried)."""


@dataclass(frozen=True)
class WorkUnit:
    """Grasps of one listed scene, as plain tuples (cheap to send to a process)."""

    scene: str
    grasps: tuple[tuple[float, float, float, float, float], ...]
    resolution: int | None = None  # the image size the grasps were drawn at; None: the scene's


# (success, reason, lift, judged, object) per grasp; object: the id of the object lifted in a scene of
# several objects, else None
Result = list[tuple[bool, str, float, bool, int | None]]


# --- the worker side ---------------------------------------------------------------------------------

_cache: SceneCache | None = None


def _watch_parent(parent: int) -> None:
    """Exit when the server that started this worker is gone (a SIGKILL leaves no one to stop us)."""
    while True:
        if os.getppid() != parent:
            os._exit(0)
        time.sleep(0.5)


def init_worker(root: str, parent: int | None = None) -> None:
    """Set up a worker process: its scene cache, and a watch on its parent when it has one."""
    global _cache
    _cache = SceneCache(root)
    if parent is not None:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    import jacquard.sim.trial  # noqa: F401  (MuJoCo loaded now, not on the first request)


def run_unit(unit: WorkUnit) -> Result:
    """The outcomes of a unit's grasps, in order (runs in a worker)."""
    if _cache is None:
        raise RuntimeError("run_unit called outside a worker (init_worker was not run)")
    grasps = [Grasp(*g) for g in unit.grasps]
    return [(o.success, o.reason, float(o.lift), o.judged, o.object)
            for o in _cache.judge(unit.scene, grasps, unit.resolution)]


def warm() -> int:
    return os.getpid()


class _RayTrialWorker:
    """A Ray actor around the same worker code (one per ``--workers``)."""

    def __init__(self, root: str) -> None:
        init_worker(root)

    def run(self, unit: WorkUnit) -> Result:
        return run_unit(unit)


# --- executors ------------------------------------------------------------------------------------


class LocalExecutor:
    """N spawned worker processes; a pool broken by a dead worker is replaced on the next submit."""

    def __init__(self, root: Path, workers: int) -> None:
        self.root, self.workers = str(root), workers
        self._lock = threading.Lock()
        self._pool = self._start()

    def _start(self) -> cf.ProcessPoolExecutor:
        pool = cf.ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                      initializer=init_worker, initargs=(self.root, os.getpid()))
        for _ in range(self.workers):
            pool.submit(warm)  # start the processes now, not on the first request
        return pool

    def submit(self, unit: WorkUnit) -> cf.Future:
        with self._lock:
            try:
                return self._pool.submit(run_unit, unit)
            except BrokenProcessPool:
                log.warning("a trial worker died; starting a new pool")
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = self._start()
                return self._pool.submit(run_unit, unit)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class RayExecutor:
    """N Ray actors (``ray.init(address)``; a local Ray when no address), each a warm worker."""

    def __init__(self, root: Path, workers: int, address: str | None = None) -> None:
        import ray

        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        self._actor = ray.remote(num_cpus=1, max_restarts=-1)(_RayTrialWorker)
        self.root = str(root)
        self._lock = threading.Lock()
        self._actors = [self._actor.remote(self.root) for _ in range(workers)]
        self._load = [0] * workers

    def submit(self, unit: WorkUnit) -> cf.Future:
        with self._lock:
            i = min(range(len(self._actors)), key=self._load.__getitem__)
            self._load[i] += 1
            future = self._actors[i].run.remote(unit).future()

        def done(_: cf.Future) -> None:
            with self._lock:
                self._load[i] -= 1

        future.add_done_callback(done)
        return future

    def close(self) -> None:
        for a in self._actors:
            self._ray.kill(a)
        if self._started:
            self._ray.shutdown()


def make_executor(kind: str, root: Path, workers: int, address: str | None = None):
    if kind == "local":
        return LocalExecutor(root, workers)
    if kind == "ray":
        return RayExecutor(root, workers, address)
    raise ValueError(f"unknown executor {kind!r}; choose from {EXECUTORS}")


def _is_worker_loss(error: BaseException) -> bool:
    if isinstance(error, BrokenProcessPool):
        return True
    try:
        from ray.exceptions import RayActorError
    except ImportError:
        return False
    return isinstance(error, RayActorError)


# --- the runner -----------------------------------------------------------------------------------


class JobRunner:
    """Submissions and ``/trials`` requests onto the workers; outcomes into the store.

    One scheduling thread keeps at most one unit per worker in flight, taking each next unit from
    :class:`~jacquard.service.fairqueue.FairQueue` (a fair share across clients); finished units come
    back through their futures' callbacks.
    """

    def __init__(self, store: SubmissionDB, data: ServiceDataset, executor, workers: int,
                 max_queued_trials: int = 64, unit_grasps: int = UNIT_GRASPS, retries: int = 2,
                 client_quota: int = 400_000, fair_share_skips: int = DEFAULT_SKIPS,
                 load_page: int = LOAD_PAGE) -> None:
        self.store, self.data, self.executor = store, data, executor
        self.load_page = load_page
        self.workers, self.unit_grasps, self.retries = workers, unit_grasps, retries
        self.max_queued_trials = max_queued_trials
        self.queue = FairQueue(client_quota, fair_share_skips)
        self._queued_trials = 0
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._finished: list[tuple[cf.Future, Job, WorkUnit, list[int]]] = []
        self._in_flight = 0
        self._stopping = False
        self._thread = threading.Thread(target=self._loop, name="jacquard-jobs", daemon=True)

    # /trials -------------------------------------------------------------------------------------

    def trials(self, scene: str, grasps: Sequence[Sequence[float]]) -> cf.Future:
        """A future of the outcomes of grasps on a listed scene; Overloaded when the queue is full."""
        with self._lock:
            if self._queued_trials >= self.max_queued_trials:
                raise Overloaded(f"{self._queued_trials} trial requests are waiting; try again shortly")
            self._queued_trials += 1
        try:
            future = self.executor.submit(WorkUnit(scene, tuple(tuple(map(float, g)) for g in grasps)))
        except BaseException:
            self._release()
            raise
        future.add_done_callback(lambda _: self._release())
        return future

    def _release(self) -> None:
        with self._lock:
            self._queued_trials -= 1

    # submissions ---------------------------------------------------------------------------------

    def start(self) -> JobRunner:
        """Resume what a previous server left unfinished, then serve new submissions."""
        for sid in self.store.unfinished():
            client, remaining = self.store.owner(sid) or "", self.store.remaining(sid)
            with self._wake:
                self.queue.reserve(client, remaining, check=False)  # accepted before: never refused now
            self.enqueue(sid, client, remaining)
        self._thread.start()
        return self

    def reserve(self, client: str, predictions: int) -> None:
        """Count a new submission against its client's quota (QuotaExceeded when it would pass it)."""
        with self._wake:
            self.queue.reserve(client, predictions)

    def release(self, client: str, predictions: int) -> None:
        """Give back a reservation whose submission was not stored."""
        with self._wake:
            self.queue.release(client, predictions)

    def enqueue(self, sid: str, client: str, predictions: int) -> None:
        """Queue a stored submission whose ``predictions`` (those without an outcome) were reserved."""
        with self._wake:
            self.queue.add(Job(sid, client, predictions))
            self._wake.notify()

    def place(self, sid: str) -> dict | None:
        """The submission's place in the queue (None when it is not queued)."""
        with self._wake:
            return self.queue.place(sid)

    def stop(self) -> None:
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._thread.join(timeout=10)
        self.executor.close()

    def _loop(self) -> None:
        while True:
            with self._wake:
                while not (self._stopping or self._finished
                           or (self._in_flight < self.workers and self.queue.has_work())):
                    self._wake.wait(timeout=1.0)
                if self._stopping:
                    return  # submissions in flight stay running: the next start resumes them
                finished, self._finished = self._finished, []
            for future, job, unit, indices in finished:
                self._guarded(job, lambda f=future, j=job, u=unit, i=indices: self._collect(f, j, u, i))
            self._dispatch()

    def _guarded(self, job: Job, step) -> None:
        """Run a step of a job; an exception (a bug or a store failure) fails the job, not the server."""
        try:
            step()
        except Exception as e:
            log.exception("submission %s failed", job.sid)
            self._fail(job, f"{type(e).__name__}: {e}")

    def _fail(self, job: Job, error: str) -> None:
        job.failed = True
        with self._wake:
            self.queue.remove(job)
        try:
            self.store.set_status(job.sid, "failed", error)
        except Exception:
            log.exception("cannot mark submission %s failed", job.sid)

    def _dispatch(self) -> None:
        """Give each free worker the next unit of the fair schedule."""
        while True:
            with self._wake:
                if self._in_flight >= self.workers:
                    return
                job = self.queue.next_job()
            if job is None:
                return
            if not job.units:
                self._guarded(job, lambda j=job: self._load(j))
                continue  # a page loaded (or finished, or failed): choose again
            unit, indices = job.units.pop()
            with self._wake:
                job.in_flight += 1
                self._in_flight += 1
            try:
                future = self.executor.submit(unit)
            except Exception as e:  # the executor itself failed: this job fails, the server goes on
                with self._wake:
                    job.in_flight -= 1
                    self._in_flight -= 1
                log.exception("cannot run a unit of submission %s", job.sid)
                self._fail(job, f"{type(e).__name__}: {e}")
                continue
            future.add_done_callback(lambda f, j=job, u=unit, i=indices: self._done(f, j, u, i))

    def _done(self, future: cf.Future, job: Job, unit: WorkUnit, indices: list[int]) -> None:
        with self._wake:
            self._finished.append((future, job, unit, indices))
            self._in_flight -= 1
            job.in_flight -= 1
            self._wake.notify()

    def _load(self, job: Job) -> None:
        """The job's next page of units (a 200,000-prediction job must not hold the schedule while it
        loads): its next predictions without an outcome by scene, those on scenes not in the dataset
        stored as unjudged at once (no worker needed)."""
        first = job.loaded_to < 0
        resolution = self.store.resolution(job.sid)
        page = self.store.pending(job.sid, after=job.loaded_to, limit=self.load_page)
        job.exhausted = len(page) < self.load_page
        if page:
            job.loaded_to = page[-1].index
        by_scene: dict[str, list] = {}
        for p in page:
            by_scene.setdefault(p.scene, []).append(p)
        units = []
        for scene, preds in by_scene.items():
            if scene not in self.data.scenes:
                error = UnknownSceneError(scene, f"the dataset has no scene {scene}")
                self._store(job, [p.index for p in preds], unjudged_outcomes(error, len(preds)), ran=False)
                continue
            for j in range(0, len(preds), self.unit_grasps):
                chunk = preds[j:j + self.unit_grasps]
                units.append((WorkUnit(scene, tuple(p.grasp for p in chunk), resolution),
                              [p.index for p in chunk]))
        units.reverse()  # popped from the end: prediction order
        job.units = units  # empty before: a page is loaded when the last one is handed out
        if first:
            self.store.set_status(job.sid, "running")
        self._finish_if_complete(job)

    def _store(self, job: Job, indices: list[int], outcomes: Sequence[GraspOutcome],
               ran: bool = True) -> None:
        """Store outcomes; ``ran``: a worker ran them (they count in the measured throughput)."""
        self.store.add_outcomes(job.sid, [StoredOutcome(i, o.judged, o.success if o.judged else None,
                                                        o.reason, o.lift if o.judged else None, o.object)
                                          for i, o in zip(indices, outcomes, strict=True)])
        with self._wake:
            self.queue.ran(job, len(indices), timed=ran)

    def _collect(self, future: cf.Future, job: Job, unit: WorkUnit, indices: list[int]) -> None:
        """Store a finished unit's outcomes; a unit lost with its worker goes back to the job."""
        if job.failed:
            return
        error = future.exception()
        if error is None:
            self._store(job, indices, [GraspOutcome(*o) for o in future.result()])
        elif _is_worker_loss(error) and job.tries.get(indices[0], 0) < self.retries:
            job.tries[indices[0]] = job.tries.get(indices[0], 0) + 1
            job.units.append((unit, indices))
            return
        else:
            raise error
        self._finish_if_complete(job)

    def _finish_if_complete(self, job: Job) -> None:
        if job.units or job.in_flight or not job.exhausted:
            return
        if not self.store.finish_if_complete(job.sid):
            raise RuntimeError("a unit finished without storing every outcome")
        with self._wake:
            self.queue.remove(job)
