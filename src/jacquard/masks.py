"""The principal axes of an object mask: where the object is and which way it lies in the image; and
how it is framed (its centroid's offset from the image centre, whether it reaches the border).

Shared by the mask baseline (it closes along the minor axis), the grasp-spread statistics (grasp
centres along the major axis), the long-object benchmark, framing (``jacquard.framing``) and the
framing statistics. Numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MaskAxes:
    """A mask's pixel centroid ``(x, y)`` and the eigen-decomposition of its pixels' covariance."""

    centroid: np.ndarray  # (2,) x, y in pixels
    offsets: np.ndarray  # (N, 2) every mask pixel's x, y minus the centroid
    variances: np.ndarray  # (2,) ascending: along the minor axis, then the major
    axes: np.ndarray  # (2, 2) columns: unit minor axis, unit major axis (x, y)

    @property
    def minor(self) -> np.ndarray:
        return self.axes[:, 0]

    @property
    def major(self) -> np.ndarray:
        return self.axes[:, 1]

    @property
    def aspect(self) -> float:
        """The ratio of the RMS extents along the major and the minor axis."""
        return float(np.sqrt(self.variances[1] / max(self.variances[0], 1e-12)))


def mask_axes(mask: np.ndarray) -> MaskAxes | None:
    """The principal axes of a boolean mask; None with fewer than two pixels."""
    rows, cols = np.nonzero(mask)
    if len(rows) < 2:
        return None
    pixels = np.stack([cols, rows], axis=1).astype(float)
    centroid = pixels.mean(axis=0)
    offsets = pixels - centroid
    variances, axes = np.linalg.eigh(np.cov(offsets.T))
    return MaskAxes(centroid, offsets, variances, axes)


def image_offset(mask: np.ndarray) -> tuple[float, float] | None:
    """The mask's centroid minus the image centre, as fractions of the image width and height (pixel
    centres at integers); None for an empty mask."""
    vs, us = np.nonzero(mask)
    if not len(us):
        return None
    h, w = mask.shape
    return float((us.mean() - (w - 1) / 2) / w), float((vs.mean() - (h - 1) / 2) / h)


def touches_border(mask: np.ndarray) -> bool:
    """Does the object reach the image's outermost rows or columns (so it may be cut off)?"""
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
