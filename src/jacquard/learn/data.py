"""A PyTorch dataset of grasp images: Jacquard (ours and the real one) and Cornell, at one input size.

Input geometry. Each image is cropped to the centred square of its short side and resized to
``S``×``S`` (default 224) with area averaging. A Jacquard image is square (1024² in the real data),
so it is only resized: the whole view, every object pixel and every grasp is kept (GG-CNN instead
crops 300 px around the centre, which cuts long objects). A Cornell image (640×480) loses 80
columns on each side, where its objects rarely are; grasps whose centre falls outside the crop are
dropped. Grasps follow exactly: ``x_in = (x_orig − x0 + ½)·scale − ½`` (and ``y``), openings and jaws
times ``scale``, θ unchanged (:meth:`Sample.to_original` inverts it, augmentation included).

Depth. Perfect or stereo depth of a Jacquard scene (metres); Cornell has one, its Kinect point cloud
as range in metres (``formats.cornell.depth_from_pcd``, holes inpainted as GG-CNN does), which both
``depth`` names give. Invalid stereo pixels (-1.0) are left out of the resize (a normalised
average of the valid ones) and the pixels with no valid source are inpainted
(``formats.cornell.inpaint_depth``). The network sees ``depth − median(depth)`` clipped to ±0.5 m:
the median is the table's depth in a Jacquard or Cornell view, which the object covers less than
half of, so the channel reads as height above the table whatever the camera's distance, and the
clip bounds a bad pixel. RGB is ``value/255 − 0.5``. RGB-D stacks R, G, B, then depth.

Determinism. Sample ``i`` of epoch ``e`` (``set_epoch``) is augmented with
``numpy.random.default_rng([seed, e, i])``: the same in any process, worker or order.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from jacquard.config.learn import DATASET_FORMATS, DEPTHS, INPUT_KINDS
from jacquard.errors import DataError
from jacquard.formats.cornell import CornellDataset, CornellSample, inpaint_depth
from jacquard.formats.jacquard import STEREO_INVALID, JacquardDataset, JacquardScene
from jacquard.grasp import Grasp
from jacquard.learn.augment import Augment, centres_inside, transform_grasps
from jacquard.learn.baseline import baseline_mask

log = logging.getLogger(__name__)

CHANNELS = {"rgb": 3, "depth": 1, "rgbd": 4}
DEFAULT_SIZE = 224
DEPTH_CLIP_M = 0.5
CORNELL_OBJECTS_FILE = "z.txt"
CACHED_BYTES_PER_PIXEL = 8  # RGB (3) + depth (4) + mask (1) of one input pixel, as GraspDataset caches it


# --- listing --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageRef:
    """One image of a dataset, before loading."""

    root: str  # dataset root
    fmt: str  # "jacquard" | "cornell"
    name: str  # scene/image name: "<k>_<objid>" (Jacquard), "pcd0100" (Cornell)
    object_id: str  # what object-wise splits group by


def list_images(root: str | Path, fmt: str = "jacquard") -> list[ImageRef]:
    """Every labelled image under ``root``, sorted by name. DataError when there is none.

    Jacquard: the scenes ``JacquardDataset`` finds (by their ``grasps.txt``), grouped by object folder.
    Cornell: the ``pcd*cpos.txt`` samples, grouped by the object of Cornell's ``z.txt`` (lines
    ``<image number> <object id> ...``, found anywhere under the root) when there is one; without it
    every image is its own object, so an object-wise split is image-wise (a warning says so).
    """
    if fmt not in DATASET_FORMATS:
        raise ValueError(f"format must be one of {', '.join(DATASET_FORMATS)}, got {fmt!r}")
    root_s = str(root)
    if fmt == "jacquard":
        refs = [ImageRef(root_s, fmt, s.name, s.obj_id) for s in JacquardDataset(root).scenes()]
    else:
        samples = CornellDataset(root).samples
        objects = cornell_objects(Path(root))
        if objects is None:
            log.warning("%s: no Cornell %s object list; each image counts as its own object",
                        root, CORNELL_OBJECTS_FILE)
        refs = []
        for s in samples:
            number = int(s.id[3:])
            obj = objects.get(number) if objects is not None else None
            refs.append(ImageRef(root_s, fmt, s.id, f"object-{obj}" if obj is not None else s.id))
    if not refs:
        raise DataError(root, f"no labelled images found (is this a {fmt} dataset root?)")
    return sorted(refs, key=lambda r: r.name)


def cornell_objects(root: Path) -> dict[int, str] | None:
    """Image number → object id from Cornell's ``z.txt``, or None when the root has none."""
    found = sorted(root.rglob(CORNELL_OBJECTS_FILE))
    if not found:
        return None
    path = found[0]
    out: dict[int, str] = {}
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) < 2 or not re.fullmatch(r"\d+", tokens[0]):
            raise DataError(path, f"expected '<image number> <object id> ...', got {line.strip()!r}", lineno)
        out[int(tokens[0])] = tokens[1]
    return out


# --- samples --------------------------------------------------------------------------------------


@dataclass
class Sample:
    """One image as the network sees it, with its grasps in the same (input) pixels."""

    image: torch.Tensor  # (C, S, S) float32, normalised (module docstring)
    grasps: np.ndarray  # (N, 5) float64: x, y, theta_deg, opening, jaw in input pixels
    mask: np.ndarray | None  # (S, S) bool mask the baseline grasps (baseline.baseline_mask), if any
    ref: ImageRef
    scale: float  # input px per original px: x_in = (x_orig − x0 + ½)·scale − ½ (before augmentation)
    offset: tuple[float, float]  # (x0, y0) of the square crop in original pixels
    augmentation: np.ndarray | None = field(default=None)  # 3×3 map, crop-resized px → input px

    def to_original(self, g: Grasp) -> Grasp:
        """A grasp in input pixels back in the original image's pixels (undoing any augmentation)."""
        m = original_to_input(self.scale, self.offset)
        if self.augmentation is not None:
            m = self.augmentation @ m
        x, y, theta, opening, jaw = transform_grasps(np.array(g.as_tuple()), np.linalg.inv(m))[0]
        return Grasp(float(x), float(y), float(theta), float(opening), float(jaw))

    def grasp_list(self) -> list[Grasp]:
        """The grasps as :class:`Grasp` objects (input pixels)."""
        return [Grasp(*map(float, row)) for row in self.grasps]


def original_to_input(scale: float, offset: tuple[float, float]) -> np.ndarray:
    """3×3 pixel map of the square crop at ``offset`` resized by ``scale``."""
    x0, y0 = offset
    return np.array([[scale, 0.0, (0.5 - x0) * scale - 0.5],
                     [0.0, scale, (0.5 - y0) * scale - 0.5],
                     [0.0, 0.0, 1.0]])


def grasp_array(grasps: Sequence[Grasp]) -> np.ndarray:
    return np.array([g.as_tuple() for g in grasps], dtype=float).reshape(-1, 5)


@dataclass
class _Base:
    """An image cropped and resized to the input size, before augmentation and normalisation."""

    rgb: np.ndarray | None  # (S, S, 3) uint8
    depth: np.ndarray | None  # (S, S) float32 metres, no hole
    mask: np.ndarray | None  # (S, S) bool
    grasps: np.ndarray  # (N, 5) input pixels
    scale: float
    offset: tuple[float, float]


def square_crop(shape: tuple[int, int]) -> tuple[int, int, int]:
    """(x0, y0, side) of the centred square of an image of ``shape`` (rows, columns)."""
    h, w = shape
    side = min(h, w)
    return (w - side) // 2, (h - side) // 2, side


def resize_image(image: np.ndarray, crop: tuple[int, int, int], size: int) -> np.ndarray:
    x0, y0, side = crop
    part = np.ascontiguousarray(image[y0:y0 + side, x0:x0 + side])
    return cv2.resize(part, (size, size), interpolation=cv2.INTER_AREA)


def resize_depth(depth: np.ndarray, valid: np.ndarray, crop: tuple[int, int, int], size: int,
                 path: str | Path) -> np.ndarray:
    """Area-average the valid depth pixels only; inpaint the input pixels that had none."""
    d = np.where(valid, depth, 0.0).astype(np.float32)
    weight = resize_image(valid.astype(np.float32), crop, size)
    total = resize_image(d, crop, size)
    holes = weight < 1e-3
    out = np.where(holes, 0.0, total / np.maximum(weight, 1e-3)).astype(np.float32)
    if holes.any():
        try:
            out = inpaint_depth(out, holes)
        except ValueError:
            raise DataError(path, "depth image has no valid pixel") from None
    return out


def resize_mask(mask: np.ndarray, crop: tuple[int, int, int], size: int) -> np.ndarray:
    return resize_image(mask.astype(np.float32), crop, size) >= 0.5


def normalise_rgb(rgb: np.ndarray) -> np.ndarray:
    """(S, S, 3) uint8 → (3, S, S) float32 in [−0.5, 0.5]."""
    return (np.transpose(rgb, (2, 0, 1)).astype(np.float32) / 255.0) - 0.5


def normalise_depth(depth: np.ndarray) -> np.ndarray:
    """(S, S) metres → (1, S, S) float32: minus the image's median, clipped to ±DEPTH_CLIP_M."""
    d = depth.astype(np.float32)
    return np.clip(d - np.float32(np.median(d)), -DEPTH_CLIP_M, DEPTH_CLIP_M)[None]


class GraspDataset(torch.utils.data.Dataset):
    """The images of ``refs`` as :class:`Sample` objects (module docstring for what is done to them).

    ``cache=True`` keeps each image's cropped and resized arrays in memory after its first load
    (``S²·CACHED_BYTES_PER_PIXEL`` bytes, 400 kB at 224 px), so epochs after the first read no file; off by
    default for datasets larger than memory. Bad files raise :class:`DataError` naming the file.
    """

    def __init__(self, refs: Sequence[ImageRef], input_kind: str = "rgbd", size: int = DEFAULT_SIZE,
                 depth: str = "perfect", augment: Augment | None = None, seed: int = 0, *,
                 cache: bool = False) -> None:
        if input_kind not in INPUT_KINDS:
            raise ValueError(f"input kind must be one of {', '.join(INPUT_KINDS)}, got {input_kind!r}")
        if depth not in DEPTHS:
            raise ValueError(f"depth must be one of {', '.join(DEPTHS)}, got {depth!r}")
        if size < 8:
            raise ValueError(f"input size must be at least 8 px, got {size}")
        self.refs = list(refs)
        self.input_kind = input_kind
        self.size = int(size)
        self.depth = depth
        self.augment = augment
        self.seed = int(seed)
        self.epoch = 0
        self.cache = cache
        self._bases: dict[int, _Base] = {}
        self._cornell: dict[str, dict[str, CornellSample]] = {}

    @property
    def channels(self) -> int:
        return CHANNELS[self.input_kind]

    def __len__(self) -> int:
        return len(self.refs)

    def set_epoch(self, epoch: int) -> None:
        """Draw epoch ``epoch``'s augmentations (the same ones every time for the same epoch)."""
        self.epoch = int(epoch)

    def rng(self, i: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.epoch, i])

    def __getitem__(self, i: int) -> Sample:
        if not 0 <= i < len(self.refs):
            raise IndexError(f"sample {i} of a dataset of {len(self.refs)}")
        base = self._base(i)
        rgb, depth, mask, grasps, matrix = base.rgb, base.depth, base.mask, base.grasps, None
        if self.augment is not None:
            out = self.augment.apply(self.rng(i), grasps, rgb=rgb, depth=depth, mask=mask)
            rgb, depth, mask, grasps, matrix = out.rgb, out.depth, out.mask, out.grasps, out.matrix
        parts = []
        if rgb is not None:
            parts.append(normalise_rgb(rgb))
        if depth is not None:
            parts.append(normalise_depth(depth))
        image = torch.from_numpy(np.ascontiguousarray(np.concatenate(parts, axis=0)))
        return Sample(image, np.array(grasps, dtype=np.float64), mask, self.refs[i], base.scale,
                      base.offset, matrix)

    def labels(self, i: int) -> np.ndarray:
        """Image ``i``'s grasps in input pixels, before augmentation."""
        return np.array(self._base(i).grasps, dtype=np.float64)

    def _base(self, i: int) -> _Base:
        base = self._bases.get(i) or self._load(self.refs[i])
        if self.cache:
            self._bases[i] = base
        return base

    # --- loading -----------------------------------------------------------------------------------
    def _load(self, ref: ImageRef) -> _Base:
        if ref.fmt == "jacquard":
            return self._load_jacquard(ref)
        if ref.fmt == "cornell":
            return self._load_cornell(ref)
        raise ValueError(f"unknown format {ref.fmt!r} of {ref.name}")

    def _finish(self, shape: tuple[int, int], rgb, depth, valid, depth_path, mask, grasps) -> _Base:
        crop = square_crop(shape)
        x0, y0, side = crop
        scale = self.size / side
        m = original_to_input(scale, (float(x0), float(y0)))
        g = transform_grasps(grasp_array(grasps), m)
        g = g[centres_inside(g, self.size)]
        return _Base(
            resize_image(rgb, crop, self.size) if rgb is not None else None,
            resize_depth(depth, valid, crop, self.size, depth_path) if depth is not None else None,
            resize_mask(mask, crop, self.size) if mask is not None else None,
            g, scale, (float(x0), float(y0)))

    def _load_jacquard(self, ref: ImageRef) -> _Base:
        scene: JacquardScene = JacquardDataset(ref.root).scene(ref.name)
        grasps = scene.grasps
        rgb = scene.rgb if self.input_kind in ("rgb", "rgbd") else None
        depth = valid = None
        depth_path = scene.path(f"{self.depth}_depth")
        if self.input_kind in ("depth", "rgbd"):
            depth = scene.perfect_depth if self.depth == "perfect" else scene.stereo_depth
            valid = np.isfinite(depth) & (depth > 0) & (depth != STEREO_INVALID)
        mask = baseline_mask(scene)
        shape = (rgb if rgb is not None else depth).shape[:2]
        return self._finish(shape, rgb, depth, valid, depth_path, mask, grasps)

    def _load_cornell(self, ref: ImageRef) -> _Base:
        if ref.root not in self._cornell:
            self._cornell[ref.root] = {s.id: s for s in CornellDataset(ref.root).samples}
        sample = self._cornell[ref.root].get(ref.name)
        if sample is None:
            raise DataError(ref.root, f"no Cornell sample {ref.name} under this root")
        rgb = sample.rgb() if self.input_kind in ("rgb", "rgbd") else None
        depth = valid = None
        if self.input_kind in ("depth", "rgbd"):
            depth = sample.depth()
            valid = np.isfinite(depth) & (depth > 0)
        shape = rgb.shape[:2] if rgb is not None else depth.shape
        return self._finish(shape, rgb, depth, valid, sample.pcd_path, None, sample.positive_grasps())


def first_jaws(grasps: np.ndarray) -> np.ndarray:
    """The jaw of each grasp position's first row: Jacquard writes a position's jaw variants as
    consecutive rows sharing x;y;θ;opening, the 2 cm jaw first; a Cornell rectangle is its own
    position."""
    g = np.asarray(grasps, dtype=np.float64).reshape(-1, 5)
    starts = np.ones(len(g), dtype=bool)
    starts[1:] = np.any(g[1:, :4] != g[:-1, :4], axis=1)
    return g[starts, 4]


def label_jaw(dataset: GraspDataset, limit: int = 64) -> float | None:
    """The median jaw of the labels' positions (:func:`first_jaws`) over up to ``limit`` images spread
    over the dataset, as a fraction of the input size; None when they hold no grasp. A detector that
    predicts no jaw of its own writes this one: the pad the labels were tried with, rather than a
    size read off the opening."""
    n = len(dataset)
    picked = sorted({int(i) for i in np.linspace(0, n - 1, min(limit, n))}) if n else []
    jaws = [first_jaws(dataset.labels(i)) for i in picked]
    every = np.concatenate(jaws) if jaws else np.zeros(0)
    return float(np.median(every)) / dataset.size if len(every) else None


# --- batches --------------------------------------------------------------------------------------


@dataclass
class Batch:
    """Samples stacked for a network: images as one tensor, grasps and masks per image."""

    images: torch.Tensor  # (B, C, S, S)
    grasps: list[np.ndarray]  # B arrays (N_i, 5), input pixels
    masks: list[np.ndarray | None]
    samples: list[Sample]

    def __len__(self) -> int:
        return len(self.samples)


def collate(samples: list[Sample]) -> Batch:
    """``torch.utils.data.DataLoader(..., collate_fn=collate)``."""
    if not samples:
        raise ValueError("cannot collate an empty batch")
    return Batch(torch.stack([s.image for s in samples]), [s.grasps for s in samples],
                 [s.mask for s in samples], list(samples))
