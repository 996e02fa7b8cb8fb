"""The dataset card (``dataset.json``): effective configuration, camera, gripper, versions, counts."""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import TYPE_CHECKING

from jacquard.camera import jacquard_camera
from jacquard.io import write_text_atomic
from jacquard.pipeline.manifest import read_manifest
from jacquard.yields import yield_figures

if TYPE_CHECKING:
    from jacquard.generate import GenerateConfig

CARD = "dataset.json"
CARD_SCHEMA = "jacquard.dataset"


def card_counts(root: Path) -> dict:
    """Counts and yield over every manifest record in ``root`` (all shards that wrote there)."""
    records = list(read_manifest(root).values())
    ok = [r for r in records if r["status"] == "ok"]
    figures = yield_figures(records)
    return {
        "objects": len({r["object"] for r in ok}),
        "scenes": len(ok),
        "grasps": sum(r.get("grasps", 0) for r in ok),
        "positions": sum(r.get("positions", 0) for r in ok),
        "scenes_by_status": figures["scenes_by_status"],
        "yield": figures,
    }


def machine_description() -> dict:
    """The CPU and system that generated the data.

    Outputs are bit-identical on one machine, whatever the worker count, order or shard; on another
    CPU or other package builds, floating-point paths can differ and so can labels. This says which.
    """
    cpu = platform.processor()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text(errors="replace").splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    return {"cpu": cpu or "unknown", "machine": platform.machine(), "system": platform.platform()}


def write_card(root: Path, spec: str, config: GenerateConfig) -> dict:
    from jacquard.scene import package_versions

    card = {
        "schema": CARD_SCHEMA,
        "version": 1,
        "objects": spec,
        "config": config.model_dump(mode="json"),
        "size_law": {"law": config.objects.size_law, "range_m": list(config.objects.size_range_m),
                     "gripper_fit": config.objects.gripper_fit, "fit_width_m": config.objects.fit_width_m,
                     "unit": config.objects.unit},
        "camera": jacquard_camera(config.resolution).to_dict(),
        "gripper": config.gripper.model_dump(mode="json"),
        "versions": package_versions(),
        "machine": machine_description(),
        "counts": card_counts(root),
    }
    write_text_atomic(root / CARD, json.dumps(card, indent=2, sort_keys=True) + "\n")
    return card


def read_card(root: str | Path) -> dict | None:
    path = Path(root) / CARD
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))
