"""Scene yield and object classes: computed from scene records, reported by a real generation run
(summary, dataset.json, ``jacquard stats``), with an object too big to grasp told apart from a broken
one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import trimesh
from typer.testing import CliRunner

from jacquard.cli import app
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.generate import generate
from jacquard.pipeline.card import read_card
from jacquard.stats import dataset_stats
from jacquard.yields import FAILED, LABELLED, UNGRASPABLE, object_status, yield_figures


def test_yield_figures_from_records() -> None:
    records = [
        {"object": "a", "status": "ok", "grasps": 100, "positions": 30},
        {"object": "a", "status": "no_grasps"},
        {"object": "b", "status": "ok", "grasps": 50, "positions": 10},
        {"object": "c", "status": "no_grasps"},
        {"object": "c", "status": "no_grasps"},
        {"object": "d", "status": "failed"},
    ]
    y = yield_figures(records)
    assert y["scene_yield"] == pytest.approx(2 / 6)
    assert (y["scenes_labelled"], y["scenes_attempted"]) == (2, 6)
    assert y["lines_per_labelled_scene"]["median"] == 75.0
    assert y["positions_per_labelled_scene"] == {"q10": 12.0, "q25": 15.0, "median": 20.0, "q75": 25.0}
    assert y["objects_by_class"] == {LABELLED: 2, UNGRASPABLE: 1, FAILED: 1}
    assert y["ungraspable_at_size"] == ["c"]
    assert yield_figures([])["scene_yield"] is None


def test_object_status() -> None:
    assert object_status(["no_grasps", "ok"]) == LABELLED
    assert object_status(["no_grasps", "failed"]) == UNGRASPABLE  # it settled once and got nothing
    assert object_status(["failed"]) == FAILED


def test_generation_reports_yield_and_ungraspable_objects(tmp_path: Path) -> None:
    """A 40 cm cube (no gripper fit) gets no grasp: ungraspable at its size; a broken file fails."""
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box((1.0, 1.0, 1.0)).export(meshes / "cube.stl")
    (meshes / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")
    config = GenerateConfig(
        resolution=96, scenes_per_object=2, render={"enabled": False},
        objects={"size_law": "uniform", "size_range_m": (0.4, 0.4), "gripper_fit": False,
                 "cache_dir": tmp_path / "hulls"},
        annotation=AnnotationConfig(sampler=SamplerConfig(candidates=40)))
    out = tmp_path / "data"
    summary = generate(str(meshes), out, config)
    assert {s.status for s in summary.scenes} == {"no_grasps", "failed"}
    cube = [s for s in summary.scenes if s.object == "cube"]
    assert cube[0].size["law"] == "uniform" and cube[0].size["longest_side_m"] == pytest.approx(0.4)
    assert cube[0].size["fits_gripper"] is False
    card = read_card(out)
    y = card["counts"]["yield"]
    assert y["scene_yield"] == 0.0 and y["ungraspable_at_size"] == ["cube"]
    assert y["objects_by_class"] == {LABELLED: 0, UNGRASPABLE: 1, FAILED: 1}
    assert card["size_law"]["law"] == "uniform" and card["size_law"]["gripper_fit"] is False
    assert dataset_stats(out)["yield"] == json.loads(json.dumps(y))
    result = CliRunner().invoke(app, ["stats", str(out)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "scene yield" in result.output and "0% (0/4)" in result.output
    assert "ungraspable at their size (1): cube" in result.output


def test_stats_prints_object_sizes_beside_real_jacquard(samples_root: Path) -> None:
    result = CliRunner().invoke(app, ["stats", str(samples_root)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "object size" in result.output and "60.1" in result.output  # the real largest object
