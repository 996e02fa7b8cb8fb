"""The dataset as the service publishes it: scenes by name, never a path built from a request.

A scene name from a request is only ever a key into the listing made at start-up, so ``../``, absolute
paths or any other path-like name is an unknown scene, whatever the file system holds. With hidden
labels the published files are only what a detector may see (RGB, perfect and stereo depth, mask):
never grasp files, scene records or the object store.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from jacquard.errors import DataError, UnknownSceneError
from jacquard.formats.jacquard import JacquardDataset, JacquardScene

SCENE_NAME = re.compile(r"[0-9]{1,6}_[A-Za-z0-9][A-Za-z0-9._-]{0,199}")
DETECTOR_INPUTS = ("rgb", "perfect_depth", "stereo_depth", "mask")  # published even with hidden labels
LABELS = ("grasps", "scene")  # published only when labels are open


class InvalidSceneName(ValueError):
    """A scene name that cannot be a Jacquard scene name (answered 400 or 404, never looked up)."""


@dataclass(frozen=True)
class PublishedScene:
    name: str
    scene: JacquardScene

    def files(self, hide_labels: bool) -> list[str]:
        """The kinds of file of this scene the service may send."""
        kinds = DETECTOR_INPUTS if hide_labels else DETECTOR_INPUTS + LABELS
        return [k for k in kinds if self.scene.has(k)]


class ServiceDataset:
    """The scenes of a Jacquard dataset folder, listed once when the server starts."""

    def __init__(self, root: str | Path, hide_labels: bool = False) -> None:
        self.root = Path(root).resolve()
        self.hide_labels = hide_labels
        self._dataset = JacquardDataset(self.root)
        if not self.scenes:
            raise DataError(self.root, "no Jacquard scenes in this folder")

    @cached_property
    def scenes(self) -> dict[str, PublishedScene]:
        return {s.name: PublishedScene(s.name, s) for s in self._dataset.scenes()}

    @property
    def dataset(self) -> JacquardDataset:
        return self._dataset

    def names(self) -> list[str]:
        return list(self.scenes)

    def check_name(self, name: str) -> str:
        if not isinstance(name, str) or not SCENE_NAME.fullmatch(name):
            raise InvalidSceneName(f"not a scene name: {name!r} (expected <k>_<object id>)")
        return name

    def get(self, name: str) -> PublishedScene:
        """The published scene; InvalidSceneName for a malformed name, UnknownSceneError if absent."""
        published = self.scenes.get(self.check_name(name))
        if published is None:
            raise UnknownSceneError(self.root, f"the dataset has no scene {name}")
        return published
