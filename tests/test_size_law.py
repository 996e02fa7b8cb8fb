"""Object size laws: their distributions, the metric law's units, the gripper-fit redraw, and the
object-size figures of ``jacquard stats`` on the real samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from jacquard.objects import ObjectConfig, ObjectError, prepare_object, resolve_objects
from jacquard.objects.normalize import draw_size, graspable_width
from jacquard.stats import dataset_stats
from jacquard.yields import REAL_JACQUARD

LO, HI = 0.08, 0.90


def sizes(rule: ObjectConfig, n: int, seed: int = 0, width: float | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([draw_size(rng, rule, own_size_m=None, min_part_width=width).longest_side
                     for _ in range(n)])


@pytest.mark.parametrize("q", [0.1, 0.25, 0.5, 0.75, 0.9])
def test_uniform_law_quantiles(q: float) -> None:
    drawn = sizes(ObjectConfig(size_law="uniform", size_range_m=(LO, HI), gripper_fit=False), 4000)
    assert np.quantile(drawn, q) == pytest.approx(LO + q * (HI - LO), abs=0.02)


@pytest.mark.parametrize("q", [0.1, 0.25, 0.5, 0.75, 0.9])
def test_log_uniform_law_quantiles(q: float) -> None:
    drawn = sizes(ObjectConfig(size_law="log-uniform", size_range_m=(LO, HI), gripper_fit=False), 4000)
    assert np.quantile(drawn, q) == pytest.approx(LO * (HI / LO) ** q, rel=0.04)
    assert drawn.min() >= LO and drawn.max() <= HI


def test_laws_are_seeded() -> None:
    rule = ObjectConfig(size_law="log-uniform", size_range_m=(LO, HI))
    assert np.array_equal(sizes(rule, 50, seed=3, width=0.3), sizes(rule, 50, seed=3, width=0.3))
    assert not np.array_equal(sizes(rule, 50, seed=3), sizes(rule, 50, seed=4))


def test_gripper_fit_redraws_sizes_that_fit_nowhere() -> None:
    """An object 0.3 × its longest side thick everywhere fits the 8.5 cm width up to 28.3 cm."""
    rule = ObjectConfig(size_law="log-uniform", size_range_m=(LO, HI), gripper_fit=True, fit_width_m=0.085)
    rng = np.random.default_rng(1)
    draws = [draw_size(rng, rule, own_size_m=None, min_part_width=0.3) for _ in range(500)]
    longest = np.array([d.longest_side for d in draws])
    assert longest.max() <= 0.085 / 0.3 + 1e-12
    assert all(d.fits for d in draws)
    redrawn = [d.redraws for d in draws]
    assert 0.3 < np.mean(np.array(redrawn) > 0) < 0.7  # log(90/28.3) / log(90/8) ≈ 48% need a redraw
    # What is kept follows the law restricted to the sizes that fit.
    limit = 0.085 / 0.3
    assert np.median(longest) == pytest.approx(LO * (limit / LO) ** 0.5, rel=0.06)
    off = ObjectConfig(size_law="log-uniform", size_range_m=(LO, HI), gripper_fit=False)
    assert sizes(off, 500, seed=1, width=0.3).max() > limit  # without the fit, big sizes stay


def test_gripper_fit_falls_back_to_the_sizes_that_fit_and_gives_up_only_when_none_does() -> None:
    rule = ObjectConfig(size_law="uniform", size_range_m=(LO, HI), gripper_fit=True, fit_width_m=0.085,
                        max_size_redraws=0)
    d = draw_size(np.random.default_rng(0), rule, own_size_m=None, min_part_width=1.0)  # a cube
    assert d.fits and LO <= d.longest_side <= 0.085 and d.redraws == 1
    never = draw_size(np.random.default_rng(0), rule, own_size_m=None, min_part_width=2.0)
    assert never.fits is False  # thicker than 8.5 cm even at 8 cm: kept, reported ungraspable


def test_metric_law_uses_the_unit_and_clamps() -> None:
    rule = ObjectConfig(size_law="metric", size_range_m=(LO, HI))
    def metric(own: float) -> float:
        return draw_size(np.random.default_rng(0), rule, own_size_m=own, min_part_width=None).longest_side

    assert (metric(0.25), metric(3.0), metric(0.01)) == (0.25, HI, LO)
    with pytest.raises(ValueError, match="unit"):
        draw_size(np.random.default_rng(0), rule, own_size_m=None, min_part_width=None)


def test_metric_law_on_a_mesh_file(tmp_path: Path) -> None:
    path = tmp_path / "bar.stl"
    trimesh.creation.box((120.0, 30.0, 20.0)).export(path)  # millimetres
    ref = resolve_objects(path)[0]
    obj = prepare_object(ref, 0, ObjectConfig(size_law="metric", unit=0.001, cache_dir=tmp_path))
    assert obj.extra["longest_side"] == pytest.approx(0.12)
    assert obj.extra["size"]["own_size_m"] == pytest.approx(0.12)
    with pytest.raises(ObjectError, match="unit"):
        prepare_object(ref, 0, ObjectConfig(size_law="metric", cache_dir=tmp_path))


def test_graspable_width_is_the_thin_part() -> None:
    # A box rests on its largest face: a gripper from above closes across its middle side.
    assert graspable_width(trimesh.creation.box((1.0, 2.0, 3.0))) == pytest.approx(2.0, rel=1e-3)
    assert graspable_width(trimesh.creation.box((3.0, 0.5, 2.0))) == pytest.approx(2.0, rel=1e-3)
    # A thick disc with a thin handle: the handle covers more than 5% of the surface.
    disc = trimesh.creation.cylinder(radius=0.5, height=0.4, sections=48)
    handle = trimesh.creation.box((0.8, 0.05, 0.05))
    handle.apply_translation((0.85, 0.0, 0.0))
    assert graspable_width(trimesh.util.concatenate([disc, handle])) == pytest.approx(0.05, rel=0.05)


def test_a_slab_is_gripped_across_its_footprint_not_its_thickness() -> None:
    # A book-like slab lying flat: its thin edges are under 5% of its surface, but a gripper from
    # above can only close across its footprint's shorter side, never across its 2 cm thickness.
    assert graspable_width(trimesh.creation.box((1.0, 0.8, 0.02))) == pytest.approx(0.8, rel=1e-3)
    # Its own sides only, however few: a sheet with no sideways surface at all is as wide as it is long.
    sheet = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 0.5, 0], [0, 0.5, 0]], [[0, 1, 2], [0, 2, 3]])
    assert graspable_width(sheet) == pytest.approx(1.0)


def wedge(length: float, base: float, height: float) -> trimesh.Trimesh:
    """A prism along z over the right triangle (0, 0), (base, 0), (0, height): a thin ramp."""
    tri = [(0.0, 0.0), (base, 0.0), (0.0, height)]
    vertices = [(x, y, z) for z in (0.0, length) for x, y in tri]
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]]
    mesh = trimesh.Trimesh(vertices, faces, process=True)
    trimesh.repair.fix_normals(mesh)
    return mesh


def test_pads_hold_only_where_the_far_surface_faces_back() -> None:
    # A ramp 11° steep: across its tall back face the far side is the slope, which pads squeeze the
    # ramp out of; the only span with opposing faces is end to end.
    ramp = wedge(1.0, 0.5, 0.1)
    assert graspable_width(ramp) == pytest.approx(1.0, rel=1e-3)
    # A block of the same bounding box has a front face opposite its back: gripped across it.
    assert graspable_width(trimesh.creation.box((0.5, 0.1, 1.0))) == pytest.approx(0.5, rel=1e-3)


def test_a_wall_is_gripped_only_where_fingers_reach_both_its_sides() -> None:
    # An open tube: fingers come down inside and outside it, so its 2 cm wall is what they span.
    tube = trimesh.creation.annulus(r_min=0.48, r_max=0.5, height=0.4, sections=64)
    assert graspable_width(tube) == pytest.approx(0.02, rel=0.05)
    # The same wall closed into a can (a shell around a sealed void): the void cannot be reached, so
    # a gripper spans the whole can.
    cavity = trimesh.creation.cylinder(radius=0.48, height=0.36, sections=64)
    cavity.invert()
    can = trimesh.util.concatenate([trimesh.creation.cylinder(radius=0.5, height=0.4, sections=64), cavity])
    assert graspable_width(can) == pytest.approx(1.0, rel=0.02)
    # Two overlapping boxes: the face of one inside the other is crossed, not gripped.
    left, right = trimesh.creation.box((0.6, 1.0, 0.2)), trimesh.creation.box((0.6, 1.0, 0.2))
    right.apply_translation((0.5, 0.0, 0.0))
    assert graspable_width(trimesh.util.concatenate([left, right])) == pytest.approx(1.0, rel=1e-3)


def test_prepared_object_records_its_size_draw(tmp_path: Path) -> None:
    path = tmp_path / "cube.stl"
    trimesh.creation.box((1.0, 1.0, 1.0)).export(path)
    ref = resolve_objects(path)[0]
    obj = prepare_object(ref, 5, ObjectConfig(cache_dir=tmp_path))
    assert obj.extra["longest_side"] <= 0.085 + 1e-9  # a cube fits only when small
    assert obj.extra["size"]["fits_gripper"] is True
    assert obj.extra["graspable_width_m"] == pytest.approx(obj.extra["longest_side"], rel=1e-3)
    config = ObjectConfig(cache_dir=tmp_path)
    again = prepare_object(ref, config=config, longest_side=obj.extra["longest_side"])
    assert again.hull_hash == obj.hull_hash and again.extra["size"]["law"] == "given"


def test_stats_object_sizes_on_the_real_samples(samples_root: Path) -> None:
    stats = dataset_stats(samples_root)
    sizes = stats["object_size_cm"]
    assert sizes["long_side"] == pytest.approx(REAL_JACQUARD["object_long_side_cm"], abs=0.06)
    assert sizes["short_side"] == pytest.approx(REAL_JACQUARD["object_short_side_cm"], abs=0.06)
    assert stats["yield"] is None  # real Jacquard holds labelled scenes only: no yield to compute
