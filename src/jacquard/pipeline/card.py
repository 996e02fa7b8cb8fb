"""The dataset card (``dataset.json``): settings and their hash, configuration, camera, versions, counts.

The card is written when a run first claims an empty folder (before any scene, so even a killed
first run leaves it), again when rendering is switched on for a geometry-only dataset, and at the
end of every run (counts over the whole manifest, all shards). ``settings`` and ``settings_hash``
(:mod:`jacquard.pipeline.settings`) are what a later run is checked against.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

from pydantic import ValidationError

from jacquard.camera import jacquard_camera
from jacquard.config.generate import GenerateConfig
from jacquard.errors import DataError
from jacquard.io import write_text_atomic
from jacquard.pipeline.manifest import read_manifest
from jacquard.pipeline.settings import (
    SettingsMismatch,
    output_settings,
    settings_differences,
    settings_hash,
)
from jacquard.yields import yield_figures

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


def make_card(root: Path, spec: str, config: GenerateConfig) -> dict:
    """The card of ``root`` as this run describes it (settings, configuration, counts so far)."""
    from jacquard.scene import package_versions

    settings = output_settings(spec, config)
    return {
        "schema": CARD_SCHEMA,
        "version": 2,
        "settings": settings,
        "settings_hash": settings_hash(settings),
        "objects": spec,
        "config": config.model_dump(mode="json"),
        "size_law": {"law": config.objects.size_law, "range_m": list(config.objects.size_range_m),
                     "gripper_fit": config.objects.gripper_fit, "fit_width_m": config.objects.fit_width_m,
                     "unit": config.objects.unit, "view_fit": config.framing.enabled},
        "framing": config.framing.model_dump(mode="json"),
        "camera": jacquard_camera(config.resolution).to_dict(),
        "gripper": config.gripper.model_dump(mode="json"),
        "versions": package_versions(),
        "machine": machine_description(),
        "counts": card_counts(root),
    }


def card_text(card: dict) -> str:
    return json.dumps(card, indent=2, sort_keys=True) + "\n"


def write_card(root: Path, spec: str, config: GenerateConfig) -> dict:
    card = make_card(root, spec, config)
    write_text_atomic(root / CARD, card_text(card))
    return card


def recorded_settings(card: dict, root: str | Path) -> dict:
    """The output settings a card holds; for a card written before they were recorded (version 1),
    recomputed from its configuration and objects."""
    if "settings" in card:
        return card["settings"]
    try:
        return output_settings(card["objects"], GenerateConfig.model_validate(card["config"]))
    except (KeyError, ValidationError) as e:
        raise DataError(Path(root) / CARD, f"cannot tell which settings made this dataset ({e})") from None


def claim_dataset(root: str | Path, spec: str, config: GenerateConfig) -> None:
    """Check that this run may add to ``root``, before it does any work; write the card if it has none.

    Raises :class:`SettingsMismatch` (and writes nothing) when the dataset's settings differ from
    this run's in anything but rendering switched on (:func:`settings_differences`). Runs starting
    at once into an empty folder (shards) race for the first card: it is created exclusively, and a
    run that loses is checked against the winner's card.
    """
    root = Path(root)
    card = read_card(root)
    if card is None:
        root.mkdir(parents=True, exist_ok=True)
        try:
            write_text_atomic(root / CARD, card_text(make_card(root, spec, config)), exclusive=True)
            return
        except FileExistsError:
            card = read_card(root)
            assert card is not None
    refused, upgrade = settings_differences(recorded_settings(card, root), output_settings(spec, config))
    if refused:
        raise SettingsMismatch(root, refused)
    if upgrade:
        write_card(root, spec, config)


def read_card(root: str | Path) -> dict | None:
    """The card of ``root``, None when it has none; a DataError naming it when it is unreadable."""
    path = Path(root) / CARD
    if not path.is_file():
        return None
    try:
        card = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(path, f"not a dataset card ({e})") from None
    if not isinstance(card, dict):
        raise DataError(path, "not a dataset card (expected a JSON object)")
    return card
