"""The rectangle metric: is a predicted grasp rectangle close to one of the ground truth?

A prediction is correct when, for at least one ground-truth rectangle of its image,

* the angle difference modulo 180° is below ``angle_threshold`` (30°), and
* the Jaccard index (IoU) of the two rectangles is above ``iou_threshold`` (25%).

An image counts as correct in top-k accuracy when any of its k best-ranked predictions is correct
(the Jacquard paper and its peers report top-1).

Exact versus rasterised IoU
---------------------------
:func:`iou` is the exact area ratio of the two rectangles as polygons (shapely). GG-CNN and GR-ConvNet
instead rasterise both rectangles with ``skimage.draw.polygon`` — a pixel counts when its centre
(integer coordinates) lies inside *or on the boundary of* the polygon — and count pixels.
:func:`rasterised_iou` reproduces that (its own numpy port of scikit-image's crossing test, so
scikit-image is not needed). The two differ because pixel counting

* adds about half a pixel of boundary all round each rectangle (boundary pixels are included), which
  inflates small and thin rectangles most: a 10×20 rectangle covers 11×21 pixel centres;
* quantises: moving a rectangle by a fraction of a pixel changes its pixel set in steps (so the effect
  grows as images are scaled down);
* drops the parts of rectangles at negative coordinates (and beyond ``shape`` when given).

Decisions differ only for pairs whose IoU is near the threshold. Measured on random pairs — truths
with opening 20–180 px and jaw 10–80 px at any angle, predictions perturbed around them (centre offset
N(0, opening/4) per axis, angle ±30° uniform, each side ×0.6–1.4 uniform; 57% of pairs are correct) —
the exact and rasterised IoU give different decisions at 0.25 on

* 0.065% of pairs (13 of 20,000) at Jacquard's 1024-px scale; 0.47% of the pairs with exact IoU within
  ±0.05 of the threshold;
* 0.54% of pairs (217 of 40,000) at 300 px, the output size GG-CNN evaluates at (rectangles scaled by
  300/1024); 3.9% of the near-threshold pairs.

The coarser the grid, the more decisions flip, in both directions (98 of the 217 flips at 300 px made
a wrong prediction correct). The rate scales with the share of pairs near the threshold, so the ~1% of
the design notes and these figures are of the same order rather than directly comparable.
``tests/test_metrics.py::test_rasterised_disagreement`` reruns a small sample. Peers also accept an
angle difference *equal* to 30° (they reject ``> 30°``); here the paper's strict "< 30°" holds — the
two differ only on exact ties.

Speed: a ground-truth set is compared in bulk (:class:`TruthSet`). Truths are prefiltered by angle, by
area ratio (IoU can never exceed min(area)/max(area)) and by centre distance (two rectangles can only
overlap when their centres are closer than the sum of their half-diagonals) before any polygon is
intersected; the filters keep small safety margins so the result is identical to brute force.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import shapely

from jacquard.grasp import Grasp, angle_difference

IoUMethod = Literal["exact", "rasterised"]

DEFAULT_ANGLE_THRESHOLD = 30.0
DEFAULT_IOU_THRESHOLD = 0.25

# Safety margins of the prefilters: a truth is skipped only when it provably fails, whatever the
# last-bit rounding of the polygon intersection.
_DISTANCE_MARGIN_REL = 1e-9
_DISTANCE_MARGIN_ABS = 1e-9
_AREA_RATIO_MARGIN = 1e-9


def _params(grasps: Sequence[Grasp]) -> np.ndarray:
    """(N, 5) array of ``x, y, theta, opening, jaw``."""
    if len(grasps) == 0:
        return np.zeros((0, 5))
    return np.array([g.as_tuple() for g in grasps], dtype=float)


def _corners(params: np.ndarray) -> np.ndarray:
    """(N, 4, 2) corners, in the same order and with the same arithmetic as :meth:`Grasp.corners`."""
    t = np.radians(params[:, 2])
    c = params[:, None, 0:2]
    d = (np.stack([np.cos(t), np.sin(t)], axis=-1) * (params[:, 3:4] / 2.0))[:, None, :]
    p = (np.stack([-np.sin(t), np.cos(t)], axis=-1) * (params[:, 4:5] / 2.0))[:, None, :]
    signs_d = np.array([-1.0, -1.0, 1.0, 1.0])[None, :, None]
    signs_p = np.array([-1.0, 1.0, 1.0, -1.0])[None, :, None]
    return c + signs_d * d + signs_p * p


def _angle_differences(theta: float, thetas: np.ndarray) -> np.ndarray:
    """Vectorised :func:`jacquard.grasp.angle_difference` (the same fmod arithmetic)."""
    d = np.abs(np.fmod(theta - thetas, 180.0))
    return np.minimum(d, 180.0 - d)


def _polygons(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shapely polygons and areas of rectangles; non-finite rectangles get None and area 0."""
    polygons = np.full(len(params), None, dtype=object)
    areas = np.zeros(len(params))
    finite = np.isfinite(params).all(axis=1)
    if finite.any():
        polygons[finite] = shapely.polygons(_corners(params[finite]))
        areas[finite] = shapely.area(polygons[finite])
    return polygons, areas


def _check_thresholds(angle_threshold: float, iou_threshold: float) -> None:
    if not 0.0 <= iou_threshold <= 1.0:
        raise ValueError(f"iou_threshold must be in [0, 1], got {iou_threshold}")
    if not angle_threshold >= 0.0:
        raise ValueError(f"angle_threshold must be >= 0, got {angle_threshold}")


def _exact_ious(pred_poly, pred_area: float, polygons: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Exact IoUs of one prediction polygon with several truth polygons (all non-degenerate)."""
    if len(polygons) == 0:
        return np.zeros(0)
    inter = shapely.area(shapely.intersection(pred_poly, polygons))
    union = pred_area + areas - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


# --- single pairs ---------------------------------------------------------------------------------


def iou(a: Grasp, b: Grasp) -> float:
    """Exact intersection over union of two rectangles (0 when either has zero area)."""
    polygons, areas = _polygons(_params([a, b]))
    if areas[0] <= 0 or areas[1] <= 0:
        return 0.0
    return float(_exact_ious(polygons[0], areas[0], polygons[1:], areas[1:])[0])


def polygon_pixels(
    corners: np.ndarray | Grasp, shape: tuple[int, int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the pixels a polygon covers, as ``skimage.draw.polygon`` returns them.

    ``corners`` is an (N, 2) array of ``(x, y)`` = (column, row) vertices, or a :class:`Grasp`. A pixel
    is covered when its centre (integer coordinates) is inside the polygon or on its boundary
    (scikit-image's crossing-number test with vertex and edge detection). Pixels at negative
    coordinates are never returned, nor, when ``shape`` is given, pixels beyond it.
    """
    pts = corners.corners() if isinstance(corners, Grasp) else np.asarray(corners, dtype=float)
    if not np.isfinite(pts).all():
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    r0, c0 = int(max(0.0, pts[:, 1].min())), int(max(0.0, pts[:, 0].min()))
    r1, c1 = math.ceil(pts[:, 1].max()), math.ceil(pts[:, 0].max())
    if shape is not None:
        r1, c1 = min(shape[0] - 1, r1), min(shape[1] - 1, c1)
    if r1 < r0 or c1 < c0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    rr, cc = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
    inside = _points_in_polygon(pts[:, 0], pts[:, 1], cc.astype(float), rr.astype(float))
    return rr[inside].astype(np.intp), cc[inside].astype(np.intp)


def _points_in_polygon(xp: np.ndarray, yp: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Inside-or-on-boundary test of many points (O'Rourke's crossing test, as scikit-image's)."""
    eps = 1e-12
    vertex = np.zeros(x.shape, dtype=bool)
    r_cross = np.zeros(x.shape, dtype=np.int64)
    l_cross = np.zeros(x.shape, dtype=np.int64)
    x1, y1 = xp[-1] - x, yp[-1] - y
    for i in range(len(xp)):
        x0, y0 = xp[i] - x, yp[i] - y
        vertex |= (np.abs(x0) < eps) & (np.abs(y0) < eps)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (x0 * y1 - x1 * y0) / (y1 - y0)
        r_cross += ((y0 > 0) != (y1 > 0)) & (t > 0)
        l_cross += ((y0 < 0) != (y1 < 0)) & (t < 0)
        x1, y1 = x0, y0
    # Odd right crossings: inside; right and left parities differ: on an edge.
    return vertex | (r_cross % 2 == 1) | (l_cross % 2 == 1)


def rasterised_iou(a: Grasp, b: Grasp, shape: tuple[int, int] | None = None) -> float:
    """IoU of the two rectangles' pixel sets, as GG-CNN / GR-ConvNet compute it.

    Their ``GraspRectangle.iou`` rasterises without a shape (``shape=None``, the default here); pass
    ``shape`` to also drop pixels beyond the image.
    """
    ra, ca = polygon_pixels(a, shape)
    rb, cb = polygon_pixels(b, shape)
    width = int(max(ca.max(initial=-1), cb.max(initial=-1))) + 1
    ka, kb = ra * width + ca, rb * width + cb
    union = len(np.union1d(ka, kb))
    if union == 0:
        return 0.0
    return len(np.intersect1d(ka, kb, assume_unique=True)) / union


# --- a ground-truth set ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Match:
    """The ground-truth rectangle a prediction matched best (highest IoU among those passing)."""

    index: int
    truth: Grasp
    iou: float
    angle_difference: float


@dataclass
class TruthSet:
    """The ground-truth rectangles of one image, prepared for many comparisons.

    Building one costs a few microseconds per rectangle; reuse it for all predictions of the image.
    """

    grasps: Sequence[Grasp]
    params: np.ndarray = field(init=False, repr=False)
    polygons: np.ndarray = field(init=False, repr=False)
    areas: np.ndarray = field(init=False, repr=False)
    half_diagonals: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.grasps = list(self.grasps)
        self.params = _params(self.grasps)
        self.polygons, self.areas = _polygons(self.params)
        self.half_diagonals = 0.5 * np.hypot(self.params[:, 3], self.params[:, 4])

    def __len__(self) -> int:
        return len(self.grasps)

    def candidates(
        self,
        pred: Grasp,
        angle_threshold: float = DEFAULT_ANGLE_THRESHOLD,
        iou_threshold: float = DEFAULT_IOU_THRESHOLD,
        prefilter: bool = True,
        exact: bool = True,
    ) -> np.ndarray:
        """Indices of the truths that pass the angle test and could pass the IoU test.

        ``prefilter`` adds the area-ratio and centre-distance bounds. They hold for the exact IoU only
        (``exact=True``): pixel counting can give overlap to rectangles that merely come close.
        """
        if len(self) == 0:
            return np.zeros(0, dtype=np.intp)
        keep = _angle_differences(pred.theta, self.params[:, 2]) < angle_threshold
        keep &= np.isfinite(self.params).all(axis=1)
        if exact:
            # Zero-area rectangles have exact IoU 0, which never passes a threshold >= 0.
            keep &= self.areas > 0
        if prefilter and exact:
            pred_area = abs(pred.opening * pred.jaw)
            ratio = np.minimum(self.areas, pred_area) / np.maximum(np.maximum(self.areas, pred_area), 1e-300)
            keep &= ratio >= iou_threshold - _AREA_RATIO_MARGIN
            reach = (self.half_diagonals + 0.5 * math.hypot(pred.opening, pred.jaw)) * (
                1.0 + _DISTANCE_MARGIN_REL
            ) + _DISTANCE_MARGIN_ABS
            dist = np.hypot(self.params[:, 0] - pred.x, self.params[:, 1] - pred.y)
            keep &= dist <= reach
        return np.flatnonzero(keep)

    def ious(
        self,
        pred: Grasp,
        indices: np.ndarray,
        method: IoUMethod = "exact",
        shape: tuple[int, int] | None = None,
    ) -> np.ndarray:
        """IoUs of ``pred`` with the truths at ``indices``."""
        if method == "rasterised":
            return np.array([rasterised_iou(pred, self.grasps[i], shape) for i in indices], dtype=float)
        if method != "exact":
            raise ValueError(f"unknown IoU method {method!r} (expected 'exact' or 'rasterised')")
        pred_polys, pred_areas = _polygons(_params([pred]))
        pred_poly, pred_area = pred_polys[0], pred_areas[0]
        if pred_area <= 0:
            return np.zeros(len(indices))
        return _exact_ious(pred_poly, pred_area, self.polygons[indices], self.areas[indices])


def _truth_set(truths: Sequence[Grasp] | TruthSet) -> TruthSet:
    return truths if isinstance(truths, TruthSet) else TruthSet(truths)


def match(
    pred: Grasp,
    truths: Sequence[Grasp] | TruthSet,
    angle_threshold: float = DEFAULT_ANGLE_THRESHOLD,
    iou_threshold: float = DEFAULT_IOU_THRESHOLD,
    *,
    method: IoUMethod = "exact",
    shape: tuple[int, int] | None = None,
    prefilter: bool = True,
) -> Match | None:
    """The truth with the highest IoU among those that make ``pred`` correct, or None.

    ``method="rasterised"`` uses :func:`rasterised_iou` (peers' pixel counting, with ``shape``);
    ``prefilter=False`` compares with every truth (brute force, for checking).
    """
    _check_thresholds(angle_threshold, iou_threshold)
    ts = _truth_set(truths)
    idx = ts.candidates(pred, angle_threshold, iou_threshold, prefilter, exact=method == "exact")
    if len(idx) == 0:
        return None
    values = ts.ious(pred, idx, method, shape)
    best = int(np.argmax(values))
    if not values[best] > iou_threshold:
        return None
    i = int(idx[best])
    return Match(i, ts.grasps[i], float(values[best]), angle_difference(pred.theta, ts.grasps[i].theta))


def is_correct(
    pred: Grasp,
    truths: Sequence[Grasp] | TruthSet,
    angle_threshold: float = DEFAULT_ANGLE_THRESHOLD,
    iou_threshold: float = DEFAULT_IOU_THRESHOLD,
    *,
    method: IoUMethod = "exact",
    shape: tuple[int, int] | None = None,
    prefilter: bool = True,
) -> bool:
    """Whether ``pred`` is within ``angle_threshold`` degrees and above ``iou_threshold`` IoU of a truth.

    No truths: wrong.
    """
    found = match(
        pred, truths, angle_threshold, iou_threshold, method=method, shape=shape, prefilter=prefilter
    )
    return found is not None


# --- many images ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MetricResult:
    """Top-k rectangle-metric accuracy over a set of images."""

    n_images: int
    n_correct: int
    k: int = 1
    per_image: tuple[bool, ...] = ()

    @property
    def accuracy(self) -> float:
        """Fraction of correct images (NaN when there are no images)."""
        return self.n_correct / self.n_images if self.n_images else math.nan

    def to_dict(self) -> dict:
        return {
            "n_images": self.n_images,
            "n_correct": self.n_correct,
            "k": self.k,
            "accuracy": self.accuracy,
        }


def top_k_accuracy(
    predictions_per_image: Sequence[Sequence[Grasp]],
    truths_per_image: Sequence[Sequence[Grasp] | TruthSet],
    k: int = 1,
    angle_threshold: float = DEFAULT_ANGLE_THRESHOLD,
    iou_threshold: float = DEFAULT_IOU_THRESHOLD,
    *,
    method: IoUMethod = "exact",
    shape: tuple[int, int] | None = None,
) -> MetricResult:
    """Accuracy where an image is correct when any of its first ``k`` (ranked) predictions is.

    An image with no predictions or no truths is wrong.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if len(predictions_per_image) != len(truths_per_image):
        raise ValueError(
            f"{len(predictions_per_image)} prediction lists for {len(truths_per_image)} truth lists"
        )
    _check_thresholds(angle_threshold, iou_threshold)
    per_image = []
    for preds, truths in zip(predictions_per_image, truths_per_image, strict=True):
        ts = _truth_set(truths)
        per_image.append(
            any(
                is_correct(p, ts, angle_threshold, iou_threshold, method=method, shape=shape)
                for p in list(preds)[:k]
            )
        )
    return MetricResult(len(per_image), sum(per_image), k, tuple(per_image))
