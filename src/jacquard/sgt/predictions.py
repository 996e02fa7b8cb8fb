"""Grasp prediction files, as grasp detectors write them for evaluation.

Three formats, picked by content (or by the file suffix when given):

* ``jacquard``: what GG-CNN and GR-ConvNet write with ``--jacquard-output``: alternating lines,
  a scene name ``<k>_<objid>`` then ``x;y;theta;w;h`` at 1024-px scale in Jacquard's own angle
  convention (they negate their angle back when writing).
* ``csv``: a header with ``scene,x,y,theta,opening,jaw`` (any column order, extra columns ignored).
* ``json``: either a list of objects with those keys, or an object mapping each scene name to a list
  of ``[x, y, theta, opening, jaw]`` rows.

Scene names may carry a path or a file suffix (``.../0_abc_RGB.png``); they are reduced to ``<k>_<objid>``.

Coordinates of the ``jacquard`` format are at :data:`PEER_RESOLUTION` px whatever the images'
size (the peers scale their output to real Jacquard's 1024 px); CSV and JSON rows are in the
dataset's own pixels unless the reader is told otherwise (:attr:`PredictionFile.resolution`).

The resolution rule lives here too, for every caller: :func:`check_resolution` refuses a file whose
format implies another size than the dataset's unless the size it was made at is given, and
:func:`to_image_pixels` is the one rescaling of a rectangle into a scene's pixels.
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jacquard.errors import DataError
from jacquard.formats.jacquard import SCENE_FILES
from jacquard.grasp import Grasp
from jacquard.io import read_text, write_text_atomic

PEER_RESOLUTION = 1024  # the pixel scale of the peers' --jacquard-output
_SCENE = re.compile(r"^\d+_[^;,\s]+$")
FIELDS = ("x", "y", "theta", "opening", "jaw")


@dataclass(frozen=True)
class Prediction:
    scene: str
    grasp: Grasp
    index: int  # position in the file, for reporting


@dataclass(frozen=True)
class PredictionFile:
    """A file's predictions and the image size in px its format puts them at (None: the dataset's)."""

    path: Path
    predictions: list[Prediction]
    resolution: int | None


def clean_scene_name(raw: str) -> str:
    name = Path(raw.strip()).name
    for suffix in SCENE_FILES.values():
        if name.endswith("_" + suffix):
            return name[: -len(suffix) - 1]
    return name


def _grasp(values: list, path: Path, line: int | None) -> Grasp:
    try:
        v = [float(x) for x in values]
    except (TypeError, ValueError):
        raise DataError(path, f"not a number in {values!r}", line) from None
    if len(v) != 5:
        raise DataError(path, f"expected 5 values x;y;theta;opening;jaw, got {len(v)}", line)
    if not np.isfinite(v).all():
        raise DataError(path, f"non-finite value in {values!r}", line)
    return Grasp(*v)


def _scene(raw: str, path: Path, line: int | None) -> str:
    name = clean_scene_name(raw)
    if not _SCENE.match(name):
        raise DataError(path, f"not a scene name '<k>_<objid>': {raw.strip()!r}", line)
    return name


def parse_jacquard_output(text: str, path: Path) -> list[Prediction]:
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if len(lines) % 2:
        raise DataError(path, "odd number of lines: expected scene-name / grasp pairs", lines[-1][0])
    out = []
    for j in range(0, len(lines), 2):
        (ln_s, s), (ln_g, g) = lines[j], lines[j + 1]
        out.append(Prediction(_scene(s, path, ln_s), _grasp(g.split(";"), path, ln_g), j // 2))
    return out


def parse_csv(text: str, path: Path) -> list[Prediction]:
    reader = csv.DictReader(io.StringIO(text))
    missing = {"scene", *FIELDS} - set(reader.fieldnames or [])
    if missing:
        raise DataError(path, f"CSV header lacks column(s) {', '.join(sorted(missing))}", 1)
    out = []
    for i, row in enumerate(reader):
        line = i + 2
        out.append(Prediction(_scene(row["scene"] or "", path, line), _grasp([row[f] for f in FIELDS],
                                                                              path, line), i))
    return out


def parse_json(text: str, path: Path) -> list[Prediction]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise DataError(path, f"invalid JSON ({e.msg})", e.lineno) from None
    out: list[Prediction] = []
    if isinstance(data, dict):
        for scene, rows in data.items():
            if not isinstance(rows, list):
                raise DataError(path, f"scene {scene!r}: expected a list of [x, y, theta, opening, jaw]")
            for r in rows:
                if not isinstance(r, list):
                    raise DataError(path, f"scene {scene!r}: expected a list of 5 numbers, got {r!r}")
                out.append(Prediction(_scene(scene, path, None), _grasp(r, path, None), len(out)))
    elif isinstance(data, list):
        for r in data:
            if not isinstance(r, dict) or "scene" not in r:
                raise DataError(path, f"expected objects with keys scene, {', '.join(FIELDS)}; got {r!r}")
            try:
                values = [r[f] for f in FIELDS]
            except KeyError as e:
                raise DataError(path, f"prediction {len(out)} lacks key {e.args[0]!r}") from None
            out.append(Prediction(_scene(str(r["scene"]), path, None), _grasp(values, path, None), len(out)))
    else:
        raise DataError(path, "expected a JSON list or object")
    return out


def detect_format(path: Path, text: str) -> str:
    """The format of a predictions file: ``json``, ``csv`` or ``jacquard``, from suffix and content."""
    stripped = text.lstrip()
    if path.suffix.lower() == ".json" or stripped[:1] in ("[", "{"):
        return "json"
    if path.suffix.lower() == ".csv" or stripped.split("\n", 1)[0].startswith("scene,"):
        return "csv"
    return "jacquard"


PARSERS = {"jacquard": parse_jacquard_output, "csv": parse_csv, "json": parse_json}


def parse_prediction_text(text: str, path: str | Path, fmt: str | None = None) -> PredictionFile:
    """Predictions from the text of a file named ``path`` (read from disk or uploaded), with their
    scale; ``fmt`` forces a format. DataError naming ``path`` when there is none."""
    path = Path(path)
    fmt = fmt or detect_format(path, text)
    if fmt not in PARSERS:
        raise ValueError(f"unknown prediction format {fmt!r}; choose from {sorted(PARSERS)}")
    preds = PARSERS[fmt](text, path)
    if not preds:
        raise DataError(path, "no predictions in the file")
    return PredictionFile(path, preds, PEER_RESOLUTION if fmt == "jacquard" else None)


def read_prediction_file(path: str | Path, fmt: str | None = None) -> PredictionFile:
    """Predictions from a file in any of the module's formats (``fmt`` forces one), with their scale."""
    return parse_prediction_text(read_text(Path(path)), path, fmt)


def read_predictions(path: str | Path, fmt: str | None = None) -> list[Prediction]:
    """Predictions from a file in any of the module's formats (``fmt`` forces one)."""
    return read_prediction_file(path, fmt).predictions


def write_jacquard_output(predictions: list[Prediction], path: str | Path) -> None:
    """The peers' ``--jacquard-output`` format (2 decimals, as they write it)."""
    lines = []
    for p in predictions:
        lines.append(p.scene)
        lines.append(";".join(f"{v:0.2f}" for v in p.grasp.as_tuple()))
    write_text_atomic(path, "\n".join(lines) + "\n")


def top1(predictions: Sequence[Prediction]) -> list[Prediction]:
    """The first prediction of each scene, in file order (the peers write the best one first)."""
    seen: set[str] = set()
    out = []
    for p in predictions:
        if p.scene not in seen:
            seen.add(p.scene)
            out.append(p)
    return out


def check_resolution(widths: dict[str, int], resolution: int | None, assumed: int | None,
                     source: str) -> None:
    """Refuse predictions whose format puts them at another size than the dataset's (``widths``:
    scene → image width), unless the size they were made at is given (``resolution``)."""
    if resolution is not None or assumed is None:
        return
    other = sorted({w for w in widths.values() if w != assumed})
    if other:
        raise DataError(source, f"predictions in the peers' --jacquard-output format are at {assumed} px, "
                                f"the dataset's images at {', '.join(map(str, other))} px: give "
                                "--resolution-of-predictions PX (the image size they were made at, "
                                f"{assumed} for GG-CNN or GR-ConvNet output) to have them rescaled")


def to_image_pixels(grasp: Grasp, width: int, made_at: int | None) -> Grasp:
    """A rectangle drawn on a ``made_at``-px image, in the pixels of an image ``width`` px wide
    (``made_at`` None: already in them)."""
    factor = width / made_at if made_at else 1.0
    return grasp.resized(factor) if factor != 1.0 else grasp


def in_image_pixels(predictions: Sequence[Prediction], widths: dict[str, int],
                    made_at: int | None) -> list[Prediction]:
    """Predictions made on ``made_at``-px images, in each image's own pixels (``widths``: scene →
    width; scenes without one are left as they are)."""
    return [Prediction(p.scene, to_image_pixels(p.grasp, widths[p.scene], made_at), p.index)
            if p.scene in widths else p for p in predictions]
