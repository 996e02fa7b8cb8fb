"""Scene yield and label counts of a generation run, beside real Jacquard's.

A dataset is Jacquard-like when most scenes get labels (the paper: 54,485 labelled scenes from 11,619
objects of up to 5 scenes each, so about 94%) and a labelled scene has about as many lines and
positions as a real one, thin scenes included (the 10th percentile beside the quartiles: real
Jacquard's is 10 positions, 45 lines). These figures come from the run's scene records (``manifest.jsonl``, or
the outcomes of the run in memory), so every place that reports them (the run summary,
``dataset.json``, ``jacquard stats``) computes them the same way.

Objects are classified apart from scenes: ``labelled`` (at least one scene with grasps),
``ungraspable_at_size`` (it loaded and settled, but no scene got a grasp at its drawn size) and
``failed`` (a broken mesh, a crash or another error: no scene could be made at all).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

# Measured on the real Jacquard samples (../shared/jacquard-samples: 48 scenes of 10 objects) and
# from the paper's totals; tests/test_stats_show.py recomputes the sample figures.
REAL_JACQUARD: dict[str, Any] = {
    "scene_yield": 0.94,
    # jacquard.yields.label_counts over the samples' scenes (all labelled; minimum 38 lines, 9 positions)
    "lines_per_scene": {"q10": 45.0, "q25": 52.5, "median": 106.0, "q75": 136.0},
    "positions_per_scene": {"q10": 10.0, "q25": 11.75, "median": 30.5, "q75": 38.25},
    # jacquard.stats.object_size_cm, median over each object's scenes, sorted
    "object_long_side_cm": [9.0, 10.1, 10.9, 13.5, 21.3, 27.4, 28.4, 39.5, 52.4, 60.1],
    "object_short_side_cm": [3.9, 8.1, 8.9, 9.0, 9.1, 9.5, 12.4, 17.3, 21.3, 24.8],
    "near_pairs_per_position": 0.21,  # jacquard.stats.near_pairs on the samples (273 for 1,293 positions)
    # jacquard.stats.spread_figures on the 48 samples (20 elongated scenes of 4 objects, 9.7–62 cm)
    "grasp_spread": {"all": {"scenes": 48, "range_share_median": 0.79, "rms_ratio_median": 0.99},
                     "elongated": {"scenes": 20, "range_share_median": 0.88, "rms_ratio_median": 1.0,
                                   "short_span": 0}},
    # jacquard.stats.framing_figures on the 48 samples (offsets in % of the image size)
    "framing": {"scenes": 48, "touching_border": 0, "offset_pct_p50": 5.55, "offset_pct_p95": 6.94,
                "offset_pct_max": 7.84, "dx_pct_mean": 5.40, "dy_pct_mean": -1.08,
                "object_share_pct_median": 1.95, "object_share_pct_range": [0.46, 7.88]},
}
LABELLED, UNGRASPABLE, FAILED = "labelled", "ungraspable_at_size", "failed"


def quartiles(values: Iterable[float]) -> dict[str, float] | None:
    """25th, 50th and 75th percentiles (None for no values)."""
    v = np.asarray(list(values), dtype=float)
    if not v.size:
        return None
    q25, q50, q75 = np.percentile(v, [25, 50, 75])
    return {"q25": float(q25), "median": float(q50), "q75": float(q75)}


def label_counts(values: Iterable[float]) -> dict[str, float] | None:
    """Lines or positions per labelled scene: the 10th percentile (thin scenes: the lower tail the
    quartiles hide) and the quartiles (None for no values)."""
    v = np.asarray(list(values), dtype=float)
    if not v.size:
        return None
    return {"q10": float(np.percentile(v, 10)), **quartiles(v)}


def label_count_rows(lines: Mapping[str, float] | None,
                     positions: Mapping[str, float] | None) -> list[tuple[str, str, str]]:
    """(figure, ours, real Jacquard) rows of lines and positions per labelled scene: median with the
    quartiles, and the 10th percentile."""

    def q(d: Mapping[str, float] | None) -> str:
        return "-" if not d else f"{d['median']:.1f} ({d['q25']:.0f}–{d['q75']:.0f})"

    def q10(d: Mapping[str, float] | None) -> str:
        return "-" if not d or "q10" not in d else f"{d['q10']:.1f}"

    real_lines, real_positions = REAL_JACQUARD["lines_per_scene"], REAL_JACQUARD["positions_per_scene"]
    return [
        ("lines per labelled scene, median (q25–q75)", q(lines), q(real_lines)),
        ("lines per labelled scene, q10", q10(lines), q10(real_lines)),
        ("positions per labelled scene, median (q25–q75)", q(positions), q(real_positions)),
        ("positions per labelled scene, q10", q10(positions), q10(real_positions)),
    ]


def spread(values: Iterable[float]) -> dict[str, float] | None:
    """Minimum, deciles and maximum (None for no values): a size distribution in one line."""
    v = np.asarray(list(values), dtype=float)
    if not v.size:
        return None
    return {f"p{p}": float(np.percentile(v, p)) for p in range(0, 101, 10)}


def object_status(statuses: Iterable[str]) -> str:
    """An object's class from its scenes' statuses (see the module docstring)."""
    seen = set(statuses)
    if "ok" in seen:
        return LABELLED
    if seen and "no_grasps" not in seen:
        # Only failures (failed, crashed, bug, or a timeout not retried yet): nothing says "ungraspable".
        return FAILED
    return UNGRASPABLE


def yield_figures(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Yield, lines and positions per labelled scene, objects by class, from scene records.

    A record has at least ``object`` and ``status`` (``ok``, ``no_grasps`` or ``failed``), and
    ``grasps`` / ``positions`` for labelled scenes: a manifest line or a ``SceneOutcome`` as a dict.
    """
    records = list(records)
    labelled = [r for r in records if r["status"] == "ok"]
    by_object: dict[str, list[str]] = {}
    for r in records:
        by_object.setdefault(r["object"], []).append(r["status"])
    classes = Counter(object_status(s) for s in by_object.values())
    ungraspable = sorted(o for o, s in by_object.items() if object_status(s) == UNGRASPABLE)
    sizes = {r["object"]: r["size"] for r in records if r.get("size", {}).get("longest_side_m")}
    return {
        "scenes_attempted": len(records),
        "scenes_labelled": len(labelled),
        "scene_yield": len(labelled) / len(records) if records else None,
        "scenes_by_status": dict(sorted(Counter(r["status"] for r in records).items())),
        "lines_per_labelled_scene": label_counts(r.get("grasps", 0) for r in labelled),
        "positions_per_labelled_scene": label_counts(r.get("positions", 0) for r in labelled),
        "objects_by_class": {c: classes.get(c, 0) for c in (LABELLED, UNGRASPABLE, FAILED)},
        "ungraspable_at_size": ungraspable,
        "drawn_longest_side_cm": spread(100 * s["longest_side_m"] for s in sizes.values()),
        "objects_redrawn": sum(1 for s in sizes.values() if s.get("redraws")),
        "size_redraws": sum(s.get("redraws", 0) for s in sizes.values()),
    }


def comparison_rows(figures: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(figure, ours, real Jacquard) rows for a summary table."""
    y = figures.get("scene_yield")
    classes = figures.get("objects_by_class", {})
    return [
        ("scene yield (labelled / attempted)",
         "-" if y is None else f"{y:.0%} ({figures['scenes_labelled']}/{figures['scenes_attempted']})",
         f"≈{REAL_JACQUARD['scene_yield']:.0%}"),
        *label_count_rows(figures.get("lines_per_labelled_scene"),
                          figures.get("positions_per_labelled_scene")),
        ("objects: labelled / ungraspable at size / failed",
         f"{classes.get(LABELLED, 0)} / {classes.get(UNGRASPABLE, 0)} / {classes.get(FAILED, 0)}", "-"),
    ]
