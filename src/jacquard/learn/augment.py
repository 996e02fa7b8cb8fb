"""Training-time augmentation: one affine map moves the image, its mask and its grasps together.

Geometry. Rotation, zoom, translation and mirroring are composed into one 3×3 matrix ``M`` on pixel
coordinates (pixel centres at integers, x right, y down, as ``Grasp``)::

    M = T(c + shift) · R(angle) · Z(zoom) · T(−c) · F

with ``c = ((S − 1)/2, (S − 1)/2)`` the image centre, ``R`` clockwise on screen for a positive angle
(as θ), ``Z`` a uniform zoom (> 1 enlarges) and ``F`` the left–right mirror ``x → S − 1 − x`` or the
identity. The image channels, the depth and the mask are resampled through ``M`` (OpenCV's
``warpAffine``, which uses the same pixel-centre convention), and every grasp through the same
matrix by :func:`transform_grasps`: its centre is mapped by ``M``, its closing direction by ``M``'s
linear part (so a mirror turns θ into 180° − θ, i.e. flips its sign modulo 180°, and a rotation adds
the angle), and its opening and jaw are scaled by the zoom. A grasp whose centre leaves the image is
dropped; a draw that would drop every grasp is drawn again (up to :data:`MAX_DRAWS` times, then the
geometry is left unchanged), so a training image never loses all its labels.

Pixels brought in from beyond the border repeat the edge pixel (``BORDER_REPLICATE``): the image
edge is table in Jacquard, and a reflected border could copy part of the object without its grasps.

Background replacement (as in the paper). With probability ``background_prob`` the RGB pixels
outside the (transformed) object mask are replaced by a texture: a procedural one
(:func:`procedural_texture`: mottled noise, stripes or tiles in two random colours, seeded) or, when
``background_source`` names a folder, a random square crop of one of its images. Only RGB changes:
depth is geometry, and a new table colour does not move the table, so depth is left as it is. An
image without a mask (Cornell) keeps its background.

Randomness comes only from the ``numpy.random.Generator`` passed to :meth:`Augment.apply`, and the
draws are made in the same order whatever arrays are given, so the same generator state gives the
same transform for RGB, depth and RGB-D inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from jacquard.errors import DataError

MAX_DRAWS = 10
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


# --- geometry -------------------------------------------------------------------------------------


def affine_matrix(size: int, angle_deg: float = 0.0, zoom: float = 1.0,
                  shift: tuple[float, float] = (0.0, 0.0), mirror: bool = False) -> np.ndarray:
    """The 3×3 pixel map of the module docstring for an ``size``×``size`` image."""
    c = (size - 1) / 2.0
    a = math.radians(angle_deg)
    ca, sa = math.cos(a), math.sin(a)
    flip = np.array([[-1.0, 0.0, size - 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]) if mirror else np.eye(3)
    to_centre = np.array([[1.0, 0.0, -c], [0.0, 1.0, -c], [0.0, 0.0, 1.0]])
    rotate_zoom = np.array([[zoom * ca, -zoom * sa, 0.0], [zoom * sa, zoom * ca, 0.0], [0.0, 0.0, 1.0]])
    back = np.array([[1.0, 0.0, c + shift[0]], [0.0, 1.0, c + shift[1]], [0.0, 0.0, 1.0]])
    return back @ rotate_zoom @ to_centre @ flip


def wrap_angle(theta_deg: np.ndarray) -> np.ndarray:
    """Grasp angles into (−90°, 90°] (vectorised ``jacquard.grasp.normalize_angle``)."""
    return 90.0 - np.mod(90.0 - np.asarray(theta_deg, dtype=float), 180.0)


def transform_grasps(grasps: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(N, 5) grasps ``x, y, θ°, opening, jaw`` mapped through a similarity ``matrix`` (3×3 or 2×3).

    Exact for rotations, uniform scales, translations and mirrors (any similarity); θ comes back in
    (−90°, 90°].
    """
    g = np.asarray(grasps, dtype=float).reshape(-1, 5)
    m = np.asarray(matrix, dtype=float)
    lin, t = m[:2, :2], m[:2, 2]
    scale = math.sqrt(abs(float(np.linalg.det(lin))))
    theta = np.radians(g[:, 2])
    d = np.stack([np.cos(theta), np.sin(theta)], axis=1) @ lin.T
    out = np.empty_like(g)
    out[:, :2] = g[:, :2] @ lin.T + t
    out[:, 2] = wrap_angle(np.degrees(np.arctan2(d[:, 1], d[:, 0])))
    out[:, 3:] = g[:, 3:] * scale
    return out


def centres_inside(grasps: np.ndarray, size: int) -> np.ndarray:
    """Boolean (N,): the grasp centre lies on the ``size``×``size`` image (within its pixels' extent)."""
    xy = np.asarray(grasps, dtype=float).reshape(-1, 5)[:, :2]
    return np.all((xy >= -0.5) & (xy <= size - 0.5), axis=1)


def warp(image: np.ndarray, matrix: np.ndarray, size: int, *, is_mask: bool = False) -> np.ndarray:
    """``image`` resampled through ``matrix`` (bilinear; a mask: bilinear then ≥ ½, zero outside)."""
    m = np.asarray(matrix, dtype=np.float64)[:2]
    if is_mask:
        out = cv2.warpAffine(image.astype(np.float32), m, (size, size), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        return out >= 0.5
    return cv2.warpAffine(image, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


# --- textures -------------------------------------------------------------------------------------


def _smooth_noise(rng: np.random.Generator, size: int, cycles: float) -> np.ndarray:
    """White noise low-passed to about ``cycles`` periods across the image, rescaled to [0, 1]."""
    spectrum = np.fft.rfft2(rng.standard_normal((size, size)))
    fy = np.fft.fftfreq(size) * size
    fx = np.fft.rfftfreq(size) * size
    k2 = fy[:, None] ** 2 + fx[None, :] ** 2
    x = np.fft.irfft2(spectrum * np.exp(-k2 / (2.0 * cycles**2)), s=(size, size))
    lo, hi = float(x.min()), float(x.max())
    return (x - lo) / (hi - lo) if hi > lo else np.zeros_like(x)


def procedural_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """A seeded (size, size, 3) uint8 background: mottled noise, stripes (wood-like) or tiles,
    in two random colours, with a fine grain. Cheap enough to draw one per training image."""
    kind = int(rng.integers(3))
    colours = rng.uniform(0.0, 255.0, (2, 3))
    yy, xx = np.mgrid[0:size, 0:size] / float(size)
    if kind == 0:
        t = _smooth_noise(rng, size, rng.uniform(2.0, 30.0))
    elif kind == 1:
        a = rng.uniform(0.0, math.pi)
        u = xx * math.cos(a) + yy * math.sin(a) + 0.1 * _smooth_noise(rng, size, 3.0)
        t = 0.5 + 0.5 * np.sin(2.0 * math.pi * rng.uniform(3.0, 25.0) * u)
    else:
        p = rng.uniform(3.0, 12.0)
        t = 0.85 * (np.mod(np.floor(xx * p) + np.floor(yy * p), 2.0)) + 0.15 * _smooth_noise(rng, size, 8.0)
    grain = rng.normal(0.0, rng.uniform(0.0, 8.0), (size, size, 1))
    image = colours[0] + (colours[1] - colours[0]) * t[..., None] + grain
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


@lru_cache(maxsize=8)
def background_files(folder: str) -> tuple[Path, ...]:
    """The image files of a background folder (sorted, any depth); a DataError when there are none."""
    root = Path(folder)
    if not root.is_dir():
        raise DataError(root, "background folder does not exist")
    files = tuple(sorted(p for p in root.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()))
    if not files:
        raise DataError(root, f"no background images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
    return files


def image_texture(rng: np.random.Generator, folder: str | Path, size: int) -> np.ndarray:
    """A random square crop (half to all of the short side) of a random image of ``folder``."""
    from PIL import Image, UnidentifiedImageError

    files = background_files(str(folder))
    path = files[int(rng.integers(len(files)))]
    try:
        with Image.open(path) as im:
            image = np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError) as e:
        raise DataError(path, f"cannot read background image: {e}") from None
    h, w = image.shape[:2]
    side = max(1, round(min(h, w) * rng.uniform(0.5, 1.0)))
    y0, x0 = int(rng.integers(h - side + 1)), int(rng.integers(w - side + 1))
    crop = np.ascontiguousarray(image[y0:y0 + side, x0:x0 + side])
    interpolation = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(crop, (size, size), interpolation=interpolation)


# --- the augmentation -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Augmented:
    """The arrays of one image after :meth:`Augment.apply` (those given; None stays None)."""

    rgb: np.ndarray | None
    depth: np.ndarray | None
    mask: np.ndarray | None
    grasps: np.ndarray  # (N, 5), only those whose centre stayed on the image
    matrix: np.ndarray  # 3×3, input pixels before → after


@dataclass(frozen=True)
class Augment:
    """Random training-time transforms (module docstring). ``Augment()`` is the default recipe;
    ``Augment.none()`` changes nothing."""

    rotation_deg: float = 180.0  # angle uniform in [−r, r]
    translation_frac: float = 0.1  # shift uniform in [−t, t]·S along each axis
    zoom: tuple[float, float] = (0.8, 1.25)  # zoom log-uniform in [lo, hi]
    mirror_prob: float = 0.5
    background_prob: float = 0.5
    background_source: str | None = None  # a folder of images; None: procedural textures

    def __post_init__(self) -> None:
        lo, hi = self.zoom
        if not 0 < lo <= hi:
            raise ValueError(f"zoom range must satisfy 0 < lo <= hi, got {self.zoom}")
        for name in ("mirror_prob", "background_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.rotation_deg < 0 or self.translation_frac < 0:
            raise ValueError("rotation_deg and translation_frac must be non-negative")

    @classmethod
    def none(cls) -> Augment:
        return cls(0.0, 0.0, (1.0, 1.0), 0.0, 0.0)

    def draw_matrix(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """One random geometric transform (always four draws from ``rng``, then the mirror's)."""
        angle = rng.uniform(-self.rotation_deg, self.rotation_deg)
        lo, hi = self.zoom
        zoom = math.exp(rng.uniform(math.log(lo), math.log(hi)))
        shift = rng.uniform(-self.translation_frac, self.translation_frac, 2) * size
        mirror = bool(rng.random() < self.mirror_prob)
        return affine_matrix(size, angle, zoom, (float(shift[0]), float(shift[1])), mirror)

    def apply(self, rng: np.random.Generator, grasps: np.ndarray, *, rgb: np.ndarray | None = None,
              depth: np.ndarray | None = None, mask: np.ndarray | None = None) -> Augmented:
        """Transform square arrays of one image (``rgb`` (S, S, 3) uint8, ``depth`` (S, S) float,
        ``mask`` (S, S) bool) and its (N, 5) ``grasps`` in their pixels."""
        arrays = [a for a in (rgb, depth, mask) if a is not None]
        if not arrays:
            raise ValueError("nothing to augment: give rgb, depth or mask")
        size = arrays[0].shape[0]
        if any(a.shape[:2] != (size, size) for a in arrays):
            raise ValueError(f"augmentation needs square arrays of one size, got {[a.shape for a in arrays]}")
        grasps = np.asarray(grasps, dtype=float).reshape(-1, 5)
        matrix, moved = np.eye(3), grasps
        for _ in range(MAX_DRAWS):
            candidate = self.draw_matrix(rng, size)
            g = transform_grasps(grasps, candidate)
            keep = centres_inside(g, size)
            if keep.any() or not len(grasps):
                matrix, moved = candidate, g[keep]
                break
        identity = np.allclose(matrix, np.eye(3))
        rgb_out = rgb if rgb is None or identity else warp(rgb, matrix, size)
        depth_out = depth if depth is None or identity else warp(depth, matrix, size)
        mask_out = mask if mask is None or identity else warp(mask, matrix, size, is_mask=True)
        replace = bool(rng.random() < self.background_prob)
        if replace and rgb_out is not None and mask_out is not None:
            texture = (image_texture(rng, self.background_source, size) if self.background_source
                       else procedural_texture(rng, size))
            rgb_out = np.where(mask_out[..., None], rgb_out, texture)
        return Augmented(rgb_out, depth_out, mask_out, moved, matrix)
