"""Grasp openings: the object's width along the closing line, and the opening Jacquard writes for it.

Real Jacquard does not write the gripper's opening. On the real samples its ``opening`` is 1.5 times
the object's width along the rectangle's closing line (median ratio 1.503 over 1,293 positions, the
same for every jaw size and in every width bin from 1 to 10 cm), in 1.5-px steps (98.8% of the
openings are multiples of 1.5 px), and 29% of the positions are wider than the 10 cm gripper
(docs/openings.md has the figures). This module measures that relation on any Jacquard root
(:func:`opening_figures`) and holds the law the sampler writes openings by (:class:`OpeningLaw`).

**Closing width.** For a rectangle centre ``c`` and closing direction ``d = (cos θ, sin θ)`` the
closing line is ``c + t·d``; it is sampled every ``step`` px (nearest pixel) and the mask read along
it. The width is the length, in pixels, of the run of mask pixels that contains the centre
(``kind == "on"``). When the centre is off the mask but the line meets the mask on both sides (the
centre is in a hole, a handle's eye, or between two parts), the grasp spans both sides: the width is
the outer span from the far end of the run nearest the centre on one side to the far end of the one
on the other (``kind == "gap"``; on the real samples 11.8% of the positions, and their ratios are
as tight around 1.5 as any); ``gap_reach`` bounds how far from the centre those runs may start.
Otherwise (the line meets the mask on one side at most) the width is NaN (``kind == "off"``).
A width in metres takes the perfect depth at the centre's pixel: ``w_m = w_px · z / f``. In a
scene of several objects the mask read is that of the object under the centre (its
``_instances.png`` id), the union of the objects for a centre between them (:func:`masks_by_object`).

**Written opening.** :class:`OpeningLaw` writes ``opening = r · width`` with ``r`` drawn from a
quantile function (default: exactly 1.5), rounded to multiples of ``quantum_px`` like the real
files, never capped. The simulation opens the gripper to
``jacquard.sim.gripper.GripperGeometry.pregrasp_half_opening`` of the opening (plus the margin, at
most the gripper's maximum): one function, reached through ``TrialScript.plan`` by annotation and
SGT alike, so a written opening above 10 cm is simulated at 10 cm in both.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jacquard.config.annotate import OpeningLaw
from jacquard.formats.jacquard import JacquardDataset, dataset_camera
from jacquard.grasp import Grasp

KIND_ON, KIND_GAP, KIND_OFF = 0, 1, 2
KINDS = ("on", "gap", "off")

# Quantiles of opening / closing width over the 1,293 grasp positions of the real samples (centres on
# the mask or in a gap), at probabilities 0, 5%, …, 100%, from ``opening_table`` on
# ../shared/jacquard-samples (docs/openings.md). The 0% and 100% entries are the 1% and 99%
# quantiles, so that a handful of odd positions (ratios 0.06 and 76) do not set the tails.
REAL_RATIO_QUANTILES: tuple[float, ...] = (
    0.12, 0.43, 0.99, 1.13, 1.29, 1.40, 1.45, 1.47, 1.48, 1.49, 1.50,
    1.51, 1.52, 1.53, 1.55, 1.57, 1.60, 1.67, 1.74, 2.13, 2.90,
)


@dataclass(frozen=True)
class ClosingWidths:
    """Closing-line widths of N rectangles: ``width_px`` (NaN when ``kind`` is off), ``kind`` (0 on,
    1 gap, 2 off: see the module docstring), and the run's ends ``lo``/``hi`` along the closing
    direction relative to the centre, in px (``lo <= 0 <= hi`` for on and gap)."""

    width_px: np.ndarray
    kind: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def __len__(self) -> int:
        return len(self.width_px)


def draw_ratios(law: OpeningLaw, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` ratios opening / width from the law's quantile function (one uniform draw each, in
    order, linear between the tabulated quantiles)."""
    q = np.asarray(law.ratio_quantiles, dtype=float)
    return np.interp(rng.random(n), np.linspace(0.0, 1.0, len(q)), q)


def written_openings(law: OpeningLaw, width_px: np.ndarray, ratios: np.ndarray,
                     image_width: int) -> np.ndarray:
    """Openings written for these widths and ratios (px), rounded to the law's quantum, not capped."""
    s = image_width / 1024.0
    o = np.asarray(width_px, dtype=float) * np.asarray(ratios, dtype=float)
    if law.quantum_px > 0:
        quantum = law.quantum_px * s
        o = np.rint(o / quantum) * quantum
    return np.maximum(o, law.min_opening_px * s)


def _side(on: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For samples ``on[:, k]`` at distances ``k`` steps from the centre along one side: the index one
    past the end of the first run (``q``) and whether there is a run starting within ``reach``."""
    k = on.shape[1]
    idx = np.arange(k)
    first = np.where(on.any(axis=1), np.argmax(on, axis=1), k)
    found = first <= reach
    after = ~on & (idx[None, :] >= first[:, None])
    q = np.where(after.any(axis=1), np.argmax(after, axis=1), k)
    return q, found


def closing_widths(mask: np.ndarray, centres: np.ndarray, thetas_deg: np.ndarray, step: float = 0.25,
                   gap_reach: np.ndarray | float | None = None, chunk: int = 512,
                   height: np.ndarray | None = None,
                   min_height: np.ndarray | float | None = None) -> ClosingWidths:
    """The mask run through each centre along its closing direction (see the module docstring).

    ``centres`` (N, 2) in pixels (x column, y row), ``thetas_deg`` (N,) in Jacquard's convention.
    ``gap_reach`` (px, scalar or per rectangle; None: unbounded) is how far from an off-mask centre
    the mask must resume on each side for a gap. Pixels outside the image are off the mask. With a
    ``height`` image and ``min_height`` (scalar or per rectangle), only mask pixels at least that
    high count: the contact width of :class:`OpeningLaw`.
    """
    mask = np.asarray(mask, dtype=bool)
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    thetas = np.asarray(thetas_deg, dtype=float).reshape(-1)
    n = len(centres)
    h, w = mask.shape
    width = np.full(n, np.nan)
    kind = np.full(n, KIND_OFF, dtype=np.int8)
    lo, hi = np.full(n, np.nan), np.full(n, np.nan)
    if n == 0 or not mask.any():
        return ClosingWidths(width, kind, lo, hi)
    vs, us = np.nonzero(mask)
    # Farthest a run can end from a centre: the far corner of the mask's bounding box.
    corners = np.array([[us.min() - 1, vs.min() - 1], [us.max() + 1, vs.max() + 1]], dtype=float)
    far = np.max(np.abs(centres[:, None, :] - corners[None, :, :]), axis=1)
    ksteps = int(np.ceil(np.hypot(far[:, 0], far[:, 1]).max() / step)) + 2
    reach = np.full(n, np.inf) if gap_reach is None else np.broadcast_to(
        np.asarray(gap_reach, dtype=float), (n,)).copy()
    if height is not None:
        height = np.asarray(height, dtype=float)
        floor = np.broadcast_to(np.asarray(-np.inf if min_height is None else min_height, dtype=float),
                                (n,))
    t = np.arange(ksteps) * step
    for a in range(0, n, chunk):
        sl = slice(a, min(n, a + chunk))
        c, th = centres[sl], np.radians(thetas[sl])
        d = np.stack([np.cos(th), np.sin(th)], axis=1)
        q, found = [], []
        for sign in (1.0, -1.0):
            u = np.rint(c[:, 0, None] + sign * d[:, 0, None] * t[None, :]).astype(np.int64)
            v = np.rint(c[:, 1, None] + sign * d[:, 1, None] * t[None, :]).astype(np.int64)
            inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
            on = np.zeros(u.shape, bool)
            on[inside] = mask[v[inside], u[inside]]
            if height is not None:
                high = np.zeros(u.shape, bool)
                high[inside] = height[v[inside], u[inside]] >= np.broadcast_to(
                    floor[sl, None], u.shape)[inside]
                on &= high
            qi, fi = _side(on, reach[sl] / step)
            centre_on = on[:, 0]  # the same sample on both sides
            q.append(qi)
            found.append(fi)
        both = found[0] & found[1]
        ok = centre_on | both
        # A run over samples p..q-1 reaches (q - 1/2)·step from the centre; the centre sample is
        # shared by both sides, so the two reaches add up to the run's length.
        hi_s = (q[0] - 0.5) * step
        lo_s = -(q[1] - 0.5) * step
        width[sl] = np.where(ok, hi_s - lo_s, np.nan)
        hi[sl] = np.where(ok, hi_s, np.nan)
        lo[sl] = np.where(ok, lo_s, np.nan)
        kind[sl] = np.where(centre_on, KIND_ON, np.where(both, KIND_GAP, KIND_OFF))
    return ClosingWidths(width, kind, lo, hi)


def closing_width_px(mask: np.ndarray, grasp: Grasp, step: float = 0.25,
                     gap_reach: float | None = None) -> float:
    """The closing-line width of one rectangle, in pixels (NaN when its centre is off the object).

    ``gap_reach`` defaults to half the rectangle's opening: the jaws must straddle both sides.
    """
    reach = grasp.opening / 2.0 if gap_reach is None else gap_reach
    return float(closing_widths(mask, np.array([[grasp.x, grasp.y]]), np.array([grasp.theta]), step,
                                reach).width_px[0])


def depth_at(depth: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Depth at the nearest pixel of each (x, y) (clipped to the image)."""
    h, w = depth.shape
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    u = np.clip(np.rint(xy[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(xy[:, 1]).astype(int), 0, h - 1)
    return np.asarray(depth, dtype=float)[v, u]


# --- figures over a dataset ---------------------------------------------------------------------
@dataclass(frozen=True)
class OpeningTable:
    """One row per grasp position (rows sharing x;y;θ;opening), over a whole dataset."""

    scene: np.ndarray  # scene name per position
    opening_px: np.ndarray
    width_px: np.ndarray  # NaN where the centre is off the object
    kind: np.ndarray  # 0 on, 1 gap, 2 off
    depth_m: np.ndarray  # perfect depth at the centre's pixel (NaN without a depth file)
    focal_px: np.ndarray
    jaws_cm: list[tuple[float, ...]]  # the position's jaw sizes, cm at the centre's depth

    @property
    def ratio(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.opening_px / self.width_px

    @property
    def opening_cm(self) -> np.ndarray:
        return self.opening_px * self.depth_m / self.focal_px * 100.0

    @property
    def width_cm(self) -> np.ndarray:
        return self.width_px * self.depth_m / self.focal_px * 100.0

    def __len__(self) -> int:
        return len(self.opening_px)


def _camera_focal(root: Path, width: int) -> float:
    return float(dataset_camera(root, width).intrinsics.fx)


def objects_under(instances: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """The object id (``_instances.png``, 0 on the table) at each centre's nearest pixel, centres
    outside the image clipped to its border."""
    h, w = instances.shape
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    u = np.clip(np.rint(centres[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(centres[:, 1]).astype(int), 0, h - 1)
    return instances[v, u]


def masks_by_object(instances: np.ndarray | None, mask: np.ndarray, centres: np.ndarray
                    ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(selection, mask) pairs that measure each centre on the object under it: the object's own
    mask in a scene of several objects (``instances``, 0 on the table), ``mask`` for a centre off
    every object (a gap between objects) and for every centre without ``instances``."""
    if instances is None:
        yield np.ones(len(centres), bool), mask
        return
    under = objects_under(instances, centres)
    for object_id in np.unique(under):
        yield under == object_id, mask if object_id == 0 else instances == object_id


def opening_table(dataset_root: str | Path, scenes: Iterable[str] | None = None,
                  step: float = 0.25) -> OpeningTable:
    """Every grasp position of a Jacquard root with its closing width and depth.

    The gap reach of each position is half its opening (the rectangle straddles both sides). The
    focal length comes from the root's ``dataset.json`` camera, else real Jacquard's.
    """
    root = Path(dataset_root)
    ds = JacquardDataset(root)
    chosen = None if scenes is None else set(scenes)
    cols: dict[str, list] = {k: [] for k in ("scene", "opening", "width", "kind", "depth", "focal")}
    jaws: list[tuple[float, ...]] = []
    focal: float | None = None
    for scene in ds.scenes():
        if chosen is not None and scene.name not in chosen:
            continue
        if not scene.has("grasps") or not scene.has("mask"):
            continue
        groups = scene.grasp_groups
        if not groups:
            continue
        mask = scene.mask
        if focal is None:
            focal = _camera_focal(root, mask.shape[1])
        xy = np.array([[g.x, g.y] for g in groups])
        opening = np.array([g.opening for g in groups])
        theta = np.array([g.theta for g in groups])
        width, kind = np.full(len(groups), np.nan), np.full(len(groups), KIND_OFF, dtype=np.int8)
        instances = scene.instances if scene.has("instances") else None
        for on, own in masks_by_object(instances, mask, xy):
            cw = closing_widths(own, xy[on], theta[on], step, opening[on] / 2.0)
            width[on], kind[on] = cw.width_px, cw.kind
        z = depth_at(scene.perfect_depth, xy) if scene.has("perfect_depth") else np.full(len(groups),
                                                                                          np.nan)
        cols["scene"] += [scene.name] * len(groups)
        cols["opening"].append(opening)
        cols["width"].append(width)
        cols["kind"].append(kind)
        cols["depth"].append(z)
        cols["focal"].append(np.full(len(groups), focal))
        jaws += [tuple(float(j * zi / focal * 100.0) for j in g.jaws)
                 for g, zi in zip(groups, z, strict=True)]

    def cat(k: str, dtype=float) -> np.ndarray:
        return np.concatenate(cols[k]).astype(dtype) if cols[k] else np.zeros(0, dtype)

    return OpeningTable(np.array(cols["scene"], dtype=object), cat("opening"), cat("width"),
                        cat("kind", np.int8), cat("depth"), cat("focal"), jaws)


def figures_of(table: OpeningTable, max_opening_m: float = 0.10) -> dict:
    """The summary figures of :func:`opening_figures` for a table."""
    ratio = table.ratio
    ok = np.isfinite(ratio)
    cm = table.opening_cm
    has_depth = np.isfinite(cm)
    # Strictly wider than the gripper: openings capped at it, rounded to 5 decimals, are not above.
    above = has_depth & (cm > max_opening_m * 100.0 * (1 + 1e-4))

    def q(p: float) -> float:
        return float(np.percentile(ratio[ok], p)) if ok.any() else float("nan")

    width_above = table.width_cm[above & ok]
    return {
        "positions": len(table),
        "positions_with_width": int(ok.sum()),
        "share_centre_on_mask": float(np.mean(table.kind == KIND_ON)) if len(table) else float("nan"),
        "share_centre_in_gap": float(np.mean(table.kind == KIND_GAP)) if len(table) else float("nan"),
        "share_centre_off": float(np.mean(table.kind == KIND_OFF)) if len(table) else float("nan"),
        "ratio_q10": q(10),
        "ratio_q25": q(25),
        "ratio_median": q(50),
        "ratio_q75": q(75),
        "ratio_q90": q(90),
        "share_above_10cm": float(above.sum() / has_depth.sum()) if has_depth.any() else float("nan"),
        "width_cm_median_above_10cm": float(np.median(width_above)) if len(width_above) else float("nan"),
        "opening_cm_median": float(np.median(cm[has_depth])) if has_depth.any() else float("nan"),
    }


def opening_figures(dataset_root: str | Path, scenes: Iterable[str] | None = None) -> dict:
    """Opening figures of a Jacquard-format root (ours or real), one value per grasp position.

    Keys: ``positions`` (grasp positions, i.e. distinct x;y;θ;opening), ``ratio_q25``,
    ``ratio_median``, ``ratio_q75`` (quartiles of opening / closing width over the positions whose
    centre is on the mask or in a gap), ``share_above_10cm`` (share of positions whose opening,
    at the centre's depth, exceeds 10 cm), and the extras ``positions_with_width``,
    ``share_centre_on_mask``, ``share_centre_in_gap``, ``share_centre_off``, ``ratio_q10``,
    ``ratio_q90``, ``width_cm_median_above_10cm``, ``opening_cm_median``. Real samples: quartiles
    1.404 / 1.503 / 1.565, 28.6% above 10 cm (docs/openings.md).
    """
    return figures_of(opening_table(dataset_root, scenes))
