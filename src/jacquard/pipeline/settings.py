"""The settings that decide a dataset's content, their hash, and whether a run may add to a dataset.

A dataset folder must hold scenes made with one set of settings, or its ``dataset.json`` lies about
them. :func:`output_settings` is the one place that says which settings go into that set: every
setting that changes a written file, and none that only changes speed or where work runs.

In the set (``output_settings``):

* ``objects_spec``: the ``--objects`` value (an existing path made absolute, so ``meshes`` and
  ``./meshes`` are the same);
* ``seed``, ``scenes_per_object``, ``resolution``;
* ``clutter``: every field, for a run of several objects per scene (left out for one per scene, so a
  dataset made before clutter existed has the same settings; so are ``physics.sleep``, which only
  changes a model of several objects, and ``annotation.sampler.opening.clutter_width`` and
  ``annotation.dedup_within``, which only change labels among several objects);
* ``objects``: size law, range, unit, gripper fit, mass law, the decomposition's CoACD settings and
  simplification (``ObjectConfig``);
* ``physics``, ``settle``, ``framing``, ``gripper``, ``trial``, ``annotation``: every field;
* ``render``: ``None`` for a geometry-only dataset, else every render setting that changes pixels
  (Blender, stereo, IR, the mask check).

Left out, because they never change a file: worker count, executor, Ray address, shard, progress
display, thread counts (``render.blender.threads``, ``annotation.threads``: tested not to change
output), the hull cache folder (``objects.cache_dir``), and the decomposition's time limits
(``time_limit_s``, ``coarse_time_limit_s``): a CoACD run past its limit writes nothing and is
retried (status ``timeout``), so a limit decides only *when* an object is done, never its hulls.

Comparing an existing dataset's settings with a run's (:func:`settings_differences`) allows two
changes. ``render`` from ``None`` to settings: a geometry-only dataset generated again with rendering
on renders the RGB and stereo depth of the existing scenes (their labels stay) and becomes a
rendered one. ``scenes_per_object`` growing: scene ``k`` of an object depends only on the settings,
the object and ``k``, so more scenes per object add scenes ``K..K'-1`` and leave the others as they
are. The reverses (rendering off, fewer scenes), and any other difference, are refused before any
work (:class:`SettingsMismatch`, exit code 1 from the CLI). Shards of one run share the settings
(the shard is not one of them), so any number of them may write into one folder.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from jacquard.config.generate import GenerateConfig
from jacquard.errors import JacquardError

# Settings removed from the set (dotted paths into the config's JSON form): see the module docstring.
NOT_OUTPUT = (
    "objects.cache_dir",
    "objects.decomposition.time_limit_s",
    "objects.decomposition.coarse_time_limit_s",
    "annotation.threads",
    "render.blender.threads",
)


class SettingsMismatch(JacquardError):
    """A run would add scenes made with other settings to a dataset; nothing was written."""

    def __init__(self, root: str | Path, differences: list[str]) -> None:
        self.root, self.differences = str(root), differences
        lines = "\n".join(f"  {d}" for d in differences)
        super().__init__(f"{root}: this dataset was generated with other settings; nothing was done. "
                         f"Settings that differ (dataset → this run):\n{lines}\n"
                         "Generate into another --out, or run with the dataset's settings "
                         "(see its dataset.json).")


def objects_spec(spec: str) -> str:
    """The ``--objects`` value as compared between runs: an existing path is made absolute."""
    path = Path(spec).expanduser()
    return str(path.resolve()) if path.exists() else spec


def output_settings(spec: str, config: GenerateConfig) -> dict[str, Any]:
    """Every setting that changes the files of a dataset (see the module docstring), as JSON data."""
    data = config.model_dump(mode="json")
    for dotted in NOT_OUTPUT:
        *parents, leaf = dotted.split(".")
        node = data
        for key in parents:
            node = node[key]
        node.pop(leaf, None)
    if not config.clutter.enabled:  # one object per scene: the settings as before clutter existed
        data.pop("clutter")
        data["physics"].pop("sleep")  # a one-object model never sleeps (sim.model.sleeps)
        data["annotation"]["sampler"]["opening"].pop("clutter_width")  # no neighbours to measure apart
        data["annotation"].pop("dedup_within")  # one object: the image is the object
    render = data.pop("render")
    render.pop("enabled")
    return {"objects_spec": objects_spec(spec), **data, "render": render if config.render.enabled else None}


def settings_hash(settings: dict[str, Any]) -> str:
    """SHA-256 of the settings' canonical JSON (sorted keys, no whitespace)."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def flatten(settings: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}`` (lists and None stay values)."""
    out: dict[str, Any] = {}
    for key, value in settings.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _show(value: Any) -> str:
    return "(unset)" if value is _MISSING else json.dumps(value)


_MISSING = object()


def settings_differences(old: dict[str, Any], new: dict[str, Any]) -> tuple[list[str], bool]:
    """(refused differences as "name: old → new" lines, whether the card is to be rewritten).

    The allowed changes (see the module docstring): rendering switched on (``render`` ``None`` →
    settings) and more scenes per object.
    """
    upgrade = old.get("render") is None and new.get("render") is not None
    if old.get("render") is not None and new.get("render") is None:
        refused = ["render: on → off (--no-render into a rendered dataset would leave scenes without RGB)"]
    else:
        refused = []
    compare_old, compare_new = dict(old), dict(new)
    if (old.get("render") is None) != (new.get("render") is None):
        compare_old.pop("render", None)
        compare_new.pop("render", None)
    before, after = old.get("scenes_per_object"), new.get("scenes_per_object")
    if isinstance(before, int) and isinstance(after, int) and after > before:
        upgrade = True  # more scenes per object: the existing ones stay as they are
        compare_new["scenes_per_object"] = before
    flat_old, flat_new = flatten(compare_old), flatten(compare_new)
    for name in sorted(set(flat_old) | set(flat_new)):
        a, b = flat_old.get(name, _MISSING), flat_new.get(name, _MISSING)
        if a != b:
            refused.append(f"{name}: {_show(a)} → {_show(b)}")
    return refused, upgrade
