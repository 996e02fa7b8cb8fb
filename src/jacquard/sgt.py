"""Simulated grasp trials (SGT): evaluate predicted rectangles by running them in the scene.

For each prediction the scene is rebuilt from its ``scene.json`` and the dataset's object store
(recorded object, checked against the recorded hull hash; recorded pose, camera, physics, gripper
and trial script: nothing outside the dataset folder), the rectangle is turned into a 3D grasp with
the dataset's own perfect depth (the same ``Grasp.to_3d`` annotation used) and the grasp is tried
with the configured jaw size nearest to the rectangle's.

A prediction whose centre is outside the image or on no depth is a failed grasp (``no_surface``).
A prediction on a scene that could not be judged is not a grasp outcome at all: on a scene the
dataset does not have (:class:`~jacquard.errors.UnknownSceneError`, ``unknown_scene``) or whose
simulation cannot be rebuilt (:class:`~jacquard.errors.SceneRebuildError`, ``scene_not_rebuilt``)
it is reported apart, as ``unjudged``, and left out of ``success_rate``.

Predictions are rescaled to each scene's image size from the size they were made at: the one their
file format implies (the peers' ``--jacquard-output`` is at 1024 px) is not trusted on its own —
a dataset at another size refuses them unless that size is given explicitly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from jacquard.errors import DataError, JacquardError, SceneRebuildError, UnknownSceneError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.io import write_text_atomic
from jacquard.objects.types import PreparedObject
from jacquard.predictions import Prediction, read_prediction_file
from jacquard.scene import SceneRecord
from jacquard.service import trials
from jacquard.service.trials import SCENE_NOT_REBUILT, UNKNOWN_SCENE, scene_record, unjudged_reason

__all__ = ["SCENE_NOT_REBUILT", "UNKNOWN_SCENE", "SGTOutcome", "SGTReport", "evaluate_sgt",
           "load_scene", "scene_record", "sgt_file", "unjudged_reason"]


@dataclass(frozen=True)
class SGTOutcome:
    """One prediction's outcome; ``judged`` False: its scene could not be judged (``reason`` says why)."""

    prediction: Prediction
    success: bool
    reason: str
    lift: float = 0.0
    judged: bool = True


@dataclass
class SGTReport:
    """Outcomes in prediction order; ``unjudged_scenes``: scene → why it could not be judged."""

    outcomes: list[SGTOutcome]
    unjudged_scenes: dict[str, str] = field(default_factory=dict)

    @property
    def judged(self) -> list[SGTOutcome]:
        return [o for o in self.outcomes if o.judged]

    @property
    def trials(self) -> int:
        """Predictions judged (grasp outcomes); unjudged ones are not trials."""
        return len(self.judged)

    @property
    def successes(self) -> int:
        return sum(o.success for o in self.judged)

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    @property
    def unjudged(self) -> int:
        return len(self.outcomes) - self.trials

    def reasons(self) -> dict[str, int]:
        """Grasp outcomes by reason (judged predictions only)."""
        return _count(o.reason for o in self.judged)

    def unjudged_reasons(self) -> dict[str, int]:
        return _count(o.reason for o in self.outcomes if not o.judged)

    def to_dict(self) -> dict:
        rate = self.success_rate
        return {"trials": self.trials, "successes": self.successes,
                "success_rate": None if math.isnan(rate) else rate, "reasons": self.reasons(),
                "unjudged": self.unjudged, "unjudged_reasons": self.unjudged_reasons(),
                "unjudged_scenes": dict(sorted(self.unjudged_scenes.items()))}

    def write_csv(self, path: str | Path) -> None:
        """One row per prediction; an unjudged row has ``judged`` 0 and empty ``success`` and ``lift``."""
        lines = ["index,scene,x,y,theta,opening,jaw,judged,success,reason,lift"]
        for o in self.outcomes:
            g = o.prediction.grasp
            result = f"1,{int(o.success)},{o.reason},{o.lift:.5f}" if o.judged else f"0,,{o.reason},"
            lines.append(f"{o.prediction.index},{o.prediction.scene},{g.x},{g.y},{g.theta},{g.opening},"
                         f"{g.jaw},{result}")
        write_text_atomic(path, "\n".join(lines) + "\n")


def _count(reasons) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in reasons:
        out[r] = out.get(r, 0) + 1
    return dict(sorted(out.items()))


def load_scene(dataset: JacquardDataset, name: str) -> tuple[SceneRecord, PreparedObject, object]:
    """Record, rebuilt object and perfect depth of one scene, from the dataset folder alone.

    Raises UnknownSceneError or SceneRebuildError (see :func:`jacquard.service.trials.scene_record`).
    """
    loaded = trials.load_scene(dataset.root, dataset.scene(name))
    return loaded.record, loaded.obj, loaded.depth


def scene_resolutions(dataset: JacquardDataset, names: Sequence[str]) -> dict[str, int]:
    """Image width in px of each named scene that has a readable record (the others are unjudged)."""
    out = {}
    for name in names:
        try:
            out[name] = scene_record(dataset.scene(name)).camera.width
        except JacquardError:
            continue
    return out


def check_resolution(widths: dict[str, int], resolution: int | None, assumed: int | None,
                     source: str) -> None:
    """Refuse predictions whose format puts them at another size than the dataset's, unless the size
    they were made at is given (``resolution``)."""
    if resolution is not None or assumed is None:
        return
    other = sorted({w for w in widths.values() if w != assumed})
    if other:
        raise DataError(source, f"predictions in the peers' --jacquard-output format are at {assumed} px, "
                                f"the dataset's images at {', '.join(map(str, other))} px: give "
                                "--resolution-of-predictions PX (the image size they were made at, "
                                f"{assumed} for GG-CNN or GR-ConvNet output) to have them rescaled")


def evaluate_sgt(
    dataset_root: str | Path,
    predictions: Sequence[Prediction],
    progress: Callable[[int], None] | None = None,
    *,
    resolution: int | None = None,
    assumed_resolution: int | None = None,
    source: str = "<predictions>",
) -> SGTReport:
    """Run every prediction; outcomes come back in prediction order.

    ``resolution``: the image size in px the predictions were made at (rescaled to each scene's);
    None: the dataset's own. ``assumed_resolution``: the size their file format implies; a scene of
    another size then refuses them (DataError naming ``source``) unless ``resolution`` is given.
    """
    dataset = JacquardDataset(dataset_root)
    by_scene: dict[str, list[int]] = {}
    for i, p in enumerate(predictions):
        by_scene.setdefault(p.scene, []).append(i)
    widths = scene_resolutions(dataset, list(by_scene))
    check_resolution(widths, resolution, assumed_resolution, source)
    outcomes: list[SGTOutcome | None] = [None] * len(predictions)
    unjudged: dict[str, str] = {}
    for name, idx in by_scene.items():
        grasps = [predictions[i].grasp for i in idx]
        try:
            results = trials.judge_grasps(trials.load_scene(dataset.root, dataset.scene(name)), grasps,
                                          resolution)
        except (UnknownSceneError, SceneRebuildError) as e:
            unjudged[name] = str(e)
            results = trials.unjudged_outcomes(e, len(idx))
        for i, r in zip(idx, results, strict=True):
            outcomes[i] = SGTOutcome(predictions[i], r.success, r.reason, r.lift, r.judged)
        if progress:
            progress(len(idx))
    return SGTReport(outcomes, unjudged)  # type: ignore[arg-type]


def sgt_file(dataset_root: str | Path, predictions_file: str | Path, fmt: str | None = None,
             resolution: int | None = None, progress: Callable[[int], None] | None = None) -> SGTReport:
    """:func:`evaluate_sgt` on a predictions file, at the scale its format implies unless told."""
    found = read_prediction_file(predictions_file, fmt)
    return evaluate_sgt(dataset_root, found.predictions, progress, resolution=resolution,
                        assumed_resolution=found.resolution, source=str(found.path))
