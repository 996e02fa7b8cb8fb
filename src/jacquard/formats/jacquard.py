"""The Jacquard on-disk format: read it exactly as the real dataset is, write it so peers read it back.

Layout: ``<root>/<objid>/<k>_<objid>_<suffix>`` with the suffixes of :data:`SCENE_FILES`. Object ids
are ShapeNet ids (32 or, for some real objects, 31 hexadecimal characters); our own datasets use any
name without ``_`` or path separators. ``grasps.txt`` holds one grasp per line,
``x;y;theta;opening;jaw``. Rows that share ``x;y;theta;opening`` are consecutive: one grasp
position tried with several jaw sizes, the 2 cm jaw first.

What we write, and why:

* every line of ``grasps.txt`` ends with CRLF, as in the real data. GG-CNN and GR-ConvNet drop the
  last character of every line, so the last line must end with a newline too; Python's text mode
  turns CRLF into ``\\n`` for them.
* numbers with at most 5 decimals, trailing zeros dropped but one decimal kept (``27.0``), as in the
  real data.
* depth TIFFs as float32 with deflate compression (the real ones are LZW, which some readers
  cannot decode without an extra codec package; deflate needs none).
* masks as 8-bit PNG with values {0, 255}.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from jacquard.camera import Camera, jacquard_camera
from jacquard.errors import DataError
from jacquard.grasp import Grasp
from jacquard.io import (
    read_float_tiff,
    read_png,
    read_text,
    write_float_tiff,
    write_png,
    write_text_atomic,
)

SCENE_FILES = {
    "rgb": "RGB.png",
    "perfect_depth": "perfect_depth.tiff",
    "stereo_depth": "stereo_depth.tiff",
    "mask": "mask.png",
    "grasps": "grasps.txt",
    "scene": "scene.json",
    "instances": "instances.png",  # a scene of several objects: 16-bit object ids, 0 on the table
}
STEREO_INVALID = -1.0
CLUTTER_FOLDER = "clutter"  # the folder (and object id of the names) of every scene of several objects
_SCENE_RE = re.compile(r"^(\d+)_(.+)$")


def format_number(value: float, decimals: int = 5) -> str:
    """Jacquard's number style: up to ``decimals`` decimals, trailing zeros dropped, one kept."""
    s = f"{value:.{decimals}f}".rstrip("0")
    if s.endswith("."):
        s += "0"
    if s in ("-0.0", "-0"):
        s = "0.0"
    return s


def format_grasps(grasps: Iterable[Grasp], newline: str = "\r\n") -> str:
    return "".join(";".join(format_number(v) for v in g.as_tuple()) + newline for g in grasps)


def parse_grasps(text: str, path: str | Path = "<grasps>") -> list[Grasp]:
    """Parse ``x;y;theta;opening;jaw`` lines (CRLF or LF); blank lines are skipped."""
    grasps = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = line.split(";")
        if len(parts) != 5:
            raise DataError(path, f"expected 5 values 'x;y;theta;opening;jaw', got {len(parts)}", lineno)
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise DataError(path, f"not a number in {line!r}", lineno) from None
        if not all(np.isfinite(values)):
            raise DataError(path, f"non-finite value in {line!r}", lineno)
        if values[3] < 0 or values[4] < 0:
            raise DataError(path, f"negative opening or jaw in {line!r}", lineno)
        grasps.append(Grasp(*values))
    return grasps


@dataclass(frozen=True)
class GraspGroup:
    """One grasp position (x, y, θ, opening) with the jaw sizes that succeeded there, in file order."""

    x: float
    y: float
    theta: float
    opening: float
    jaws: tuple[float, ...]

    def grasps(self) -> list[Grasp]:
        return [Grasp(self.x, self.y, self.theta, self.opening, j) for j in self.jaws]


def group_grasps(grasps: Sequence[Grasp]) -> list[GraspGroup]:
    """Consecutive rows sharing x;y;θ;opening form one group (Jacquard's jaw variants)."""
    groups: list[GraspGroup] = []
    i = 0
    while i < len(grasps):
        key = grasps[i].as_tuple()[:4]
        j = i
        while j < len(grasps) and grasps[j].as_tuple()[:4] == key:
            j += 1
        groups.append(GraspGroup(*key, jaws=tuple(g.jaw for g in grasps[i:j])))
        i = j
    return groups


def scene_name(k: int, obj_id: str) -> str:
    return f"{k}_{obj_id}"


def parse_scene_name(name: str) -> tuple[int, str]:
    m = _SCENE_RE.match(name)
    if not m:
        raise ValueError(f"not a Jacquard scene name '<k>_<objid>': {name!r}")
    return int(m.group(1)), m.group(2)


class JacquardScene:
    """One scene of a Jacquard dataset. Files are read on first access and cached.

    Every image of a scene must have the same size (and the dataset's, when it sets one); a file
    that breaks this, or is missing, truncated or of the wrong type, raises :class:`DataError`
    naming it.
    """

    def __init__(self, folder: str | Path, k: int, obj_id: str, size: tuple[int, int] | None = None):
        self.folder = Path(folder)
        self.k = int(k)
        self.obj_id = obj_id
        self._size = size

    def __repr__(self) -> str:
        return f"JacquardScene({str(self.prefix)!r})"

    @property
    def name(self) -> str:
        return scene_name(self.k, self.obj_id)

    @property
    def prefix(self) -> Path:
        """Path prefix shared by the scene's files (``<folder>/<k>_<objid>``)."""
        return self.folder / self.name

    def path(self, kind: str) -> Path:
        return self.folder / f"{self.name}_{SCENE_FILES[kind]}"

    def has(self, kind: str) -> bool:
        return self.path(kind).is_file()

    def _check_size(self, kind: str, image: np.ndarray) -> np.ndarray:
        shape = image.shape[:2]
        if self._size is None:
            self._size = shape
        elif shape != tuple(self._size):
            raise DataError(self.path(kind), f"image is {shape[1]}×{shape[0]}, expected "
                            f"{self._size[1]}×{self._size[0]}")
        return image

    @cached_property
    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8."""
        return self._check_size("rgb", read_png(self.path("rgb"), channels=3))

    @cached_property
    def perfect_depth(self) -> np.ndarray:
        """(H, W) float32 planar depth in metres."""
        return self._check_size("perfect_depth", read_float_tiff(self.path("perfect_depth")))

    @cached_property
    def stereo_depth(self) -> np.ndarray:
        """(H, W) float32 metres; invalid pixels are exactly -1.0."""
        return self._check_size("stereo_depth", read_float_tiff(self.path("stereo_depth")))

    @cached_property
    def mask(self) -> np.ndarray:
        """(H, W) bool object mask."""
        raw = read_png(self.path("mask"), channels=1)
        return self._check_size("mask", raw) > 0

    @cached_property
    def instances(self) -> np.ndarray:
        """(H, W) uint16 object ids of a scene of several objects: 0 on the table, ``i`` where the
        object with ``id`` ``i`` in its scene.json is seen."""
        raw = read_png(self.path("instances"), channels=1)
        return self._check_size("instances", raw).astype(np.uint16)

    @cached_property
    def grasps(self) -> list[Grasp]:
        path = self.path("grasps")
        grasps = parse_grasps(read_text(path), path)
        if self._size is not None:
            h, w = self._size
            for lineno, g in enumerate(grasps, start=1):
                if not (-w <= g.x <= 2 * w and -h <= g.y <= 2 * h):
                    raise DataError(path, f"grasp centre ({g.x}, {g.y}) is far outside the image", lineno)
        return grasps

    @property
    def grasp_groups(self) -> list[GraspGroup]:
        return group_grasps(self.grasps)

    @cached_property
    def scene_info(self) -> dict:
        """The parsed ``scene.json`` (present in datasets we generate, absent in real Jacquard)."""
        path = self.path("scene")
        try:
            return json.loads(read_text(path))
        except json.JSONDecodeError as e:
            raise DataError(path, f"invalid JSON ({e.msg})", e.lineno) from None


class JacquardDataset:
    """A Jacquard root folder: objects are sub-folders, scenes are found by their ``grasps.txt``."""

    def __init__(self, root: str | Path, size: tuple[int, int] | None = None):
        self.root = Path(root)
        if not self.root.is_dir():
            raise DataError(self.root, "dataset folder does not exist")
        self.size = size

    def objects(self) -> list[str]:
        return sorted(p.name for p in self.root.iterdir() if p.is_dir() and _scene_indices(p))

    def scenes(self, obj_id: str | None = None) -> Iterator[JacquardScene]:
        ids = [obj_id] if obj_id is not None else self.objects()
        for oid in ids:
            folder = self.root / oid
            for k in _scene_indices(folder):
                yield JacquardScene(folder, k, oid, self.size)

    def scene(self, name: str) -> JacquardScene:
        k, oid = parse_scene_name(name)
        return JacquardScene(self.root / oid, k, oid, self.size)

    def __iter__(self) -> Iterator[JacquardScene]:
        return self.scenes()

    def __len__(self) -> int:
        return sum(1 for _ in self.scenes())


def _scene_indices(folder: Path) -> list[int]:
    """Scene indices k of an object folder: a scene is there when its ``grasps.txt`` is.

    That is how GG-CNN and GR-ConvNet find scenes too, and ``write_scene`` writes it last.
    """
    suffix = f"_{folder.name}_{SCENE_FILES['grasps']}"
    ks = set()
    for p in folder.iterdir():
        head = p.name[: -len(suffix)]
        if p.name.endswith(suffix) and head.isdigit():
            ks.add(int(head))
    return sorted(ks)


def open_scene(path: str | Path) -> JacquardScene:
    """A scene from its prefix (``<root>/<objid>/<k>_<objid>``) or any of its files."""
    path = Path(path)
    name = path.name
    for suffix in SCENE_FILES.values():
        if name.endswith("_" + suffix):
            name = name[: -len(suffix) - 1]
            break
    try:
        k, oid = parse_scene_name(name)
    except ValueError as e:
        raise DataError(path, str(e)) from None
    scene = JacquardScene(path.parent, k, oid)
    if not any(scene.has(kind) for kind in SCENE_FILES):
        raise DataError(path, "no Jacquard scene files found with this prefix")
    return scene


def write_scene(
    root: str | Path,
    obj_id: str,
    k: int,
    *,
    rgb: np.ndarray | None = None,
    perfect_depth: np.ndarray | None = None,
    stereo_depth: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    grasps: Sequence[Grasp] | None = None,
    scene_info: dict | None = None,
    instances: np.ndarray | None = None,
) -> JacquardScene:
    """Write the given parts of a scene, each file atomically. Returns the scene for reading back."""
    if "_" in obj_id or "/" in obj_id or not obj_id:
        raise ValueError(f"object id must be non-empty without '_' or '/': {obj_id!r}")
    scene = JacquardScene(Path(root) / obj_id, k, obj_id)
    shapes = {n: a.shape[:2] for n, a in
              (("rgb", rgb), ("perfect_depth", perfect_depth), ("stereo_depth", stereo_depth), ("mask", mask),
               ("instances", instances))
              if a is not None}
    if len(set(shapes.values())) > 1:
        raise ValueError(f"images of one scene must share a size, got {shapes}")
    if rgb is not None:
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"RGB must be (H, W, 3), got {rgb.shape}")
        write_png(scene.path("rgb"), rgb.astype(np.uint8, copy=False))
    if perfect_depth is not None:
        write_float_tiff(scene.path("perfect_depth"), np.asarray(perfect_depth, dtype=np.float32))
    if stereo_depth is not None:
        write_float_tiff(scene.path("stereo_depth"), np.asarray(stereo_depth, dtype=np.float32))
    if mask is not None:
        m = np.asarray(mask)
        write_png(scene.path("mask"), np.where(m > 0, 255, 0).astype(np.uint8))
    if instances is not None:
        write_png(scene.path("instances"), np.asarray(instances).astype(np.uint16))
    if scene_info is not None:
        write_text_atomic(scene.path("scene"), json.dumps(scene_info, indent=2, sort_keys=True) + "\n")
    # grasps.txt last: it is what makes a scene visible (to peers' glob and to JacquardDataset), so a
    # writer killed half-way leaves no visible half-written scene.
    if grasps is not None:
        write_text_atomic(scene.path("grasps"), format_grasps(grasps))
    return scene


def copy_scene(scene: JacquardScene, root: str | Path) -> JacquardScene:
    """Re-write every file a scene has under another root (through our reader and writer)."""
    parts = {kind: getattr(scene, attr) for kind, attr in
             (("rgb", "rgb"), ("perfect_depth", "perfect_depth"), ("stereo_depth", "stereo_depth"),
              ("mask", "mask"), ("grasps", "grasps"), ("scene", "scene_info")) if scene.has(kind)}
    if "scene" in parts:
        parts["scene_info"] = parts.pop("scene")
    return write_scene(root, scene.obj_id, scene.k, **parts)


def dataset_camera(root: Path, width: int) -> Camera:
    """The camera of a dataset: from its ``dataset.json`` card when it has one, else Jacquard's."""
    card = root / "dataset.json"
    if card.is_file():
        info = json.loads(card.read_text(encoding="utf-8"))
        if "camera" in info:
            cam = Camera.from_dict(info["camera"])
            return cam if cam.width == width else cam.with_resolution(width)
    return jacquard_camera(width)
