"""What happened to a scene (``SceneOutcome``) and to a run (``GenerateSummary``).

A :class:`SceneOutcome` is the manifest's line for a scene and what progress bars and summaries show;
it says what became of a scene job (``pipeline.jobs.SceneJob``: what to do), never what the scene
is (``jacquard.scene.Scene``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jacquard.errors import JacquardError


@dataclass
class SceneOutcome:
    object: str
    k: int
    status: str  # "ok", "no_grasps", or a failure: "failed", "timeout", "bug", "crashed" (pipeline.failures)
    grasps: int = 0
    positions: int = 0
    seconds: dict[str, float] = field(default_factory=dict)  # wall seconds per stage
    error: str | None = None
    stats: dict = field(default_factory=dict)
    skipped: bool = False  # finished by an earlier run (resume)
    cpu_seconds: float = 0.0  # CPU time of the worker process on this scene, all threads
    size: dict = field(default_factory=dict)  # how the object's size was drawn (objects.normalize)
    traceback: str | None = None  # a "bug": where it was raised
    crashes: int = 0  # a "crashed" scene: how many runs its worker died in (resume retries once)
    timeouts: int = 0  # runs in which this scene's decomposition ran out of time (counted by the manifest)


@dataclass
class GenerateSummary:
    """Every scene of the run, including those an earlier run finished (``skipped``)."""

    scenes: list[SceneOutcome]
    wall_seconds: float = 0.0

    @property
    def ok(self) -> int:
        return sum(s.status == "ok" for s in self.scenes)

    @property
    def failed(self) -> list[SceneOutcome]:
        return [s for s in self.scenes if s.status != "ok"]

    @property
    def ran(self) -> list[SceneOutcome]:
        return [s for s in self.scenes if not s.skipped]


def describe_error(error: Exception, source: str) -> str:
    """One line for the summary; unexpected errors get their type and the object's source."""
    if isinstance(error, JacquardError):
        text = str(error)
        return text if source in text else f"{source}: {text}"
    return f"{source}: {type(error).__name__}: {error}"


def outcome_from_scene_json(obj_name: str, k: int, scene_json: Path, **fields: Any) -> SceneOutcome:
    """The ``ok`` outcome of a scene already written, from its scene.json (counts, stats, size)."""
    info = json.loads(scene_json.read_text(encoding="utf-8"))
    stats = info.get("stats", {})
    obj = info.get("object", {})
    size = {**(obj.get("size") or {}), "graspable_width_m": obj.get("graspable_width_m")}
    return SceneOutcome(obj_name, k, "ok", stats.get("rows", len(info.get("grasps", []))),
                        stats.get("positions", 0), stats=stats, size=size, **fields)
