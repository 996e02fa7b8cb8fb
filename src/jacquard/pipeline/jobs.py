"""Scene jobs: what to generate, split deterministically into shards."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

from jacquard.formats.jacquard import scene_name
from jacquard.objects.source import ObjectRef


@dataclass(frozen=True)
class SceneJob:
    """Scene ``k`` of one object. Its outputs depend only on (seed, object, k).

    ``render_only``: the scene is labelled on disk but lacks the RGB and stereo depth that this
    run's settings ask for (a geometry-only dataset generated again with rendering on).
    """

    ref: ObjectRef
    k: int
    render_only: bool = False

    @property
    def name(self) -> str:
        return scene_name(self.k, self.ref.name)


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


def plan_jobs(refs: list[ObjectRef], scenes_per_object: int,
              shard: tuple[int, int] = (0, 1)) -> list[SceneJob]:
    i, n = shard
    names = [r.name for r in refs]
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        raise ValueError(f"object names must be unique, repeated: {', '.join(dup[:5])}")
    return [SceneJob(r, k) for r in refs if shard_of(r.name, n) == i for k in range(scenes_per_object)]
