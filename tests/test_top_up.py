"""Thin scenes draw more candidates (AnnotationConfig.min_positions, max_candidates_factor), rich scenes
keep their labels, and the lower tail (10th percentile) of lines and positions is reported."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from jacquard.annotate import annotate as annotate_module
from jacquard.annotate.annotate import Annotation, annotate_scene, top_up_sizes
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.objects.source import prepare_object, resolve_objects
from jacquard.pipeline.stages import scene_at_rest
from jacquard.scene import Scene
from jacquard.sim.settle import settle
from jacquard.stats import dataset_stats
from jacquard.yields import REAL_JACQUARD, comparison_rows, yield_figures

# 40 candidates on the built-in box at 96 px: pass 1 goes stale after 17 positions.
CANDIDATES = 40


@pytest.fixture(scope="module")
def box_scene() -> Scene:
    config = GenerateConfig(resolution=96, render={"enabled": False})
    obj = prepare_object(resolve_objects("builtin:1", seed=0)[0], 1, config.objects)
    return scene_at_rest(obj, settle(obj, 2, config.physics, config.settle).require().pose, config)


def _annotate(scene: Scene, min_positions: int, factor: int = 3, seed: int = 3,
              dry_chunks: int = 0) -> Annotation:
    config = AnnotationConfig(sampler=SamplerConfig(candidates=CANDIDATES), chunk=20, batch=10,
                              min_positions=min_positions, max_candidates_factor=factor,
                              top_up_dry_chunks=dry_chunks)
    return annotate_scene(scene, np.random.default_rng(seed), config)


def _positions(ann: Annotation) -> list[tuple]:
    return [g.as_tuple()[:4] for g, j in zip(ann.grasps, ann.jaws_m, strict=True) if j == 0.02]


def test_top_up_sizes() -> None:
    assert top_up_sizes(AnnotationConfig()) == [250] * 24  # 4 × 2000 in all, in 250-candidate chunks
    capped = AnnotationConfig(sampler=SamplerConfig(candidates=100), chunk=30, max_candidates_factor=2)
    assert top_up_sizes(capped) == [30, 30, 30, 10]
    assert top_up_sizes(AnnotationConfig(max_candidates_factor=1)) == []
    assert top_up_sizes(AnnotationConfig(min_positions=0)) == []


def test_a_thin_scene_draws_more_and_keeps_its_first_positions(box_scene: Scene) -> None:
    plain = _annotate(box_scene, min_positions=0)
    assert plain.stats["top_up_chunks"] == 0 and plain.stats["candidates"] == CANDIDATES
    thin = _annotate(box_scene, min_positions=plain.stats["positions"] + 8)
    s = thin.stats
    assert s["top_up_chunks"] >= 1 and s["candidates"] == CANDIDATES + s["top_up_candidates"]
    assert s["candidates"] <= 3 * CANDIDATES
    assert s["positions"] > plain.stats["positions"]
    # Top-ups are appended to the candidates: the positions found without them come first.
    assert _positions(thin)[: plain.stats["positions"]] == _positions(plain)


def test_a_rich_scene_is_unchanged(box_scene: Scene) -> None:
    plain = _annotate(box_scene, min_positions=0)
    rich = _annotate(box_scene, min_positions=plain.stats["positions"])
    assert rich.grasps == plain.grasps and rich.pose_records() == plain.pose_records()
    assert rich.stats == plain.stats  # no top-up: the same candidates drawn and tried


def test_top_up_is_deterministic(box_scene: Scene) -> None:
    a, b = (_annotate(box_scene, min_positions=30, seed=8) for _ in range(2))
    assert a.stats["top_up_chunks"] >= 1
    assert a.grasps == b.grasps and a.pose_records() == b.pose_records() and a.stats == b.stats


def test_top_up_ends_after_chunks_without_a_new_position(box_scene: Scene) -> None:
    to_cap = _annotate(box_scene, min_positions=1000, factor=6)
    assert to_cap.stats["candidates"] == 6 * CANDIDATES  # never enough: every top-up is drawn
    for dry_chunks in (1, 2):
        s = _annotate(box_scene, min_positions=1000, factor=6, dry_chunks=dry_chunks).stats
        top_ups = s["pass1_new_positions_by_chunk"][-s["top_up_chunks"]:]
        ended = s["top_up_chunks"] < to_cap.stats["top_up_chunks"]
        assert ended or dry_chunks > 1  # one chunk in a row without a new position comes early here
        if ended:
            assert top_ups[-dry_chunks:] == [0] * dry_chunks  # it ended on its dry chunks …
            top_ups = top_ups[:-dry_chunks]
        run, longest = 0, 0
        for n in top_ups:
            run = run + 1 if n == 0 else 0
            longest = max(longest, run)
        assert longest < dry_chunks  # … and on no earlier ones
        # the chunks it tried are the first of the run to the cap, found the same
        assert to_cap.stats["pass1_new_positions_by_chunk"][: len(s["pass1_new_positions_by_chunk"])] \
            == s["pass1_new_positions_by_chunk"]


def test_a_scene_without_any_position_draws_no_more(box_scene: Scene, monkeypatch) -> None:
    """Every trial fails: the whole first draw is tried, then the scene is taken as ungraspable."""

    def fail(state, poses, **kwargs):
        return [SimpleNamespace(success=False, reason=SimpleNamespace(value="missed"), steps=1, lifted=None)
                for _ in poses]

    monkeypatch.setattr(annotate_module, "run_trials", fail)
    s = _annotate(box_scene, min_positions=10).stats
    assert (s["positions"], s["top_up_chunks"], s["candidates"]) == (0, 0, CANDIDATES)
    assert s["pass1_tried"] == s["located"]


def test_lower_tail_in_yield_rows() -> None:
    records = [{"object": "a", "status": "ok", "grasps": 10 * p, "positions": p} for p in range(5, 15)]
    rows = {name: (ours, real) for name, ours, real in comparison_rows(yield_figures(records))}
    assert rows["positions per labelled scene, q10"] == ("5.9", "10.0")
    assert rows["lines per labelled scene, q10"] == ("59.0", "45.0")


def test_lower_tail_in_stats_output(tiny_dataset: Path) -> None:
    s = dataset_stats(tiny_dataset)
    assert s["positions_per_labelled_scene"]["q10"] == 2.0 and s["lines_per_labelled_scene"]["q10"] == 3.0
    r = subprocess.run([sys.executable, "-m", "jacquard.cli", "stats", str(tiny_dataset)],
                       capture_output=True, text=True, env={**os.environ, "COLUMNS": "200"})
    assert r.returncode == 0, r.stderr
    assert "positions per labelled scene, q10" in r.stdout and "lines per labelled scene, q10" in r.stdout


@pytest.mark.samples
def test_real_lower_tail_is_what_stats_measures(samples_root: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "jacquard.cli", "stats", str(samples_root), "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["positions_per_labelled_scene"] == REAL_JACQUARD["positions_per_scene"]
    assert s["lines_per_labelled_scene"] == REAL_JACQUARD["lines_per_scene"]
