"""Settling is bounded by simulated time only: a busy machine settles exactly as an idle one."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from jacquard.config.generate import GenerateConfig
from jacquard.config.sim import SettleConfig
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.stages import prepare_scene_object
from jacquard.sim.settle import SettleResult, settle
from tests.test_sim import weeble

SEEDS = (5, 7)


def settle_all() -> list[SettleResult]:
    toy = weeble()  # rocks for seconds of simulated time, then needs damping: a long settle
    mug = prepare_scene_object(resolve_objects("builtin:4")[3], GenerateConfig())  # several hulls
    return [settle(obj, seed) for obj in (toy, mug) for seed in SEEDS]


def same(a: SettleResult, b: SettleResult) -> bool:
    return (a.to_dict() == b.to_dict() and np.array_equal(a.pose.position, b.pose.position)
            and np.array_equal(a.pose.quaternion, b.pose.quaternion))


def test_settle_is_identical_beside_a_cpu_hog() -> None:
    idle = settle_all()
    assert any(r.damped for r in idle) and all(r.settled for r in idle)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)]
    try:
        time.sleep(0.2)
        assert all(h.poll() is None for h in hogs)
        cpu0 = sum(_cpu_seconds(h.pid) for h in hogs)
        busy = settle_all()
        hogged = sum(_cpu_seconds(h.pid) for h in hogs) - cpu0
        assert all(h.poll() is None for h in hogs)  # they ran beside the whole busy settle
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert hogged > 0.2  # the neighbours really took CPU time meanwhile
    assert all(same(a, b) for a, b in zip(idle, busy, strict=True))


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_old_records_with_a_wall_time_limit_still_load() -> None:
    """scene.json files and cards written when settling had ``max_wall_time`` read as today's settings."""
    old = {**SettleConfig().to_dict(), "max_wall_time": 30.0}
    assert SettleConfig.from_dict(old) == SettleConfig()
    assert "max_wall_time" not in SettleConfig().to_dict()
    config = GenerateConfig.model_validate({"settle": {"max_wall_time": 1e-9, "max_sim_time": 4.0}})
    assert config.settle == SettleConfig(max_sim_time=4.0)
