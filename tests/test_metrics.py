"""The rectangle metric: hand-computed cases, properties, prefilter == brute force, rasterised IoU."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from jacquard.grasp import Grasp, angle_difference
from jacquard.metrics import (
    MetricResult,
    TruthSet,
    iou,
    is_correct,
    match,
    polygon_pixels,
    rasterised_iou,
    top_k_accuracy,
)

# --- hand-computed cases --------------------------------------------------------------------------

BOX = Grasp(50.0, 50.0, 0.0, 10.0, 20.0)  # 10 px along x (closing), 20 px along y (jaw)


def test_identical_is_correct():
    assert iou(BOX, BOX) == pytest.approx(1.0)
    assert is_correct(BOX, [BOX])


def test_half_overlap_exact_iou():
    # Shifted by 5 px along the 10-px side: intersection 5×20 = 100, union 200 + 200 − 100 = 300.
    shifted = BOX.translated(5.0, 0.0)
    assert iou(BOX, shifted) == pytest.approx(1.0 / 3.0)
    assert is_correct(shifted, [BOX])


def test_disjoint_and_touching():
    assert iou(BOX, BOX.translated(10.0, 0.0)) == 0.0  # touching edges
    assert iou(BOX, BOX.translated(100.0, 0.0)) == 0.0


def test_ninety_degrees_apart_is_wrong_even_when_identical_area():
    square = Grasp(50, 50, 0, 20, 20)
    turned = Grasp(50, 50, 90, 20, 20)
    assert iou(square, turned) == pytest.approx(1.0)
    assert not is_correct(turned, [square])


def test_plus_and_minus_89_are_two_degrees_apart():
    a, b = Grasp(50, 50, 89, 40, 10), Grasp(50, 50, -89, 40, 10)
    assert angle_difference(a.theta, b.theta) == pytest.approx(2.0)
    assert iou(a, b) > 0.7
    assert is_correct(a, [b])
    m = match(a, [b])
    assert m is not None and m.angle_difference == pytest.approx(2.0)


def test_iou_threshold_boundary_is_strict():
    # Shift s along x: IoU = (10 − s) / (10 + s); s = 6 gives exactly 80 / 320 = 0.25.
    at = BOX.translated(6.0, 0.0)
    assert iou(BOX, at) == 0.25
    assert not is_correct(at, [BOX])
    assert is_correct(at, [BOX], iou_threshold=0.24)
    assert is_correct(BOX.translated(5.9, 0.0), [BOX])


def test_angle_threshold_boundary_is_strict():
    truth = Grasp(50, 50, 0, 40, 20)
    assert not is_correct(Grasp(50, 50, 30, 40, 20), [truth])
    assert is_correct(Grasp(50, 50, 29.99, 40, 20), [truth])
    assert is_correct(Grasp(50, 50, 30, 40, 20), [truth], angle_threshold=31)
    assert not is_correct(Grasp(50, 50, 10, 40, 20), [truth], angle_threshold=5)


def test_empty_truths_are_wrong():
    assert not is_correct(BOX, [])
    assert match(BOX, []) is None
    assert not is_correct(BOX, TruthSet([]))


def test_degenerate_rectangles_do_not_crash():
    line = Grasp(50, 50, 0, 0.0, 20)
    point = Grasp(50, 50, 0, 0.0, 0.0)
    assert iou(line, BOX) == 0.0 and iou(BOX, point) == 0.0 and iou(point, point) == 0.0
    assert not is_correct(line, [BOX, point], iou_threshold=0.0)
    assert not is_correct(BOX, [line, point], iou_threshold=0.0)
    assert iou(Grasp(math.nan, 50, 0, 10, 20), BOX) == 0.0
    assert not is_correct(BOX, [Grasp(math.nan, 50, 0, 10, 20)])
    rasterised_iou(line, BOX)  # pixels of a line: no crash


def test_match_returns_best_truth():
    truths = [BOX.translated(300, 0), BOX.translated(4, 0), BOX.translated(1, 0), BOX.rotated(60, (50, 50))]
    m = match(BOX, truths)
    assert m is not None
    assert m.index == 2 and m.truth == truths[2]
    assert m.iou == pytest.approx(9.0 / 11.0)


def test_thresholds_are_validated():
    with pytest.raises(ValueError, match="iou_threshold must be in"):
        is_correct(BOX, [BOX], iou_threshold=1.5)
    with pytest.raises(ValueError, match="k must be >= 1"):
        top_k_accuracy([[BOX]], [[BOX]], k=0)
    with pytest.raises(ValueError, match="1 prediction lists for 0 truth lists"):
        top_k_accuracy([[BOX]], [], k=1)


def test_top_k():
    far = BOX.translated(300, 300)
    preds = [[far, BOX], [BOX], [], [far, far, BOX]]
    truths = [[BOX], [BOX], [BOX], [BOX]]
    top1 = top_k_accuracy(preds, truths, k=1)
    assert isinstance(top1, MetricResult)
    assert (top1.n_images, top1.n_correct, top1.per_image) == (4, 1, (False, True, False, False))
    assert top1.accuracy == 0.25
    assert top_k_accuracy(preds, truths, k=2).n_correct == 2
    assert top_k_accuracy(preds, truths, k=3).n_correct == 3
    assert top_k_accuracy(preds, [[], [], [], []], k=3).n_correct == 0
    assert math.isnan(top_k_accuracy([], []).accuracy)
    assert top_k_accuracy(preds, truths, k=3).to_dict()["accuracy"] == 0.75


# --- properties -----------------------------------------------------------------------------------

coords = st.floats(-200, 1200, allow_nan=False)
grasps = st.builds(
    Grasp,
    x=coords,
    y=coords,
    theta=st.floats(-180, 180, allow_nan=False),
    opening=st.floats(1, 200, allow_nan=False),
    jaw=st.floats(1, 100, allow_nan=False),
)


@st.composite
def near_pairs(draw):
    """A truth and a prediction close enough to it that IoU is often near the threshold."""
    t = draw(grasps)
    p = Grasp(
        t.x + draw(st.floats(-1, 1)) * t.opening,
        t.y + draw(st.floats(-1, 1)) * t.jaw,
        t.theta + draw(st.floats(-45, 45)),
        t.opening * draw(st.floats(0.3, 2.0)),
        t.jaw * draw(st.floats(0.3, 2.0)),
    )
    return p, t


@settings(max_examples=60, deadline=None)
@given(near_pairs())
def test_iou_symmetric_and_bounded(pair):
    a, b = pair
    v = iou(a, b)
    assert 0.0 <= v <= 1.0 + 1e-12
    assert v == pytest.approx(iou(b, a), abs=1e-9)
    assert iou(a, a) == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(
    near_pairs(),
    st.floats(-180, 180),
    st.floats(-500, 500),
    st.floats(-500, 500),
    st.floats(0.2, 5.0),
)
def test_invariance_under_joint_similarity(pair, angle, dx, dy, factor):
    pred, truth = pair

    def move(g: Grasp) -> Grasp:
        return g.rotated(angle, (300.0, 200.0)).translated(dx, dy).scaled(factor, (10.0, -20.0))

    v = iou(pred, truth)
    assert iou(move(pred), move(truth)) == pytest.approx(v, abs=1e-7)
    # Decisions are invariant away from numerical ties at the thresholds.
    assume(abs(v - 0.25) > 1e-6)
    assume(abs(angle_difference(pred.theta, truth.theta) - 30.0) > 1e-6)
    assert is_correct(move(pred), [move(truth)]) == is_correct(pred, [truth])


def _brute_force_match(pred: Grasp, truths: list[Grasp]) -> tuple[int, float] | None:
    """The definition, one pair at a time with the scalar functions."""
    best = None
    for i, t in enumerate(truths):
        if angle_difference(pred.theta, t.theta) < 30.0:
            v = iou(pred, t)
            if v > 0.25 and (best is None or v > best[1]):
                best = (i, v)
    return best


@settings(max_examples=40, deadline=None)
@given(st.lists(near_pairs(), min_size=1, max_size=25), st.integers(0, 24))
def test_prefilter_equals_brute_force(pairs, which):
    truths = [t for _, t in pairs]
    pred = pairs[which % len(pairs)][0]
    ts = TruthSet(truths)
    fast = match(pred, ts)
    slow = match(pred, ts, prefilter=False)
    assert fast == slow
    reference = _brute_force_match(pred, truths)
    if reference is None:
        assert fast is None
    else:
        assert fast is not None and fast.index == reference[0] and fast.iou == pytest.approx(reference[1])


def test_prefilter_equals_brute_force_many_truths():
    rng = np.random.default_rng(3)
    truths = [
        Grasp(*rng.uniform(0, 1024, 2), rng.uniform(-90, 90), rng.uniform(10, 200), rng.uniform(5, 80))
        for _ in range(400)
    ]
    ts = TruthSet(truths)
    n_correct = 0
    for i in range(150):
        t = truths[i]
        pred = Grasp(t.x + rng.normal(0, 20), t.y + rng.normal(0, 20), t.theta + rng.uniform(-40, 40), 60, 30)
        fast, slow = match(pred, ts), match(pred, ts, prefilter=False)
        assert fast == slow
        n_correct += fast is not None
        assert len(ts.candidates(pred)) <= len(ts.candidates(pred, prefilter=False))
    assert 10 < n_correct < 150  # both outcomes exercised


# --- rasterised IoU -------------------------------------------------------------------------------


def _skimage_polygon_reference(corners: np.ndarray) -> set[tuple[int, int]]:
    """Pixel-by-pixel port of skimage.draw.polygon (bounding box scan + O'Rourke point test)."""
    xp, yp = corners[:, 0], corners[:, 1]
    out = set()
    for r in range(int(max(0, yp.min())), math.ceil(yp.max()) + 1):
        for c in range(int(max(0, xp.min())), math.ceil(xp.max()) + 1):
            r_cross = l_cross = 0
            x1, y1 = xp[-1] - c, yp[-1] - r
            state = None
            for i in range(len(xp)):
                x0, y0 = xp[i] - c, yp[i] - r
                if abs(x0) < 1e-12 and abs(y0) < 1e-12:
                    state = "vertex"
                    break
                if (y0 > 0) != (y1 > 0) and (x0 * y1 - x1 * y0) / (y1 - y0) > 0:
                    r_cross += 1
                if (y0 < 0) != (y1 < 0) and (x0 * y1 - x1 * y0) / (y1 - y0) < 0:
                    l_cross += 1
                x1, y1 = x0, y0
            if state == "vertex" or (r_cross % 2) != (l_cross % 2) or r_cross % 2:
                out.add((r, c))
    return out


def test_rasterised_pixels_include_the_boundary():
    rr, cc = polygon_pixels(BOX)  # corners at x 45..55, y 40..60: 11 × 21 pixel centres
    assert len(rr) == 11 * 21
    assert (rr.min(), rr.max(), cc.min(), cc.max()) == (40, 60, 45, 55)
    # Same shift as the exact 1/3 case: 6 × 21 shared pixels of 11 × 21 each.
    assert rasterised_iou(BOX, BOX.translated(5.0, 0.0)) == pytest.approx(126 / 336)


@pytest.mark.parametrize("seed", range(4))
def test_rasterised_pixels_match_skimage_port(seed):
    rng = np.random.default_rng(seed)
    g = Grasp(*rng.uniform(5, 30, 2), rng.uniform(-90, 90), rng.uniform(2, 20), rng.uniform(2, 12))
    rr, cc = polygon_pixels(g)
    assert set(zip(rr.tolist(), cc.tolist(), strict=True)) == _skimage_polygon_reference(g.corners())


def test_rasterised_clips_to_image():
    corner = Grasp(0.0, 0.0, 0.0, 10.0, 10.0)  # three quarters at negative coordinates
    rr, cc = polygon_pixels(corner)
    assert len(rr) == 6 * 6 and rr.min() == 0 and cc.min() == 0
    rr, cc = polygon_pixels(Grasp(10, 10, 0, 10, 10), shape=(12, 13))
    assert rr.max() == 11 and cc.max() == 12
    assert rasterised_iou(Grasp(-50, -50, 0, 10, 10), Grasp(-50, -50, 0, 10, 10)) == 0.0
    assert is_correct(BOX, [BOX], method="rasterised")


def test_rasterised_disagreement():
    """Small rerun of the measurement in the metrics module docstring (300-px scale)."""
    rng = np.random.default_rng(0)
    n, differ = 400, 0
    for _ in range(n):
        o, j = rng.uniform(20, 180), rng.uniform(10, 80)
        x, y, t = rng.uniform(200, 824), rng.uniform(200, 824), rng.uniform(-90, 90)
        truth = Grasp(x, y, t, o, j)
        pred = Grasp(
            x + rng.normal(0, o / 4),
            y + rng.normal(0, o / 4),
            t + rng.uniform(-30, 30),
            o * rng.uniform(0.6, 1.4),
            j * rng.uniform(0.6, 1.4),
        )
        truth, pred = truth.scaled(300 / 1024), pred.scaled(300 / 1024)
        exact = is_correct(pred, [truth])
        differ += exact != is_correct(pred, [truth], method="rasterised")
    assert differ / n < 0.03  # 0.54% on 40,000 pairs; a few in 400 here
