"""Scene jobs: what to generate, split deterministically into shards.

One object per scene: scene ``k`` of each object, ``scenes_per_object`` of them. Several objects per
scene (clutter): as many scenes as that would make (``scenes_per_object`` × the number of objects),
scene ``k`` holding objects drawn from the source by its own seed (:func:`clutter_objects`), all of
them laid out in the folder :data:`CLUTTER_FOLDER`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from jacquard.config.generate import ClutterConfig
from jacquard.formats.jacquard import CLUTTER_FOLDER, scene_name
from jacquard.objects.source import ObjectRef
from jacquard.seeds import derive_seed

__all__ = ["CLUTTER_FOLDER", "SceneJob", "clutter_objects", "parse_shard", "plan_jobs", "shard_of"]


@dataclass(frozen=True)
class SceneJob:
    """Scene ``k`` of one object, or of several (``clutter``: ``ref`` then ``others``, in the order
    they are dropped). Its outputs depend only on the settings, its objects and ``k``.

    ``render_only``: the scene is labelled on disk but lacks the RGB and stereo depth that this
    run's settings ask for (a geometry-only dataset generated again with rendering on).
    """

    ref: ObjectRef
    k: int
    render_only: bool = False
    others: tuple[ObjectRef, ...] = ()
    clutter: bool = False

    @property
    def refs(self) -> tuple[ObjectRef, ...]:
        return (self.ref, *self.others)

    @property
    def folder(self) -> str:
        """The scene's folder under the dataset root, and the object id of its name."""
        return CLUTTER_FOLDER if self.clutter else self.ref.name

    @property
    def name(self) -> str:
        return scene_name(self.k, self.folder)

    @property
    def source(self) -> str:
        """Where its objects come from, for messages."""
        return ", ".join(r.source for r in self.refs)


def parse_shard(text: str | None) -> tuple[int, int]:
    """``"i/N"`` (0 <= i < N) → (i, N); None → the whole run (0, 1)."""
    if text is None:
        return 0, 1
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise ValueError(f"shard must look like i/N, got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"shard {text!r}: need N >= 1 and 0 <= i < N")
    return i, n


def shard_of(object_name: str, shards: int) -> int:
    """Objects, not scenes, are split (a worker then prepares each object once); stable by name."""
    digest = hashlib.sha256(object_name.encode()).digest()
    return int.from_bytes(digest[:8], "little") % shards


def clutter_objects(refs: list[ObjectRef], k: int, seed: int, clutter: ClutterConfig) -> list[ObjectRef]:
    """The objects of cluttered scene ``k``, in drop order: how many drawn from the configured range,
    which drawn from ``refs`` without repetition (with it only where there are fewer objects than
    that), by the scene's own seed."""
    rng = np.random.default_rng(derive_seed(seed, CLUTTER_FOLDER, k, "objects"))
    lo, hi = clutter.objects_per_scene
    n = int(rng.integers(lo, hi + 1))
    return [refs[int(i)] for i in rng.choice(len(refs), size=n, replace=n > len(refs))]


def plan_jobs(refs: list[ObjectRef], scenes_per_object: int, shard: tuple[int, int] = (0, 1),
              clutter: ClutterConfig | None = None, seed: int = 0) -> list[SceneJob]:
    """Every scene of the run (or of its shard: objects are split for single-object scenes, scenes
    for cluttered ones)."""
    i, n = shard
    names = [r.name for r in refs]
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise ValueError(f"object names must be unique, repeated: {', '.join(dup[:5])}")
    if clutter is None or not clutter.enabled:
        return [SceneJob(r, k) for r in refs if shard_of(r.name, n) == i for k in range(scenes_per_object)]
    if not refs:
        return []
    jobs = []
    for k in range(scenes_per_object * len(refs)):
        first, *others = clutter_objects(refs, k, seed, clutter)
        job = SceneJob(first, k, others=tuple(others), clutter=True)
        if shard_of(job.name, n) == i:
            jobs.append(job)
    return jobs
