"""The mask baseline: one grasp read off the object mask, no learning at all.

Every accuracy a detector reports here is printed beside this baseline on the same images, because on
single-object scenes it is already strong: a rectangle at the mask's centroid, closing along the mask's
minor axis (the eigenvector of the pixel covariance with the smaller eigenvalue), opening 1.2 × the
mask's width along that axis, and the jaw it is given: the pad the labels were tried with (the 2 cm
of pass 1 at the centroid's depth when evaluating a Jacquard dataset, :meth:`EvalData.pad_px
<jacquard.learn.evaluate.EvalData.pad_px>`; the model's jaw during training), else half the opening,
as GG-CNN turns a width into a rectangle.

The width is the mask's run through the centroid along the closing line
(:func:`jacquard.annotate.openings.closing_widths`, the same measure the annotation writes openings
from); when the centroid is in a hole or between two parts, the outer span across both sides; when
the line meets the mask on one side only, the mask's extent projected on the minor axis.

In a cluttered scene the baseline reads the mask of the largest object seen (most pixels in
``_instances.png``, :func:`largest_object`): the rule a robot without a detector would use.

Needs numpy only (no torch), so evaluation of other tools' predictions stays light.
"""

from __future__ import annotations

import math

import numpy as np

from jacquard.annotate.openings import closing_widths
from jacquard.grasp import Grasp, normalize_angle
from jacquard.masks import mask_axes

OPENING_PER_WIDTH = 1.2
JAW_PER_OPENING = 0.5


def largest_object(instances: np.ndarray) -> np.ndarray:
    """The mask of the object with the most pixels in an instance image (ties: the lower id); all
    False when no object is seen."""
    counts = np.bincount(np.asarray(instances, dtype=np.int64).ravel())
    counts[0] = 0  # the table
    if not counts.any():
        return np.zeros(np.shape(instances), bool)
    return np.asarray(instances) == int(np.argmax(counts))


def baseline_mask(scene) -> np.ndarray | None:
    """The mask the baseline grasps in a Jacquard scene (a ``JacquardScene``): its object mask, in a
    cluttered scene (one with ``_instances.png``) the largest object's; None without a mask. The one
    rule of evaluation and of training's held-out baseline."""
    if scene.has("instances"):
        return largest_object(scene.instances)
    return scene.mask if scene.has("mask") else None


def mask_baseline(mask: np.ndarray, jaw_px: float | None = None) -> Grasp | None:
    """The baseline grasp of one mask, in the mask's pixels, with jaw ``jaw_px`` (None: half the
    opening); None when the mask is empty."""
    mask = np.asarray(mask, dtype=bool)
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    cx, cy = float(xs.mean()), float(ys.mean())
    axes = mask_axes(mask)
    if axes is None:  # a single pixel
        theta = 0.0
    else:
        vx, vy = axes.minor
        theta = normalize_angle(math.degrees(math.atan2(vy, vx)))
    widths = closing_widths(mask, np.array([[cx, cy]]), np.array([theta]))
    width = float(widths.width_px[0])
    if not math.isfinite(width):
        t = math.radians(theta)
        along = (xs - cx) * math.cos(t) + (ys - cy) * math.sin(t)
        width = float(along.max() - along.min()) + 1.0
    opening = OPENING_PER_WIDTH * width
    return Grasp(cx, cy, theta, opening, jaw_px if jaw_px is not None else JAW_PER_OPENING * opening)
