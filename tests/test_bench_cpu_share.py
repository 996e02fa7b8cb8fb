"""The generation benchmark's CPU per scene: what an object pays once is shared among its scenes."""

import sys
from pathlib import Path

import pytest

from jacquard.pipeline.outcome import GenerateSummary, SceneOutcome

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_generate  # benchmarks/ is a script folder, not a package


def test_per_object_work_is_shared_among_jacquards_scenes_per_object():
    share = bench_generate.JACQUARD_OBJECTS / bench_generate.JACQUARD_SCENES
    scenes = [  # object a: its first scene prepares it, stores it and renders 1 s more than the next
        SceneOutcome("a", 0, "ok", seconds={"prepare": 1.0, "store": 0.5, "render_rgb": 2.0},
                     cpu_seconds=6.0),
        SceneOutcome("a", 1, "ok", seconds={"render_rgb": 1.0}, cpu_seconds=3.0),
        SceneOutcome("b", 0, "ok", seconds={"prepare": 0.2, "render_rgb": 1.5}, cpu_seconds=4.0),
    ]
    cpu = bench_generate.all_stages_cpu({"a": 2.0, "b": 4.0}, GenerateSummary(scenes))
    assert cpu.render_excess == pytest.approx(1.0)  # only a has a later scene to compare with
    assert cpu.scene == pytest.approx(((6.0 - 2.5) + 3.0 + (4.0 - 0.2)) / 3)
    assert cpu.per_object == pytest.approx((2.5 + 0.2) / 2 * share)
    assert cpu.decomposition == pytest.approx(3.0 * share)
    assert cpu.total == pytest.approx(cpu.scene + cpu.per_object + cpu.decomposition)
