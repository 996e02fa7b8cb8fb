"""What the service accepts as grasps: uploaded prediction files and ``/trials`` rows, checked.

Every refusal is a :class:`~jacquard.errors.DataError` naming the upload (and line where there is one)
in one sentence, which the app answers with a 422. An upload is parsed by the same readers as
``jacquard sgt`` (:mod:`jacquard.sgt.predictions`) and its rectangle accuracy is computed by the same
metric as ``jacquard evaluate`` (top-1 per scene, :mod:`jacquard.metrics`) against the dataset's labels.
The labels are read here, on the server; only the figures leave it.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from jacquard.errors import DataError, JacquardError
from jacquard.metrics import TruthSet, is_correct
from jacquard.service.dataset import ServiceDataset
from jacquard.sgt.judge import read_scene_record
from jacquard.sgt.predictions import (
    PARSERS,
    Prediction,
    PredictionFile,
    check_resolution,
    detect_format,
    in_image_pixels,
    parse_prediction_text,
    top1,
)

FORMATS = tuple(PARSERS)
COORDINATE_LIMIT = 100_000.0  # px: anything beyond is no image's pixel
ANGLE_LIMIT = 360.0  # degrees
SCENE_NAME_LIMIT = 256  # characters of a predicted scene's name


def grasp_problem(values: Sequence[float]) -> str | None:
    """Why five numbers cannot be a grasp ``x, y, theta, opening, jaw`` (None: they can)."""
    if len(values) != 5:
        return f"expected 5 numbers x, y, theta, opening, jaw, got {len(values)}"
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
        return "every number must be finite (no NaN or infinity)"
    x, y, theta, opening, jaw = values
    if abs(x) > COORDINATE_LIMIT or abs(y) > COORDINATE_LIMIT:
        return f"x and y must be within ±{COORDINATE_LIMIT:g} px"
    if abs(theta) > ANGLE_LIMIT:
        return f"theta must be within ±{ANGLE_LIMIT:g} degrees"
    if not (0.0 <= opening <= COORDINATE_LIMIT and 0.0 <= jaw <= COORDINATE_LIMIT):
        return f"opening and jaw must be between 0 and {COORDINATE_LIMIT:g} px"
    return None


@dataclass(frozen=True)
class Upload:
    """An accepted prediction file: its predictions and rectangle figures."""

    filename: str
    fmt: str
    resolution: int | None  # given with the upload (the size they were made at); None: implied
    predictions: list[Prediction]
    rect_accuracy: float | None
    rect_correct: dict[str, bool]  # top-1 per scene of the dataset

    @property
    def rect_images(self) -> int:
        return len(self.rect_correct)


def escaped(text: str) -> str:
    """``text`` with every control or invisible character (newlines, escapes, bidirectional overrides,
    zero-width spaces...) written as its ``\\uXXXX`` escape, so that it is shown as sent, never obeyed."""
    return "".join(c if c.isprintable() else f"\\u{ord(c):04x}" for c in text)


def display_name(filename: str | None) -> str:
    """The upload's name as shown (and named in errors): its last part only, never used as a path,
    control characters escaped."""
    name = escaped(Path((filename or "").replace("\\", "/")).name.strip())
    return (name or "upload")[:200]


def parse_upload(content: bytes, filename: str, fmt: str | None,
                 max_predictions: int) -> tuple[str, PredictionFile]:
    """(format, predictions) of an uploaded file; DataError naming ``filename`` when it is not one."""
    if not content.strip():
        raise DataError(filename, "the uploaded file is empty")
    try:
        text = content.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise DataError(filename, f"not UTF-8 text (byte {e.start})") from None
    fmt = fmt or detect_format(Path(filename), text)
    if fmt not in FORMATS:
        raise DataError(filename, f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")
    try:
        found = parse_prediction_text(text, filename, fmt)
    except (csv.Error, RecursionError, ValueError) as e:
        raise DataError(filename, f"not a {fmt} prediction file ({type(e).__name__})") from None
    predictions = found.predictions
    if len(predictions) > max_predictions:
        raise DataError(filename, f"{len(predictions)} predictions, more than this server takes in one "
                                  f"submission ({max_predictions})")
    for p in predictions:
        if not p.scene.isprintable():
            raise DataError(filename, f"prediction {p.index}: the scene name '{escaped(p.scene[:80])}' holds "
                                      "a control or invisible character")
        if len(p.scene) > SCENE_NAME_LIMIT:
            raise DataError(filename, f"prediction {p.index}: a scene name of {len(p.scene)} characters, "
                                      f"more than {SCENE_NAME_LIMIT}")
        problem = grasp_problem(p.grasp.as_tuple())
        if problem:
            raise DataError(filename, f"prediction {p.index} ({p.scene}): {problem}")
    return fmt, found


def image_width(data: ServiceDataset, name: str) -> int:
    """A listed scene's image width in px: its record's camera, else its perfect depth."""
    scene = data.get(name).scene
    try:
        return read_scene_record(scene).camera.width
    except JacquardError:
        return int(scene.perfect_depth.shape[1])


@contextmanager
def server_files(upload: str, scene: str) -> Iterator[None]:
    """Reading a scene's files on this server: a damaged one refuses the upload naming the scene,
    never the server's path (which hidden labels keep private)."""
    try:
        yield
    except DataError:
        raise DataError(upload, f"scene {scene}'s files cannot be read on this server, so the "
                                "predictions cannot be scored") from None


def read_upload(data: ServiceDataset, content: bytes, filename: str | None, fmt: str | None,
                resolution: int | None, max_predictions: int) -> Upload:
    """An uploaded prediction file, checked, with its rectangle accuracy (DataError when refused)."""
    name = display_name(filename)
    fmt, found = parse_upload(content, name, fmt, max_predictions)
    predictions = found.predictions
    known = [p for p in top1(predictions) if p.scene in data.scenes]
    if not known:
        scenes = sorted({p.scene for p in predictions})
        raise DataError(name, f"none of the {len(scenes)} predicted scenes is in this dataset "
                              f"(first: {scenes[0]})")
    widths = {}
    for p in known:
        with server_files(name, p.scene):
            widths[p.scene] = image_width(data, p.scene)
    assumed = found.resolution
    try:
        check_resolution(widths, resolution, assumed, name)
    except DataError as e:
        raise DataError(name, e.reason.replace("--resolution-of-predictions PX", "the form field "
                                               "resolution=PX")) from None
    correct = {}
    for p in in_image_pixels(known, widths, resolution or assumed):
        with server_files(name, p.scene):
            truths = TruthSet(data.get(p.scene).scene.grasps)
        correct[p.scene] = is_correct(p.grasp, truths)
    accuracy = sum(correct.values()) / len(correct)
    return Upload(name, fmt, resolution, predictions, accuracy, correct)
