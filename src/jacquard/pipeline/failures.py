"""Failure containment: what a scene's failure says about the object, the code or the worker.

Three kinds of failure, told apart here and nowhere else:

* ``failed``: bad input. A :class:`~jacquard.errors.JacquardError` (the mesh loaders, the
  ShapeNetSem catalogue, the decomposition with its CoACD wrapper, model building, settling and
  rendering all turn what they cannot use into one, naming the file). It is a property of the
  object: recorded with that message and skipped on resume (``--retry-failed`` redoes it).
* ``bug``: any other exception in a worker is a programming error, not a property of the object.
  It is recorded with its traceback and stops the run (:class:`RunStopped`): the scenes already
  finished stay, and re-running after the fix resumes (a ``bug`` record is never skipped).
* ``timeout``: a decomposition ran past its wall-clock limit
  (:class:`~jacquard.objects.decompose.DecompositionTimeout`): a fact about the machine's load, not
  the object. Nothing is written and every later run retries it (the manifest counts ``timeouts``).
* ``crashed``: the worker process died (a signal, a segfault in native code, the out-of-memory
  killer). Only the scene it was running is charged; the run goes on with a fresh worker. Resume
  retries a crashed scene until it has crashed :data:`MAX_CRASHES` times, then skips it. A worker
  ended by a stop signal (SIGTERM, SIGINT, SIGHUP) is not a crash: its scene is simply redone.
"""

from __future__ import annotations

import signal
import traceback
from collections.abc import Mapping
from typing import Any

from jacquard.errors import JacquardError
from jacquard.objects.decompose import DecompositionTimeout

FAILED, BUG, CRASHED, TIMEOUT = "failed", "bug", "crashed", "timeout"
MAX_CRASHES = 2  # the first crash and one retry on resume
EXIT_BUG = 3  # `jacquard generate`'s exit code when a bug stopped the run (1, 2: scenes failed)
SETTLED_STATUSES = ("no_grasps", FAILED)  # properties of the object: not redone on resume


def is_bad_input(error: BaseException) -> bool:
    """True for errors that describe the object (its scene fails); False for bugs (the run stops)."""
    return isinstance(error, JacquardError)


def failure_status(error: BaseException) -> str:
    """The status of a scene that raised ``error``: ``timeout``, ``failed`` (bad input) or ``bug``."""
    if isinstance(error, DecompositionTimeout):
        return TIMEOUT
    return FAILED if is_bad_input(error) else BUG


def format_traceback(error: BaseException) -> str:
    return "".join(traceback.format_exception(type(error), error, error.__traceback__))


def crash_reason(exitcode: int | None) -> str:
    """How a worker process ended, in words: ``killed by SIGSEGV``, ``exited with code 3``."""
    if exitcode is None:
        return "worker process vanished"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        hint = " (out of memory?)" if -exitcode == signal.SIGKILL else ""
        return f"worker process killed by {name}{hint}"
    return f"worker process exited with code {exitcode}"


STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)


def stopped_from_outside(exitcode: int | None) -> bool:
    """A worker ended by a stop signal (``scancel``, Ctrl-C, a closed terminal) did not crash: the
    whole run is usually being stopped, so its scene is not charged (it is redone)."""
    return exitcode is not None and exitcode < 0 and -exitcode in STOP_SIGNALS


def skip_on_resume(record: Mapping[str, Any], retry_failed: bool = False) -> bool:
    """Whether a manifest record (of a scene not on disk) means: do not redo this scene."""
    if retry_failed:
        return False
    status = record.get("status")
    if status == CRASHED:
        return record.get("crashes", 1) >= MAX_CRASHES
    return status in SETTLED_STATUSES


class RunStopped(RuntimeError):
    """A bug in a worker stopped the run. ``summary`` has every scene recorded up to then."""

    def __init__(self, scene: str, error: str, traceback_text: str, summary: Any) -> None:
        self.scene = scene
        self.error = error
        self.traceback = traceback_text
        self.summary = summary
        super().__init__(f"a bug stopped the run at scene {scene}: {error}")
