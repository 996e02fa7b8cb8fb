"""The CPUs this process may use, and running a block of code on fewer of them.

``os.cpu_count()`` counts the machine's CPUs; a SLURM task, a container or ``taskset`` may give a
process fewer. Worker counts and thread pools follow what the process may use.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

_TASKS = "/proc/self/task"


def process_cpus() -> set[int]:
    """The CPUs this process may run on (all of the machine's where the OS cannot say)."""
    if hasattr(os, "sched_getaffinity"):
        return set(os.sched_getaffinity(0))
    return set(range(os.cpu_count() or 1))


def process_cpu_count() -> int:
    return len(process_cpus())


@contextlib.contextmanager
def cpus_limited(count: int) -> Iterator[None]:
    """Run the block on ``count`` of this process's CPUs; threads it starts get them all back after.

    For libraries that size a thread pool once, from the CPUs they see when they start. A no-op
    where the OS cannot restrict a process, or when ``count`` is 0 or covers every CPU.
    """
    cpus = process_cpus()
    if count <= 0 or count >= len(cpus) or not hasattr(os, "sched_setaffinity"):
        yield
        return
    before = set(os.listdir(_TASKS)) if os.path.isdir(_TASKS) else set()
    os.sched_setaffinity(0, sorted(cpus)[:count])
    try:
        yield
    finally:
        os.sched_setaffinity(0, cpus)
        started = set(os.listdir(_TASKS)) - before if before else set()
        for tid in started:  # a thread keeps the CPUs it was started with
            with contextlib.suppress(OSError, ValueError):
                os.sched_setaffinity(int(tid), cpus)
