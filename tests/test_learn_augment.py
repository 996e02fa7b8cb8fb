"""Augmentation: image, mask, depth and grasps move together exactly; background replacement; seeds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from jacquard.errors import DataError
from jacquard.grasp import Grasp
from jacquard.learn.augment import (
    Augment,
    affine_matrix,
    procedural_texture,
    transform_grasps,
)

S = 128
DRAWN = Grasp(44.0, 52.0, 30.0, 44.0, 14.0)  # off-centre and tilted: a wrong centre or angle misses


def raster(g: Grasp, size: int = S) -> np.ndarray:
    """Pixels whose centre lies inside the grasp rectangle."""
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    rel = np.stack([xx - g.x, yy - g.y], axis=-1)
    along = np.abs(rel @ g.closing_direction) <= g.opening / 2
    across = np.abs(rel @ g.jaw_direction) <= g.jaw / 2
    return along & across


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def drawn_scene():
    mask = raster(DRAWN)
    rgb = np.full((S, S, 3), 40, np.uint8)
    rgb[mask] = (250, 200, 10)
    depth = np.full((S, S), 1.5, np.float32)
    depth[mask] = 1.4
    grasps = np.array([DRAWN.as_tuple()])
    return rgb, depth, mask, grasps


CASES = {
    "rotation": Augment(rotation_deg=180.0, translation_frac=0.0, zoom=(1.0, 1.0), mirror_prob=0.0,
                        background_prob=0.0),
    "translation": Augment(rotation_deg=0.0, translation_frac=0.2, zoom=(1.0, 1.0), mirror_prob=0.0,
                           background_prob=0.0),
    "zoom": Augment(rotation_deg=0.0, translation_frac=0.0, zoom=(0.6, 1.5), mirror_prob=0.0,
                    background_prob=0.0),
    "mirror": Augment(rotation_deg=0.0, translation_frac=0.0, zoom=(1.0, 1.0), mirror_prob=1.0,
                      background_prob=0.0),
    "combined": Augment(rotation_deg=180.0, translation_frac=0.15, zoom=(0.7, 1.3), mirror_prob=0.5,
                        background_prob=0.0),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("seed", range(4))
def test_transformed_rectangle_lands_on_the_drawn_pixels(case, seed):
    """The issue's test: draw a rectangle, augment image + grasp, the moved grasp covers the moved
    drawn pixels (in RGB, depth and mask alike)."""
    rgb, depth, mask, grasps = drawn_scene()
    out = CASES[case].apply(np.random.default_rng(seed), grasps, rgb=rgb, depth=depth, mask=mask)
    assert not np.allclose(out.matrix, np.eye(3))  # something moved
    assert len(out.grasps) == 1
    moved = Grasp(*out.grasps[0])
    target = raster(moved)
    assert iou(out.rgb[..., 0] > 145, target) > 0.9
    assert iou(out.depth < 1.45, target) > 0.9
    assert iou(out.mask, target) > 0.9
    assert moved.opening * moved.jaw == pytest.approx(DRAWN.area * abs(np.linalg.det(out.matrix[:2, :2])))


def test_rectangle_test_can_fail():
    """An angle left as it was (or mirrored without flipping θ's sign) misses the drawn pixels."""
    rgb, _, mask, grasps = drawn_scene()
    for case in ("rotation", "mirror"):
        for seed in range(50):  # a draw that turns the rectangle by 40° or more
            out = CASES[case].apply(np.random.default_rng(seed), grasps, rgb=rgb, mask=mask)
            m = out.matrix[:2, :2]
            if case == "mirror" or abs(np.degrees(np.arctan2(m[1, 0], m[0, 0]))) > 40:
                break
        stale = Grasp(*out.grasps[0][:2], DRAWN.theta, DRAWN.opening, DRAWN.jaw)
        assert iou(out.mask, raster(stale)) < 0.6, case


@pytest.mark.parametrize("seed", range(6))
def test_matrix_matches_grasp_methods(seed):
    """One matrix for image and grasps; it agrees with Grasp's own flip/rotate/scale/translate."""
    rng = np.random.default_rng(seed)
    g = Grasp(*rng.uniform(10, 100, 2), rng.uniform(-180, 180), rng.uniform(5, 50), rng.uniform(2, 20))
    angle, zoom, shift = rng.uniform(-180, 180), rng.uniform(0.5, 2), rng.uniform(-20, 20, 2)
    mirror = bool(seed % 2)
    c = ((S - 1) / 2, (S - 1) / 2)
    expected = g.flipped_horizontal(S) if mirror else g
    expected = expected.rotated(angle, c).scaled(zoom, c).translated(*shift).normalized()
    matrix = affine_matrix(S, angle, zoom, (float(shift[0]), float(shift[1])), mirror)
    got = transform_grasps(np.array([g.as_tuple()]), matrix)
    assert got[0] == pytest.approx(expected.as_tuple(), abs=1e-9)


def test_mirror_flips_the_angle_sign():
    g = np.array([[30.0, 40.0, 25.0, 20.0, 5.0]])
    out = transform_grasps(g, affine_matrix(S, mirror=True))
    assert out[0] == pytest.approx([S - 1 - 30.0, 40.0, -25.0, 20.0, 5.0])


def test_background_replacement_changes_only_pixels_outside_the_mask():
    rgb, depth, mask, grasps = drawn_scene()
    only_background = Augment(0.0, 0.0, (1.0, 1.0), 0.0, background_prob=1.0)
    out = only_background.apply(np.random.default_rng(3), grasps, rgb=rgb, depth=depth, mask=mask)
    assert np.array_equal(out.rgb[mask], rgb[mask])
    changed = np.any(out.rgb != rgb, axis=-1)
    assert changed[~mask].mean() > 0.9
    assert np.array_equal(out.depth, depth)  # depth is geometry: never retextured
    assert np.array_equal(out.grasps, grasps) and np.array_equal(out.mask, mask)
    # With geometry too, the object's pixels are those of the moved object, background is texture.
    both = Augment(rotation_deg=90.0, translation_frac=0.0, zoom=(1.0, 1.0), mirror_prob=0.0,
                   background_prob=1.0)
    out = both.apply(np.random.default_rng(3), grasps, rgb=rgb, mask=mask)
    plain = replace(both, background_prob=0.0).apply(np.random.default_rng(3), grasps, rgb=rgb, mask=mask)
    assert np.array_equal(out.matrix, plain.matrix)
    assert np.array_equal(out.rgb[out.mask], plain.rgb[plain.mask])
    assert np.any(out.rgb != plain.rgb, axis=-1)[~out.mask].mean() > 0.9


def test_background_from_a_folder_of_images(tmp_path):
    colours = [(255, 0, 0), (0, 0, 255)]
    for i, c in enumerate(colours):
        Image.fromarray(np.full((60, 90, 3), c, np.uint8)).save(tmp_path / f"bg{i}.png")
    rgb, _, mask, grasps = drawn_scene()
    aug = Augment(0.0, 0.0, (1.0, 1.0), 0.0, background_prob=1.0, background_source=str(tmp_path))
    seen = set()
    for seed in range(8):
        out = aug.apply(np.random.default_rng(seed), grasps, rgb=rgb, mask=mask)
        background = {tuple(p) for p in out.rgb[~mask]}
        assert len(background) == 1 and background <= set(colours)
        seen |= background
        assert np.array_equal(out.rgb[mask], rgb[mask])
    assert seen == set(colours)
    (tmp_path / "empty").mkdir()
    bad = Augment(0.0, 0.0, (1.0, 1.0), 0.0, background_prob=1.0, background_source=str(tmp_path / "empty"))
    with pytest.raises(DataError, match="no background images"):
        bad.apply(np.random.default_rng(0), grasps, rgb=rgb, mask=mask)


def test_procedural_textures_are_seeded_and_varied():
    a = procedural_texture(np.random.default_rng(5), 64)
    assert a.shape == (64, 64, 3) and a.dtype == np.uint8
    assert np.array_equal(a, procedural_texture(np.random.default_rng(5), 64))
    textures = [procedural_texture(np.random.default_rng(s), 64) for s in range(6)]
    assert all(t.std() > 2 for t in textures)  # not flat
    means = {tuple(np.round(t.reshape(-1, 3).mean(axis=0))) for t in textures}
    assert len(means) == 6


def test_augmentation_is_deterministic_for_a_seed():
    rgb, depth, mask, grasps = drawn_scene()
    aug = Augment(background_prob=1.0)
    a = aug.apply(np.random.default_rng(11), grasps, rgb=rgb, depth=depth, mask=mask)
    b = aug.apply(np.random.default_rng(11), grasps, rgb=rgb, depth=depth, mask=mask)
    c = aug.apply(np.random.default_rng(12), grasps, rgb=rgb, depth=depth, mask=mask)
    for x, y in ((a.rgb, b.rgb), (a.depth, b.depth), (a.mask, b.mask), (a.grasps, b.grasps)):
        assert np.array_equal(x, y)
    assert not np.array_equal(a.rgb, c.rgb)
    # The geometric draw does not depend on which arrays are given (RGB, depth or RGB-D inputs).
    d = aug.apply(np.random.default_rng(11), grasps, depth=depth)
    assert np.array_equal(d.matrix, a.matrix) and np.array_equal(d.depth, a.depth)


def test_a_draw_that_loses_every_grasp_is_drawn_again():
    rgb, _, mask, _ = drawn_scene()
    edge = np.array([[3.0, 3.0, 0.0, 6.0, 3.0]])
    far = Augment(rotation_deg=0.0, translation_frac=0.45, zoom=(1.0, 1.0), mirror_prob=0.0,
                  background_prob=0.0)
    for seed in range(20):
        out = far.apply(np.random.default_rng(seed), edge, rgb=rgb, mask=mask)
        assert len(out.grasps) == 1
        assert -0.5 <= out.grasps[0, 0] <= S - 0.5 and -0.5 <= out.grasps[0, 1] <= S - 0.5


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="zoom"):
        Augment(zoom=(0.0, 1.0))
    with pytest.raises(ValueError, match="mirror_prob"):
        Augment(mirror_prob=1.5)
    with pytest.raises(ValueError, match="square"):
        Augment().apply(np.random.default_rng(0), np.zeros((0, 5)), rgb=np.zeros((4, 6, 3), np.uint8))
