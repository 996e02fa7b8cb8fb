"""SGT over many scenes: every prediction run in its own scene's simulation, and the report.

Each scene is rebuilt once from its ``scene.json`` and the dataset's object store (recorded object,
checked against the recorded hull hash; recorded pose, camera, physics, gripper and trial script:
nothing outside the dataset folder) and its predictions are judged by :mod:`jacquard.sgt.judge`,
the step the service's workers run too. Predictions on a scene that cannot be judged are reported
apart, as ``unjudged``, and left out of ``success_rate``.

Predictions are rescaled to each scene's image size from the size they were made at: the one their
file format implies (the peers' ``--jacquard-output`` is at 1024 px) is not trusted on its own — a
dataset at another size refuses them unless that size is given explicitly
(:func:`jacquard.sgt.predictions.check_resolution`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from jacquard.errors import JacquardError, SceneRebuildError, UnknownSceneError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.io import write_text_atomic
from jacquard.sgt import judge
from jacquard.sgt.judge import GraspOutcome, read_scene_record
from jacquard.sgt.predictions import Prediction, PredictionFile, check_resolution, read_prediction_file


@dataclass
class SGTReport:
    """Each prediction and its outcome, in prediction order; ``unjudged_scenes``: scene → why it
    could not be judged."""

    predictions: list[Prediction]
    outcomes: list[GraspOutcome]
    unjudged_scenes: dict[str, str] = field(default_factory=dict)

    def rows(self) -> Iterator[tuple[Prediction, GraspOutcome]]:
        return zip(self.predictions, self.outcomes, strict=True)

    @property
    def judged(self) -> list[GraspOutcome]:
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
        """One row per prediction; an unjudged row has ``judged`` 0 and empty ``success`` and ``lift``;
        ``object`` is the id of the object lifted in a scene of several objects (else empty)."""
        lines = ["index,scene,x,y,theta,opening,jaw,judged,success,reason,lift,object"]
        for p, o in self.rows():
            g = p.grasp
            lifted = "" if o.object is None else str(o.object)
            result = (f"1,{int(o.success)},{o.reason},{o.lift:.5f},{lifted}" if o.judged
                      else f"0,,{o.reason},,")
            lines.append(f"{p.index},{p.scene},{g.x},{g.y},{g.theta},{g.opening},{g.jaw},{result}")
        write_text_atomic(path, "\n".join(lines) + "\n")


def _count(reasons: Iterable[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in reasons:
        out[r] = out.get(r, 0) + 1
    return dict(sorted(out.items()))


def scene_resolutions(dataset: JacquardDataset, names: Sequence[str]) -> dict[str, int]:
    """Image width in px of each named scene that has a readable record (the others are unjudged)."""
    out = {}
    for name in names:
        try:
            out[name] = read_scene_record(dataset.scene(name)).camera.width
        except JacquardError:
            continue
    return out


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
    check_resolution(scene_resolutions(dataset, list(by_scene)), resolution, assumed_resolution, source)
    outcomes: list[GraspOutcome | None] = [None] * len(predictions)
    unjudged: dict[str, str] = {}
    for name, idx in by_scene.items():
        grasps = [predictions[i].grasp for i in idx]
        try:
            results = judge.judge_grasps(judge.load_scene(dataset.root, dataset.scene(name)), grasps,
                                         resolution)
        except (UnknownSceneError, SceneRebuildError) as e:
            unjudged[name] = str(e)
            results = judge.unjudged_outcomes(e, len(idx))
        for i, r in zip(idx, results, strict=True):
            outcomes[i] = r
        if progress:
            progress(len(idx))
    return SGTReport(list(predictions), outcomes, unjudged)  # type: ignore[arg-type]


def evaluate_file(dataset_root: str | Path, found: PredictionFile, resolution: int | None = None,
                  progress: Callable[[int], None] | None = None) -> SGTReport:
    """:func:`evaluate_sgt` on a file's predictions, at the scale its format implies unless told."""
    return evaluate_sgt(dataset_root, found.predictions, progress, resolution=resolution,
                        assumed_resolution=found.resolution, source=str(found.path))


def sgt_file(dataset_root: str | Path, predictions_file: str | Path, fmt: str | None = None,
             resolution: int | None = None, progress: Callable[[int], None] | None = None) -> SGTReport:
    """:func:`evaluate_file` on a predictions file read from disk."""
    return evaluate_file(dataset_root, read_prediction_file(predictions_file, fmt), resolution, progress)
