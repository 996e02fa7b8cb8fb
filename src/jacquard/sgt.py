"""Simulated grasp trials (SGT): evaluate predicted rectangles by running them in the scene.

For each prediction the scene is rebuilt from its ``scene.json`` (object from its source with the
recorded size, checked against the recorded hull hash; recorded pose, camera, physics, gripper and
trial script), the rectangle is turned into a 3D grasp with the dataset's own perfect depth (the
same ``Grasp.to_3d`` annotation used) and the grasp is tried with the configured jaw size nearest to
the rectangle's. A prediction that cannot be tried (unknown scene, centre outside the image or on
no depth) counts as a failure, with its reason.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from jacquard.errors import DataError, JacquardError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.predictions import Prediction, read_predictions
from jacquard.scene import SceneRecord
from jacquard.sim.trial import SceneState, run_trials


@dataclass(frozen=True)
class SGTOutcome:
    prediction: Prediction
    success: bool
    reason: str
    lift: float = 0.0


@dataclass
class SGTReport:
    outcomes: list[SGTOutcome]

    @property
    def trials(self) -> int:
        return len(self.outcomes)

    @property
    def successes(self) -> int:
        return sum(o.success for o in self.outcomes)

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    def reasons(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for o in self.outcomes:
            out[o.reason] = out.get(o.reason, 0) + 1
        return dict(sorted(out.items()))

    def to_dict(self) -> dict:
        return {"trials": self.trials, "successes": self.successes, "success_rate": self.success_rate,
                "reasons": self.reasons()}

    def write_csv(self, path: str | Path) -> None:
        from jacquard.io import write_text_atomic

        lines = ["index,scene,x,y,theta,opening,jaw,success,reason,lift"]
        for o in self.outcomes:
            g = o.prediction.grasp
            lines.append(f"{o.prediction.index},{o.prediction.scene},{g.x},{g.y},{g.theta},{g.opening},"
                         f"{g.jaw},{int(o.success)},{o.reason},{o.lift:.5f}")
        write_text_atomic(path, "\n".join(lines) + "\n")


def load_scene(dataset: JacquardDataset, name: str, cache_dir: str | None = None):
    """Rebuilt object, record and perfect depth of one scene (raises DataError when it cannot)."""
    scene = dataset.scene(name)
    record = SceneRecord.from_dict(scene.scene_info, str(scene.path("scene")))
    obj = record.rebuild_object(cache_dir, str(scene.path("scene")))
    return record, obj, scene.perfect_depth


def evaluate_sgt(
    dataset_root: str | Path,
    predictions: Sequence[Prediction],
    cache_dir: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> SGTReport:
    """Run every prediction; outcomes come back in prediction order."""
    dataset = JacquardDataset(dataset_root)
    by_scene: dict[str, list[int]] = {}
    for i, p in enumerate(predictions):
        by_scene.setdefault(p.scene, []).append(i)
    outcomes: list[SGTOutcome | None] = [None] * len(predictions)
    for name, idx in by_scene.items():
        try:
            record, obj, depth = load_scene(dataset, name, cache_dir)
        except JacquardError as e:
            reason = "unknown_scene" if isinstance(e, DataError) and "missing" in str(e) else "scene_error"
            for i in idx:
                outcomes[i] = SGTOutcome(predictions[i], False, reason)
            if progress:
                progress(len(idx))
            continue
        poses, tried = [], []
        for i in idx:
            try:
                poses.append(predictions[i].grasp.to_3d(record.camera, depth))
                tried.append(i)
            except ValueError:
                outcomes[i] = SGTOutcome(predictions[i], False, "no_surface")
        results = run_trials(SceneState(obj, record.pose), poses, physics=record.physics,
                             gripper=record.gripper, trial=record.trial)
        for i, r in zip(tried, results, strict=True):
            outcomes[i] = SGTOutcome(predictions[i], r.success, r.reason.value, r.lift)
        if progress:
            progress(len(idx))
    return SGTReport(outcomes)  # type: ignore[arg-type]


def sgt_file(dataset_root: str | Path, predictions_file: str | Path, fmt: str | None = None,
             cache_dir: str | None = None, progress: Callable[[int], None] | None = None) -> SGTReport:
    return evaluate_sgt(dataset_root, read_predictions(predictions_file, fmt), cache_dir, progress)
