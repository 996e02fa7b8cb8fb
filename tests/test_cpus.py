"""Worker counts and thread pools follow the CPUs the process may use, not the machine's."""

from __future__ import annotations

import os
import threading

import pytest

from jacquard.cpus import cpus_limited, process_cpus
from jacquard.pipeline.executors import default_workers
from jacquard.pipeline.worker import cores_per_worker

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(process_cpus()) < 2,
                                reason="needs 2 CPUs and CPU affinity (Linux)")


def test_workers_follow_the_cpus_the_process_may_use() -> None:
    """As under SLURM or taskset: the machine has more CPUs than the run was given."""
    everything = process_cpus()
    assert default_workers() == len(everything)
    os.sched_setaffinity(0, {min(everything)})
    try:
        assert default_workers() == 1 and cores_per_worker(1) == 1
    finally:
        os.sched_setaffinity(0, everything)


def test_a_limited_block_runs_on_fewer_cpus_and_its_threads_get_them_back() -> None:
    everything = process_cpus()
    seen: dict[str, set[int]] = {}
    started, release = threading.Event(), threading.Event()

    def helper() -> None:
        seen["started"] = set(os.sched_getaffinity(0))
        started.set()
        release.wait(5)
        seen["later"] = set(os.sched_getaffinity(0))

    with cpus_limited(1):
        assert len(process_cpus()) == 1
        thread = threading.Thread(target=helper)
        thread.start()
        started.wait(5)
    release.set()
    thread.join()
    assert len(seen["started"]) == 1 and seen["later"] == everything
    assert process_cpus() == everything
    with cpus_limited(len(everything)):  # all of them: nothing to limit
        assert process_cpus() == everything
