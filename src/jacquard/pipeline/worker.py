"""What runs in a worker process: warm caches and one scene job at a time.

A worker keeps its prepared objects (and, through ``jacquard.sim.trial``, its MuJoCo models) across
jobs, so the scenes of one object pay for loading and decomposition once per worker.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import time
import traceback
from collections import OrderedDict
from multiprocessing.connection import Connection
from pathlib import Path

from jacquard.config.generate import GenerateConfig
from jacquard.cpus import process_cpu_count
from jacquard.objects.source import ObjectRef
from jacquard.objects.types import PreparedObject
from jacquard.pipeline.clutter import generate_clutter_scene
from jacquard.pipeline.failures import BUG, failure_status, format_traceback
from jacquard.pipeline.jobs import SceneJob
from jacquard.pipeline.outcome import SceneOutcome, describe_error
from jacquard.pipeline.stages import generate_scene, prepare_scene_object, render_scene

OBJECT_CACHE_SIZE = 4


def cores_per_worker(workers: int) -> int:
    """The cores this process may use, shared out among ``workers`` processes (at least one each)."""
    return max(1, process_cpu_count() // max(1, workers))


def with_render_threads(config: GenerateConfig, threads: int) -> GenerateConfig:
    """``config`` with Cycles on ``threads`` threads, unless it already names a count.

    Thread counts never change the pixels (tested), so a worker may choose its own without the
    dataset's configuration changing; N workers with all-core Blenders would only fight for cores.
    """
    blender = config.render.blender
    if blender.threads or threads <= 0:
        return config
    render = config.render.model_copy(update={"blender": blender.model_copy(update={"threads": threads})})
    return config.model_copy(update={"render": render})


def limit_opencv_threads(cores: int) -> None:
    """Keep OpenCV (SGM, remapping, edge maps) on this worker's share of the cores.

    OpenCV starts a thread per core in every process; N workers would run N × cores of them. The
    thread count does not change the stereo depth (tested in ``tests/test_stereo.py``).
    """
    import cv2

    cv2.setNumThreads(cores)


class Worker:
    """Runs scene jobs for one output folder and configuration, on ``cores`` cores (0: all)."""

    def __init__(self, out: str | Path, config: GenerateConfig, cores: int = 0) -> None:
        self.out = Path(out)
        self.config = with_render_threads(config, cores)
        if cores > 0:
            limit_opencv_threads(cores)
        self._objects: OrderedDict[str, PreparedObject | Exception] = OrderedDict()
        # A cluttered scene's objects all stay, and those of the next scene likely too.
        self._cache_size = max(OBJECT_CACHE_SIZE, 2 * config.clutter.objects_per_scene[1])
        self._prepare_seconds = 0.0  # objects prepared during the current job (not from the cache)

    def prepare(self, ref: ObjectRef) -> PreparedObject:
        """An object of a job, cached; a failure is cached too, so every scene reports it at once."""
        key = ref.source
        if key not in self._objects:
            t0 = time.perf_counter()
            try:
                self._objects[key] = prepare_scene_object(ref, self.config)
            except Exception as e:  # recorded per scene by run()
                self._objects[key] = e
            self._prepare_seconds += time.perf_counter() - t0
            while len(self._objects) > self._cache_size:
                self._objects.popitem(last=False)
        self._objects.move_to_end(key)
        found = self._objects[key]
        if isinstance(found, Exception):
            raise found
        return found

    def run(self, job: SceneJob) -> SceneOutcome:
        """One scene, never raising: failures come back as outcomes, ``failed`` for bad input and
        ``bug`` (with the traceback) for any other exception (see :mod:`jacquard.pipeline.failures`)."""
        cpu = time.process_time()
        self._prepare_seconds = 0.0
        try:
            if job.clutter:
                objects = tuple(self.prepare(ref) for ref in job.refs)
                if job.render_only:
                    outcome = render_scene(objects, job.k, self.out, self.config, job.folder)
                else:
                    outcome = generate_clutter_scene(objects, job.k, self.out, self.config)
            else:
                work = render_scene if job.render_only else generate_scene
                outcome = work(self.prepare(job.ref), job.k, self.out, self.config)
        except Exception as e:
            error = describe_error(e, job.source)
            outcome = SceneOutcome(job.folder, job.k, failure_status(e), error=error)
            if outcome.status == BUG:
                outcome.traceback = format_traceback(e)
        outcome.cpu_seconds = time.process_time() - cpu
        if self._prepare_seconds:  # paid once per object and worker, not per scene
            outcome.seconds["prepare"] = self._prepare_seconds
        return outcome


def die_with_parent() -> None:
    """Ask Linux to kill this worker when its parent dies (a SIGKILLed run leaves no orphans)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except OSError:
            pass
    if os.getppid() == 1:  # the parent is already gone
        os._exit(1)


def serve(conn: Connection, out: str, config_json: str, cores: int) -> None:
    """A local pool's worker process: one Worker, then every job sent until ``None``.

    Messages back: ``("ready", None)`` once the Worker exists, ``("done", outcome)`` per job, or
    ``("init-failed", traceback)``. Ctrl-C is left to the parent, which stops its workers itself
    (so an interrupted run is never mistaken for a crashed worker).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()
    try:
        worker = Worker(out, GenerateConfig.model_validate_json(config_json), cores)
    except Exception:
        conn.send(("init-failed", traceback.format_exc()))
        return
    conn.send(("ready", None))
    while (job := conn.recv()) is not None:
        conn.send(("done", worker.run(job)))
