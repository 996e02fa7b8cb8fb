"""ShapeNetSem catalogue: which models exist, their unit, and how to turn them upright.

A ShapeNetSem root holds ``metadata.csv`` (one row per model: ``fullId`` like ``wss.<id>``, ``unit``
= metres per model unit, ``up`` and ``front`` = model-space directions written ``0\\,0\\,1``) and the
meshes in ``models-OBJ/models/<id>.obj``. Rows whose mesh is missing are skipped, so a partial
download still works. Empty ``up``/``front`` fields take ShapeNetSem's defaults, up = +z and
front = -y. Alignment rotates the model so that its up is world +z (the table normal) and its front
is world -y (towards the default camera, which sits on the -y side of the scene).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from jacquard.errors import DataError
from jacquard.objects.mesh import ObjectError, check_shape, load_mesh

METADATA = "metadata.csv"
MODELS_DIR = Path("models-OBJ") / "models"
DEFAULT_UP = (0.0, 0.0, 1.0)
DEFAULT_FRONT = (0.0, -1.0, 0.0)
WORLD_UP = np.array([0.0, 0.0, 1.0])
WORLD_FRONT = np.array([0.0, -1.0, 0.0])
_REQUIRED = ("fullId",)


@dataclass(frozen=True)
class ShapeNetEntry:
    """One catalogue row whose mesh is present."""

    full_id: str
    model_id: str
    path: Path
    unit: float
    up: tuple[float, float, float]
    front: tuple[float, float, float]
    category: str = ""
    name: str = ""


def is_shapenet_root(path: str | Path) -> bool:
    return (Path(path) / METADATA).is_file()


def read_catalogue(root: str | Path) -> list[ShapeNetEntry]:
    """Entries of ``root/metadata.csv`` with a mesh on disk, sorted by model id."""
    root = Path(root)
    meta = root / METADATA
    try:
        with meta.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f, escapechar="\\")
            missing = [c for c in _REQUIRED if c not in (reader.fieldnames or [])]
            if missing:
                raise DataError(meta, f"missing column(s) {', '.join(missing)}", line=1)
            entries = []
            for row in reader:
                entry = _entry(root, row, meta, reader.line_num)
                if entry is not None and entry.path.is_file():
                    entries.append(entry)
    except OSError as exc:
        raise DataError(meta, f"cannot read ({exc})") from exc
    return sorted(entries, key=lambda e: e.model_id)


def _entry(root: Path, row: dict[str, str], meta: Path, line: int) -> ShapeNetEntry | None:
    full_id = (row.get("fullId") or "").strip()
    if not full_id:
        return None
    model_id = full_id.split(".", 1)[1] if "." in full_id else full_id
    unit_text = (row.get("unit") or "").strip()
    try:
        unit = float(unit_text) if unit_text else 1.0
    except ValueError as exc:
        raise DataError(meta, f"bad unit {unit_text!r} for {full_id}", line=line) from exc
    if not unit > 0:
        raise DataError(meta, f"unit must be positive, got {unit} for {full_id}", line=line)
    return ShapeNetEntry(
        full_id=full_id,
        model_id=model_id,
        path=root / MODELS_DIR / f"{model_id}.obj",
        unit=unit,
        up=_vector(row.get("up"), DEFAULT_UP, meta, line),
        front=_vector(row.get("front"), DEFAULT_FRONT, meta, line),
        category=(row.get("category") or "").strip(),
        name=(row.get("name") or "").strip(),
    )


def _vector(
    text: str | None, default: tuple[float, float, float], meta: Path, line: int
) -> tuple[float, float, float]:
    """``0,0,1`` (the csv reader has already turned ``\\,`` into ``,``); empty means the default."""
    text = (text or "").replace("\\,", ",").strip()
    if not text:
        return default
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError as exc:
        raise DataError(meta, f"bad vector {text!r}", line=line) from exc
    if len(values) != 3 or not np.linalg.norm(values) > 0:
        raise DataError(meta, f"bad vector {text!r} (need three numbers, not all zero)", line=line)
    return values  # type: ignore[return-value]


def alignment_rotation(up: tuple[float, ...], front: tuple[float, ...]) -> np.ndarray:
    """Rotation taking model ``up`` to world +z and model ``front`` to world -y.

    ``front`` is first made perpendicular to ``up``; if the two are parallel the front is ignored
    (any heading is as good as another for an object dropped with a random yaw).
    """
    u = np.asarray(up, dtype=float)
    u = u / np.linalg.norm(u)
    f = np.asarray(front, dtype=float)
    f = f - (f @ u) * u
    if np.linalg.norm(f) < 1e-9:
        f = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    f = f / np.linalg.norm(f)
    source = np.column_stack([f, u, np.cross(f, u)])
    target = np.column_stack([WORLD_FRONT, WORLD_UP, np.cross(WORLD_FRONT, WORLD_UP)])
    return target @ source.T


def load_shapenet_mesh(entry: ShapeNetEntry) -> trimesh.Trimesh:
    """The model in metres, upright (z up), front towards -y."""
    mesh = load_mesh(entry.path)
    transform = np.eye(4)
    transform[:3, :3] = entry.unit * alignment_rotation(entry.up, entry.front)
    mesh.apply_transform(transform)
    try:
        check_shape(mesh.vertices, entry.path)
    except ObjectError as exc:
        raise ObjectError(entry.path, f"{exc.reason} after applying unit {entry.unit:g}") from exc
    return mesh
