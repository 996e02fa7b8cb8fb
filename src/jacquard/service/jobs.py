"""Trial workers: the processes (or Ray actors) that run grasp trials for the service.

Work comes in *units*: some grasps of one scene, either a chunk of a submission's predictions or one
``/trials`` request. Each worker keeps its rebuilt scenes warm (:class:`~jacquard.service.trials.
SceneCache`) and its compiled MuJoCo models (``run_trials``' own cache), so a one-grasp request on a
warm scene costs its trial only.

:class:`JobRunner` feeds submissions to the workers, one at a time and at most one unit per worker in
flight, so a ``/trials`` request waits behind at most one short unit per worker; outcomes are
stored as each unit finishes (one transaction per unit). On start it resumes every submission
queued or running with only the predictions that have no outcome yet; a unit that ran before a crash
and runs again stores nothing twice (:mod:`jacquard.service.db`).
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

from jacquard.errors import UnknownSceneError
from jacquard.grasp import Grasp
from jacquard.service.dataset import ServiceDataset
from jacquard.service.db import Store, StoredOutcome
from jacquard.service.trials import GraspOutcome, SceneCache, unjudged_outcomes

log = logging.getLogger("jacquard.service")

EXECUTORS = ("local", "ray")
UNIT_GRASPS = 16  # a submission's unit: at most this many grasps (~0.5 s of trials), so requests interleave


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


Result = list[tuple[bool, str, float, bool]]  # (success, reason, lift, judged) per grasp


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
    return [(o.success, o.reason, float(o.lift), o.judged) for o in _cache.judge(unit.scene, grasps,
                                                                                  unit.resolution)]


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
    """Submissions and ``/trials`` requests onto the workers; outcomes into the store."""

    def __init__(self, store: Store, data: ServiceDataset, executor, workers: int,
                 max_queued_trials: int = 64, unit_grasps: int = UNIT_GRASPS, retries: int = 2) -> None:
        self.store, self.data, self.executor = store, data, executor
        self.workers, self.unit_grasps, self.retries = workers, unit_grasps, retries
        self.max_queued_trials = max_queued_trials
        self._queued_trials = 0
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._submissions: list[str] = []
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
            self.enqueue(sid)
        self._thread.start()
        return self

    def enqueue(self, sid: str) -> None:
        with self._wake:
            self._submissions.append(sid)
            self._wake.notify()

    def stop(self) -> None:
        with self._wake:
            self._stopping = True
            self._wake.notify()
        self._thread.join(timeout=10)
        self.executor.close()

    def _loop(self) -> None:
        while True:
            with self._wake:
                while not self._submissions and not self._stopping:
                    self._wake.wait()
                if self._stopping:
                    return
                sid = self._submissions.pop(0)
            try:
                self._run_submission(sid)
            except Exception as e:  # a bug or a store failure: the submission fails, the server goes on
                log.exception("submission %s failed", sid)
                self.store.set_status(sid, "failed", f"{type(e).__name__}: {e}")

    def _units(self, sid: str) -> list[tuple[WorkUnit, list[int]]]:
        """The submission's pending predictions as units; those on scenes not in the dataset are
        stored as unjudged at once (no worker needed)."""
        resolution = self.store.resolution(sid)
        by_scene: dict[str, list] = {}
        for p in self.store.pending(sid):
            by_scene.setdefault(p.scene, []).append(p)
        units = []
        for scene, preds in by_scene.items():
            if scene not in self.data.scenes:
                error = UnknownSceneError(scene, f"the dataset has no scene {scene}")
                self._store(sid, [p.index for p in preds], unjudged_outcomes(error, len(preds)))
                continue
            for j in range(0, len(preds), self.unit_grasps):
                chunk = preds[j:j + self.unit_grasps]
                units.append((WorkUnit(scene, tuple(p.grasp for p in chunk), resolution),
                              [p.index for p in chunk]))
        return units

    def _store(self, sid: str, indices: list[int], outcomes: Sequence[GraspOutcome]) -> None:
        self.store.add_outcomes(sid, [StoredOutcome(i, o.judged, o.success if o.judged else None, o.reason,
                                                    o.lift if o.judged else None)
                                      for i, o in zip(indices, outcomes, strict=True)])

    def _run_submission(self, sid: str) -> None:
        self.store.set_status(sid, "running")
        todo = self._units(sid)
        todo.reverse()
        tries: dict[int, int] = {}
        running: dict[cf.Future, tuple[WorkUnit, list[int]]] = {}
        while todo or running:
            if self._stopping:
                return  # left running: the next start resumes it
            while todo and len(running) < self.workers:
                item = todo.pop()
                running[self.executor.submit(item[0])] = item
            finished, _ = cf.wait(list(running), timeout=1.0, return_when=cf.FIRST_COMPLETED)
            for future in finished:
                unit, indices = running.pop(future)
                error = future.exception()
                if error is None:
                    results = future.result()
                    self._store(sid, indices, [GraspOutcome(s, r, lift, j) for s, r, lift, j in results])
                    continue
                if _is_worker_loss(error) and tries.get(indices[0], 0) < self.retries:
                    tries[indices[0]] = tries.get(indices[0], 0) + 1
                    todo.append((unit, indices))
                    continue
                for f in running:
                    f.cancel()
                raise error
        if not self.store.finish_if_complete(sid):
            raise RuntimeError("a unit finished without storing every outcome")
