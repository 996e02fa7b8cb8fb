"""The Cornell grasp dataset: reader, writer, and conversion of its rectangles to :class:`Grasp`.

Layout (per image ``pcdXXXX``, in subfolders ``01/`` … ``10/`` of the root in the real dataset):

* ``pcdXXXXr.png``: RGB, 640×480;
* ``pcdXXXXcpos.txt`` / ``pcdXXXXcneg.txt``: positive / negative rectangles, one ``x y`` vertex per
  line (x column, y row, pixels), four lines per rectangle, rectangles concatenated. Rectangles with a
  NaN vertex occur (pcd0132, pcd0165) and are skipped;
* ``pcdXXXX.txt``: the point cloud, PCD v0.7 ASCII (``FIELDS x y z rgb index``), coordinates in
  millimetres, ``index = row·640 + col`` the pixel each point was seen at.

Depth images follow GG-CNN's ``DepthImage.from_pcd`` + ``inpaint``: each pixel gets the Euclidean
distance ``sqrt(x² + y² + z²)`` of its point (the last point wins if several share a pixel), converted
to metres; pixels without a point are holes, filled with OpenCV's Navier–Stokes inpainting on a
normalised image with a one-pixel reflected border (cv2 mishandles the image edge otherwise). Note
this is the *range* along the ray, not the planar z-depth Jacquard stores; ``mode="z"`` gives the z
coordinate instead.

Rectangles to grasps
--------------------
GG-CNN and GR-ConvNet read a Cornell rectangle ``p0 p1 p2 p3`` as: closing axis along the first edge
p0→p1, angle ``(atan2(-dy, dx) + π/2) mod π − π/2`` with ``(dx, dy) = p1 − p0`` (counter-clockwise,
as they negate y), length (gripper opening) ``|p0p1|``, width (jaw size) ``|p1p2|``, centre the mean
of the four points. jacquard's θ is clockwise on screen (y down), so the same rectangle here is
``Grasp(centre, θ = −their angle in degrees, opening = |p0p1|, jaw = |p1p2|)``, θ in (−90°, 90°].
``closing_edge="second"`` takes p1→p2 as the closing axis instead, for data annotated the other way.
Unlike GG-CNN, vertices are not rounded to integer pixels, and a malformed rectangle raises
:class:`DataError` instead of being skipped silently (only NaN rectangles are skipped, as GG-CNN's
``int(round(nan))`` failure skips them).
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from jacquard.errors import DataError
from jacquard.grasp import Grasp, normalize_angle

log = logging.getLogger(__name__)

CORNELL_SHAPE = (480, 640)  # rows, columns
MM_PER_M = 1000.0

ClosingEdge = Literal["first", "second"]
DepthMode = Literal["range", "z"]

_PCD_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_REQUIRED_FIELDS = ("x", "y", "z", "index")
_SAMPLE_RE = re.compile(r"^(pcd\d+)cpos\.txt$")


# --- rectangles ↔ grasps --------------------------------------------------------------------------


def _check_edge(closing_edge: str) -> None:
    if closing_edge not in ("first", "second"):
        raise ValueError(f"closing_edge must be 'first' or 'second', got {closing_edge!r}")


def rectangle_to_grasp(points: np.ndarray, closing_edge: ClosingEdge = "first") -> Grasp:
    """The grasp of a Cornell rectangle given as (4, 2) ``(x, y)`` vertices (see the module docstring)."""
    _check_edge(closing_edge)
    p = np.asarray(points, dtype=float)
    if p.shape != (4, 2):
        raise ValueError(f"a Cornell rectangle has 4 (x, y) vertices, got shape {p.shape}")
    along, across = (p[1] - p[0], p[2] - p[1]) if closing_edge == "first" else (p[2] - p[1], p[1] - p[0])
    theta = normalize_angle(math.degrees(math.atan2(along[1], along[0])))
    centre = p.mean(axis=0)
    return Grasp(float(centre[0]), float(centre[1]), theta, float(np.hypot(*along)), float(np.hypot(*across)))


def grasp_to_rectangle(grasp: Grasp, closing_edge: ClosingEdge = "first") -> np.ndarray:
    """(4, 2) Cornell vertices of a grasp; :func:`rectangle_to_grasp` inverts it."""
    _check_edge(closing_edge)
    c = grasp.center
    d = grasp.closing_direction * grasp.opening / 2.0
    j = grasp.jaw_direction * grasp.jaw / 2.0
    if closing_edge == "first":  # p0→p1 along the closing axis, p1→p2 along the jaws
        return np.array([c - d - j, c + d - j, c + d + j, c - d + j])
    return grasp.corners()  # p0→p1 is a jaw, p1→p2 runs along the closing axis


# --- rectangle files ------------------------------------------------------------------------------


def read_rectangle_points(path: str | Path) -> list[np.ndarray]:
    """The (4, 2) vertex arrays of a ``cpos``/``cneg`` file, skipping rectangles with NaN vertices.

    Blank lines are ignored. Raises :class:`DataError` for a missing file, a line that is not two
    numbers, or a last rectangle with fewer than four vertices.
    """
    path = Path(path)
    text = _read_text(path)
    vertices: list[tuple[float, float]] = []
    first_lines: list[int] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != 2:
            raise DataError(
                path, f"expected a vertex 'x y' (2 numbers), got {len(tokens)}: {line.strip()!r}", lineno
            )
        try:
            vertices.append((float(tokens[0]), float(tokens[1])))
        except ValueError:
            raise DataError(path, f"not a number in {line.strip()!r}", lineno) from None
        if len(vertices) % 4 == 1:
            first_lines.append(lineno)
    if len(vertices) % 4:
        raise DataError(
            path, f"rectangle has {len(vertices) % 4} of 4 vertices (file truncated?)", first_lines[-1]
        )
    rects = np.array(vertices, dtype=float).reshape(-1, 4, 2)
    kept = [r for r in rects if not np.isnan(r).any()]
    if len(kept) < len(rects):
        log.debug("%s: skipped %d rectangle(s) with NaN vertices", path, len(rects) - len(kept))
    return kept


def read_rectangles(path: str | Path, closing_edge: ClosingEdge = "first") -> list[Grasp]:
    """The grasps of a ``cpos``/``cneg`` file (NaN rectangles skipped)."""
    return [rectangle_to_grasp(r, closing_edge) for r in read_rectangle_points(path)]


def write_rectangles(
    path: str | Path, rectangles: Iterable[Grasp | np.ndarray], closing_edge: ClosingEdge = "first"
) -> Path:
    """Write grasps (or (4, 2) vertex arrays) as a Cornell ``cpos``/``cneg`` file."""
    path = Path(path)
    lines = []
    for r in rectangles:
        pts = grasp_to_rectangle(r, closing_edge) if isinstance(r, Grasp) else np.asarray(r, dtype=float)
        if pts.shape != (4, 2):
            raise ValueError(f"a Cornell rectangle has 4 (x, y) vertices, got shape {pts.shape}")
        lines.extend(f"{_fmt(x)} {_fmt(y)}" for x, y in pts)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{line}\n" for line in lines))
    return path


def _fmt(v: float) -> str:
    """Shortest text that reads back as the same float ("253", "319.7")."""
    text = repr(float(v))
    return text[:-2] if text.endswith(".0") else text


def _read_text(path: Path) -> str:
    try:
        return path.read_text()
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(path, f"cannot read: {e}") from None


# --- point clouds ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class PointCloud:
    """Points of a Cornell PCD file: ``points`` (N, 3) in millimetres, ``index`` the pixel of each."""

    points: np.ndarray
    index: np.ndarray
    rgb: np.ndarray  # PCD packs the colour's bytes into a float; kept as read

    def __len__(self) -> int:
        return len(self.index)


def _header_int(path: Path, lineno: int, key: str, values: list[str]) -> int:
    if len(values) != 1 or not values[0].isdigit():
        raise DataError(path, f"{key} must be one non-negative integer, got {' '.join(values)!r}", lineno)
    return int(values[0])


def read_pcd(path: str | Path) -> PointCloud:
    """Read an ASCII PCD v0.7 point cloud with at least the fields ``x y z index``.

    Raises :class:`DataError` (with the line) for a bad header, a binary PCD, a point line with the
    wrong number of values or a non-number, and a file with more or fewer points than ``POINTS``.
    """
    path = Path(path)
    lines = _read_text(path).splitlines()
    header: dict[str, list[str]] = {}
    at: dict[str, int] = {}  # header key -> line number
    data_start = None
    for lineno, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        key = tokens[0].upper()
        if key not in _PCD_KEYS:
            raise DataError(path, f"unexpected PCD header line {line.strip()!r}", lineno)
        header[key], at[key] = tokens[1:], lineno
        if key == "DATA":
            if tokens[1:] != ["ascii"]:
                raise DataError(
                    path, f"only 'DATA ascii' PCD files are supported, not {line.strip()!r}", lineno
                )
            data_start = lineno
            break
        if key in ("WIDTH", "HEIGHT", "POINTS"):
            _header_int(path, lineno, key, tokens[1:])
    if data_start is None:
        raise DataError(path, "PCD header has no 'DATA ascii' line")
    fields = header.get("FIELDS")
    if not fields:
        raise DataError(path, "PCD header has no FIELDS line")
    missing = [f for f in _REQUIRED_FIELDS if f not in fields]
    if missing:
        raise DataError(path, f"PCD FIELDS {' '.join(fields)!r} lack {' '.join(missing)!r}", at["FIELDS"])
    for key in ("SIZE", "TYPE", "COUNT"):
        if key in header and len(header[key]) != len(fields):
            message = f"PCD {key} has {len(header[key])} entries for {len(fields)} FIELDS"
            raise DataError(path, message, at[key])
    if any(c != "1" for c in header.get("COUNT", [])):
        raise DataError(
            path, f"only COUNT 1 fields are supported, got {' '.join(header['COUNT'])!r}", at["COUNT"]
        )
    if "POINTS" not in header:
        raise DataError(path, "PCD header has no POINTS line")
    n_points = int(header["POINTS"][0])
    if "WIDTH" in header and "HEIGHT" in header:
        width, height = int(header["WIDTH"][0]), int(header["HEIGHT"][0])
        if width * height != n_points:
            message = f"WIDTH {width} × HEIGHT {height} does not match POINTS {n_points}"
            raise DataError(path, message, at["POINTS"])

    rows: list[list[str]] = []
    row_lines: list[int] = []
    for lineno in range(data_start + 1, len(lines) + 1):
        tokens = lines[lineno - 1].split()
        if not tokens:
            continue
        if len(tokens) != len(fields):
            raise DataError(
                path, f"point has {len(tokens)} values, expected {len(fields)} ({' '.join(fields)})", lineno
            )
        rows.append(tokens)
        row_lines.append(lineno)
    if len(rows) != n_points:
        where = row_lines[-1] if row_lines else data_start
        raise DataError(path, f"header says POINTS {n_points} but the file holds {len(rows)} points", where)
    try:
        values = np.array(rows, dtype=float).reshape(len(rows), len(fields))
    except ValueError:
        values = _parse_rows_or_raise(path, rows, row_lines)
    col = {name: fields.index(name) for name in fields}
    index_f = values[:, col["index"]]
    bad = ~((index_f >= 0) & (index_f == np.round(index_f)))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(
            path, f"index must be a non-negative integer, got {rows[i][col['index']]!r}", row_lines[i]
        )
    rgb = values[:, col["rgb"]] if "rgb" in col else np.zeros(len(rows))
    points = values[:, [col["x"], col["y"], col["z"]]]
    return PointCloud(points, index_f.astype(np.int64), rgb)


def _parse_rows_or_raise(path: Path, rows: list[list[str]], row_lines: list[int]) -> np.ndarray:
    """Slow path after a failed bulk conversion: find the offending line and name it."""
    for tokens, lineno in zip(rows, row_lines, strict=True):
        for t in tokens:
            try:
                float(t)
            except ValueError:
                raise DataError(path, f"not a number: {t!r}", lineno) from None
    raise AssertionError("bulk float conversion failed but every value parses")  # pragma: no cover


def write_pcd(path: str | Path, points: np.ndarray, index: np.ndarray, rgb: np.ndarray | None = None) -> Path:
    """Write points (N, 3, millimetres) seen at pixels ``index`` as a Cornell-style ASCII PCD file."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    index = np.asarray(index).reshape(-1)
    rgb = np.zeros(len(points)) if rgb is None else np.asarray(rgb, dtype=float).reshape(-1)
    if not (len(points) == len(index) == len(rgb)):
        raise ValueError(f"{len(points)} points, {len(index)} indices and {len(rgb)} colours")
    n = len(points)
    header = [
        "# .PCD v.7 - Point Cloud Data file format",
        "FIELDS x y z rgb index",
        "SIZE 4 4 4 4 4",
        "TYPE F F F F U",
        "COUNT 1 1 1 1 1",
        f"WIDTH {n}",
        "HEIGHT 1",
        f"POINTS {n}",
        "DATA ascii",
    ]
    body = (
        f"{_fmt(x)} {_fmt(y)} {_fmt(z)} {_fmt(c)} {int(i)}"
        for (x, y, z), c, i in zip(points, rgb, index, strict=True)
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        f.writelines(f"{line}\n" for line in header)
        f.writelines(f"{line}\n" for line in body)
    return path


def depth_from_points(
    cloud: PointCloud,
    shape: tuple[int, int] = CORNELL_SHAPE,
    mode: DepthMode = "range",
    path: str | Path = "<points>",
) -> np.ndarray:
    """Depth image in metres from a point cloud, holes (pixels without a point) left at 0."""
    rows, cols = shape
    if len(cloud) and cloud.index.max() >= rows * cols:
        raise DataError(path, f"point index {int(cloud.index.max())} is outside a {cols}×{rows} image")
    if mode == "range":
        values = np.sqrt(np.sum(cloud.points**2, axis=1))
    elif mode == "z":
        values = cloud.points[:, 2].copy()
    else:
        raise ValueError(f"mode must be 'range' or 'z', got {mode!r}")
    depth = np.zeros(rows * cols)
    depth[cloud.index] = values / MM_PER_M  # numpy keeps the last write per pixel, as GG-CNN's loop
    return depth.reshape(shape)


def inpaint_depth(depth: np.ndarray, holes: np.ndarray | None = None, radius: int = 1) -> np.ndarray:
    """Fill holes (default: zeros and non-finite pixels) as GG-CNN does; float32 result.

    cv2.inpaint works on float32 images only in a small value range, so the image is scaled by its
    largest magnitude first, and padded by a reflected one-pixel border because cv2 handles the
    image edge badly. Raises ValueError when there is no valid pixel to inpaint from.
    """
    import cv2

    d = np.asarray(depth, dtype=np.float64)
    if holes is None:
        holes = (d == 0) | ~np.isfinite(d)
    holes = np.asarray(holes, dtype=bool)
    if not holes.any():
        return d.astype(np.float32)
    valid = ~holes
    if not valid.any():
        raise ValueError("depth image has no valid pixel to inpaint from")
    filled = np.where(valid, d, 0.0)
    scale = float(np.abs(filled[valid]).max()) or 1.0
    img = cv2.copyMakeBorder((filled / scale).astype(np.float32), 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    mask = cv2.copyMakeBorder(holes.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_DEFAULT)
    out = cv2.inpaint(img, mask, radius, cv2.INPAINT_NS)[1:-1, 1:-1].astype(np.float64) * scale
    return np.where(valid, d, out).astype(np.float32)


def depth_from_pcd(
    path: str | Path,
    shape: tuple[int, int] = CORNELL_SHAPE,
    inpaint: bool = True,
    mode: DepthMode = "range",
) -> np.ndarray:
    """Depth image (metres, float32) of a Cornell PCD file, holes inpainted unless ``inpaint=False``."""
    depth = depth_from_points(read_pcd(path), shape, mode, path)
    if not inpaint:
        return depth.astype(np.float32)
    try:
        return inpaint_depth(depth)
    except ValueError as e:
        raise DataError(path, str(e)) from None


# --- images ---------------------------------------------------------------------------------------


def read_rgb(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB image."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except (OSError, UnidentifiedImageError) as e:
        raise DataError(path, f"cannot read image: {e}") from None


def write_rgb(path: str | Path, rgb: np.ndarray) -> Path:
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(rgb, dtype=np.uint8), mode="RGB").save(path)
    return path


# --- the dataset ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class CornellSample:
    """One image of the dataset; every accessor reads its file when called (nothing is cached)."""

    id: str  # e.g. "pcd0100"
    folder: Path
    closing_edge: ClosingEdge = "first"
    shape: tuple[int, int] = CORNELL_SHAPE

    def _path(self, suffix: str) -> Path:
        return self.folder / f"{self.id}{suffix}"

    @property
    def rgb_path(self) -> Path:
        return self._path("r.png")

    @property
    def pcd_path(self) -> Path:
        return self._path(".txt")

    @property
    def positive_path(self) -> Path:
        return self._path("cpos.txt")

    @property
    def negative_path(self) -> Path:
        return self._path("cneg.txt")

    def rgb(self) -> np.ndarray:
        return read_rgb(self.rgb_path)

    def point_cloud(self) -> PointCloud:
        return read_pcd(self.pcd_path)

    def depth(self, inpaint: bool = True, mode: DepthMode = "range") -> np.ndarray:
        return depth_from_pcd(self.pcd_path, self.shape, inpaint, mode)

    def positive_grasps(self) -> list[Grasp]:
        return read_rectangles(self.positive_path, self.closing_edge)

    def negative_grasps(self) -> list[Grasp]:
        return read_rectangles(self.negative_path, self.closing_edge)


class CornellDataset(Sequence[CornellSample]):
    """The samples under a Cornell root, found by ``pcd*cpos.txt`` at any depth, sorted by id."""

    def __init__(
        self, root: str | Path, closing_edge: ClosingEdge = "first", shape: tuple[int, int] = CORNELL_SHAPE
    ) -> None:
        _check_edge(closing_edge)
        self.root = Path(root)
        if not self.root.is_dir():
            raise DataError(self.root, "Cornell root is not a directory")
        found = []
        for p in self.root.rglob("pcd*cpos.txt"):
            m = _SAMPLE_RE.match(p.name)
            if m:
                found.append(CornellSample(m.group(1), p.parent, closing_edge, shape))
        if not found:
            raise DataError(self.root, "no pcd*cpos.txt files found (is this a Cornell dataset root?)")
        self.samples = sorted(found, key=lambda s: (s.id, str(s.folder)))

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i):  # type: ignore[override]
        return self.samples[i]

    def __iter__(self) -> Iterator[CornellSample]:
        return iter(self.samples)

    @property
    def ids(self) -> list[str]:
        return [s.id for s in self.samples]


def write_sample(
    folder: str | Path,
    sample_id: str,
    *,
    rgb: np.ndarray | None = None,
    points: np.ndarray | None = None,
    index: np.ndarray | None = None,
    positives: Iterable[Grasp | np.ndarray] = (),
    negatives: Iterable[Grasp | np.ndarray] = (),
    closing_edge: ClosingEdge = "first",
) -> CornellSample:
    """Write one sample's files in the Cornell layout (RGB and point cloud only when given)."""
    if not re.fullmatch(r"pcd\d+", sample_id):
        raise ValueError(f"Cornell sample ids look like 'pcd0100', got {sample_id!r}")
    sample = CornellSample(sample_id, Path(folder), closing_edge)
    write_rectangles(sample.positive_path, positives, closing_edge)
    write_rectangles(sample.negative_path, negatives, closing_edge)
    if rgb is not None:
        write_rgb(sample.rgb_path, rgb)
    if points is not None:
        if index is None:
            raise ValueError("points need their pixel index")
        write_pcd(sample.pcd_path, points, index)
    return sample
