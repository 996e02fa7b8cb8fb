"""``jacquard upgrade ROOT``: rewrite version-1 scene records so the dataset is self-contained.

A version-1 ``scene.json`` finds its object through the original mesh and the user's hull cache.
Upgrading rebuilds each object once from that source (checked against the recorded hull hash),
puts it into the dataset's object store (:mod:`jacquard.store`) and rewrites each of its scenes'
records, atomically, as version 2 pointing at the entry; nothing else in the record changes. A
scene whose source is gone or changed keeps its version-1 record and is reported with the reason.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from jacquard.errors import JacquardError
from jacquard.formats.jacquard import JacquardDataset, write_scene
from jacquard.scene import SCHEMA_VERSION, SceneRecord
from jacquard.store import StoredObject, put_object


@dataclass
class UpgradeReport:
    upgraded: int = 0
    current: int = 0  # already at the current version
    failed: dict[str, str] = field(default_factory=dict)  # scene → why it was not upgraded


def upgraded_record(scene_info: dict, stored: StoredObject) -> dict:
    """A version-1 record as version 2, its object at ``stored``; every other key as it was."""
    entry = {**scene_info["object"], "store": stored.to_dict()}
    return {**scene_info, "version": SCHEMA_VERSION, "object": entry}


def upgrade_dataset(root: str | Path) -> UpgradeReport:
    """Upgrade every version-1 scene of the dataset at ``root`` (see the module docstring)."""
    dataset = JacquardDataset(root)
    report = UpgradeReport()
    objects: dict[str, StoredObject | JacquardError] = {}  # one rebuild per recorded object
    for scene in dataset:
        if not scene.has("scene"):
            continue
        path = str(scene.path("scene"))
        try:
            info = scene.scene_info
            record = SceneRecord.from_dict(info, path)
            if record.clutter or record.stored is not None:  # clutter came after the store
                report.current += 1
                continue
            key = json.dumps([record.object.get(k) for k in ("ref", "config", "longest_side", "hull_hash")],
                             sort_keys=True)
            if key not in objects:
                try:
                    objects[key] = put_object(dataset.root, record.rebuild_from_source(path=path))
                except JacquardError as e:
                    objects[key] = e
            found = objects[key]
            if isinstance(found, JacquardError):
                raise found
            write_scene(dataset.root, scene.obj_id, scene.k, scene_info=upgraded_record(info, found))
        except JacquardError as e:
            report.failed[scene.name] = str(e)
            continue
        report.upgraded += 1
    return report
