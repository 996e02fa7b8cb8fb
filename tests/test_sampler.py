import numpy as np
import pytest

from jacquard.annotate.annotate import dedup_for
from jacquard.annotate.dedup import deduplicate
from jacquard.annotate.sampler import edge_pairs, probability_map, sample_candidates, sample_uniform
from jacquard.camera import jacquard_camera
from jacquard.config.annotate import AnnotationConfig, DedupConfig, SamplerConfig
from jacquard.grasp import Grasp, angle_difference


def box_scene(size=256, half=(0.03, 0.08), height=0.04):
    """Depth and mask of an axis-aligned box top (ignoring its sides) on the Jacquard plane."""
    cam = jacquard_camera(size)
    uv = cam.pixel_grid()
    rays = cam.rays(uv) @ cam.rotation.T
    t_top = (height - cam.position[2]) / rays[..., 2]
    top = cam.position + rays * t_top[..., None]
    mask = (np.abs(top[..., 0]) < half[0]) & (np.abs(top[..., 1]) < half[1])
    depth = np.where(mask, t_top, cam.plane_depth())
    return cam, depth, mask


def test_edge_pairs_span_the_graspable_side_only():
    cam, depth, mask = box_scene()
    pairs = edge_pairs(cam, depth, mask, SamplerConfig(), np.random.default_rng(0))
    assert len(pairs) > 20
    # 6 cm wide (graspable), 16 cm long (wider than the 10 cm gripper): all pairs cross the 6 cm side.
    px_6cm = 0.06 * cam.intrinsics.fx / np.median(depth[mask])
    assert np.median(pairs.distances) == pytest.approx(px_6cm, rel=0.1)
    assert np.all(np.abs(pairs.directions[:, 0]) > 0.9)
    assert mask[np.rint(pairs.midpoints[:, 1]).astype(int), np.rint(pairs.midpoints[:, 0]).astype(int)].all()
    pm = probability_map(pairs, mask.shape)
    assert pm.sum() == pytest.approx(1.0) and pm[~mask].sum() < 0.2


def test_candidates_are_aligned_wider_than_the_object_and_deterministic():
    cam, depth, mask = box_scene()
    cfg = SamplerConfig(candidates=400, uniform_fraction=0.1)
    a = sample_candidates(cam, depth, mask, cfg, np.random.default_rng(3))
    b = sample_candidates(cam, depth, mask, cfg, np.random.default_rng(3))
    assert a == b and len(a) == 400
    edge = a[:360]
    assert np.mean([angle_difference(g.theta, 0) < 20 for g in edge]) > 0.95
    px_6cm = 0.06 * cam.intrinsics.fx / np.median(depth[mask])
    # Written as real Jacquard writes them: 1.5 × the 6 cm width, not the gripper's opening ...
    assert np.median([g.opening for g in edge]) == pytest.approx(1.5 * px_6cm, rel=0.05)
    assert np.mean([g.opening > px_6cm for g in edge]) > 0.95
    # ... and never capped at the 10 cm gripper: uniform candidates along the 16 cm side are wider.
    px_10cm = 0.10 * cam.intrinsics.fx / depth.min()
    assert max(g.opening for g in a) > px_10cm
    jaw = 0.02 * cam.intrinsics.fx / np.median(depth[mask])
    assert np.median([g.jaw for g in a]) == pytest.approx(jaw, rel=0.02)
    # Values are stored as Jacquard files store them: 5 decimals.
    assert all(round(v, 5) == v for g in a for v in g.as_tuple())


def test_no_edges_falls_back_to_uniform_on_mask():
    cam = jacquard_camera(64)
    depth = cam.plane_depth()
    mask = np.zeros(depth.shape, bool)
    mask[20:30, 20:30] = True  # a mask with no height: no edges in depth
    cands = sample_candidates(cam, depth.copy(), mask, SamplerConfig(candidates=50, min_edge_height_m=10.0),
                              np.random.default_rng(0))
    assert len(cands) == 50
    assert all(19.5 <= g.x <= 30.5 and 19.5 <= g.y <= 30.5 for g in cands)


def test_uniform_baseline_covers_the_image():
    cam, depth, _ = box_scene(128)
    cands = sample_uniform(cam, depth, SamplerConfig(), np.random.default_rng(0), n=2000)
    xs = np.array([g.x for g in cands])
    assert xs.min() < 10 and xs.max() > 117


def test_uniform_on_mask_fits_the_opening_unless_the_width_mask_is_empty():
    """SGT's random floor on the object: the opening law's width across the box by default; an empty
    ``width_mask`` draws it as off the object, uniform from 1 cm to the gripper's 10 cm."""
    cam, depth, mask = box_scene(256)
    cfg = SamplerConfig()
    fitted = sample_uniform(cam, depth, cfg, np.random.default_rng(0), n=400, mask=mask)
    blind = sample_uniform(cam, depth, cfg, np.random.default_rng(0), n=400, mask=mask,
                           width_mask=np.zeros_like(mask))
    ppm = cam.intrinsics.fx / np.median(depth[mask])
    across = [g.opening / ppm for g in fitted if angle_difference(g.theta, 0) < 10]
    # Across the 6 cm side the law writes about 1.5 × 6 cm; the blind draw spreads over 1-10 cm.
    assert np.median(across) == pytest.approx(0.09, rel=0.1)
    blind_m = np.array([g.opening / ppm for g in blind])
    assert blind_m.min() == pytest.approx(0.01, abs=0.005) and blind_m.max() == pytest.approx(0.10, abs=0.005)
    assert np.median(blind_m) == pytest.approx(0.055, abs=0.01)
    assert all(mask[round(g.y), round(g.x)] for g in blind)


def test_dedup_hand_cases():
    cfg = DedupConfig(position_px=10, angle_deg=15, opening_px=20)
    g = [Grasp(100, 100, 0, 50, 20), Grasp(105, 100, 10, 60, 20),  # duplicate of 0
         Grasp(100, 100, 40, 50, 20),  # other angle
         Grasp(100, 100, 178, 55, 20),  # 2° from the first modulo 180: duplicate
         Grasp(130, 100, 0, 50, 20),  # elsewhere
         Grasp(100, 100, 0, 90, 20)]  # much wider
    assert deduplicate(g, cfg) == [0, 2, 4, 5]
    # Thresholds scale with the image width.
    assert deduplicate([Grasp(50, 50, 0, 25, 10), Grasp(54, 50, 0, 25, 10)], cfg, image_width=512) == [0]
    assert deduplicate([Grasp(50, 50, 0, 25, 10), Grasp(56, 50, 0, 25, 10)], cfg, image_width=512) == [0, 1]
    assert deduplicate([], cfg) == []


def test_dedup_within_objects_keeps_a_grasp_beside_another_objects():
    cfg = AnnotationConfig(dedup=DedupConfig(position_px=10, angle_deg=15, opening_px=20))
    instances = np.zeros((200, 200), np.uint16)
    instances[:, 90:100], instances[:, 100:110] = 1, 2  # two rods side by side
    a, b, c = Grasp(97, 100, 0, 15, 20), Grasp(103, 100, 0, 15, 20), Grasp(98, 105, 0, 15, 20)
    image = dedup_for(cfg, 1024, instances)  # the default: in the image
    assert image.add(a) and image.covers(b) and not image.add(b)
    per_object = dedup_for(cfg.model_copy(update={"dedup_within": "object"}), 1024, instances)
    assert per_object.add(a) and not per_object.covers(b)
    trial = per_object.copy()  # what greedy dedup would do, tried without changing the original
    assert trial.add(b) and not per_object.covers(b) and trial.covers(b)
    assert per_object.covers(c) and not per_object.add(c)  # on rod 1 again: a duplicate of a
    # One object: the image is the object, whatever the setting.
    one = dedup_for(cfg.model_copy(update={"dedup_within": "object"}), 1024, None)
    assert one.add(a) and not one.add(b)
