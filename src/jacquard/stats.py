"""Dataset statistics: what ``jacquard stats`` prints, as one plain dict."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path

import numpy as np

from jacquard.camera import Camera
from jacquard.formats.jacquard import STEREO_INVALID, JacquardDataset, JacquardScene, dataset_camera
from jacquard.grasp import angle_differences
from jacquard.masks import image_offset, mask_axes, touches_border
from jacquard.pipeline.card import read_card
from jacquard.pipeline.manifest import read_manifest
from jacquard.yields import REAL_JACQUARD, label_counts, spread, yield_figures

NOMINAL_JAWS_CM = (1.0, 2.0, 3.0, 4.0, 6.0)
OPENING_BINS_PX = (0, 25, 50, 75, 100, 150, 200, 300, np.inf)
OPENING_BINS_CM = (0, 2, 4, 6, 8, 10, 12, 15, 20, np.inf)
ELONGATED_ASPECT = 2.5  # the mask's long / short RMS extent from which an object counts as elongated
# At 1024 px: how close two positions of a scene count as a near pair.
NEAR_PAIR_PX, NEAR_PAIR_DEG = 20.0, 15.0
SHORT_SPAN_SHARE = 0.5  # an elongated scene whose grasps span less of its length is labelled in one place


def _histogram(values: list[float], edges: tuple[float, ...], unit: str) -> dict[str, int]:
    counts, _ = np.histogram(np.asarray(values, dtype=float), bins=np.asarray(edges, dtype=float))
    labels = [f"{lo:g}-{hi:g} {unit}" if np.isfinite(hi) else f">={lo:g} {unit}"
              for lo, hi in itertools.pairwise(edges)]
    return dict(zip(labels, (int(c) for c in counts), strict=True))


def _depth_at(depth: np.ndarray, x: float, y: float) -> float:
    h, w = depth.shape
    return float(depth[min(max(round(y), 0), h - 1), min(max(round(x), 0), w - 1)])


def object_size_cm(mask: np.ndarray, depth: np.ndarray, camera: Camera) -> tuple[float, float] | None:
    """The object's long and short side in cm at its own depth: the smallest rectangle around its mask.

    Mask pixels are lifted to 3D with the depth and laid on the table plane (world x, y), so the
    figure is the footprint seen from above in centimetres, whatever the object's distance or the
    image's resolution. None for an empty mask.
    """
    import cv2

    v, u = np.nonzero(mask)
    if len(u) < 3:
        return None
    points = camera.unproject(np.stack([u, v], axis=1).astype(float), depth[v, u].astype(float))
    xy = points[:, :2].astype(np.float32) * 100.0
    (_, _), (a, b), _ = cv2.minAreaRect(xy)
    return float(max(a, b)), float(min(a, b))


def grasp_spread(mask: np.ndarray, centres: np.ndarray) -> tuple[float, float, float] | None:
    """How grasp centres spread along the object's long axis: ``(aspect, range_share, rms_ratio)``.

    The long axis is the principal axis of the mask's pixels; ``aspect`` the ratio of the mask's RMS
    extents along its two axes; ``range_share`` the 5–95% range of the grasp centres along the long
    axis over the mask's length; ``rms_ratio`` their RMS distance from the mask's centroid along it
    over the mask pixels' own (1 when grasps are spread like the object). Real Jacquard labels a long
    object end to end; a gripper that only holds a long object near its centre of mass labels its
    middle. None without mask pixels or grasps.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 2)
    axes = mask_axes(mask) if np.count_nonzero(mask) >= 3 else None
    if axes is None or not len(centres):
        return None
    along = axes.offsets @ axes.major
    grasps = (centres - axes.centroid) @ axes.major
    length = float(along.max() - along.min())
    q05, q95 = np.quantile(grasps, [0.05, 0.95])
    rms = float(np.sqrt(np.mean(grasps**2)) / max(np.sqrt(np.mean(along**2)), 1e-12))
    return axes.aspect, float((q95 - q05) / max(length, 1e-12)), rms


def near_pairs(groups: list, width: int) -> int:
    """Pairs of a scene's grasp positions within :data:`NEAR_PAIR_PX` (at 1024 px) and
    :data:`NEAR_PAIR_DEG` of each other: how densely positions are packed (real Jacquard: 0.21 pairs
    per position)."""
    if len(groups) < 2:
        return 0
    xy = np.array([[g.x, g.y] for g in groups]) * (1024.0 / width)
    theta = np.array([g.theta for g in groups])
    distance = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    angle = angle_differences(theta[:, None], theta[None])
    return int(np.triu((distance < NEAR_PAIR_PX) & (angle < NEAR_PAIR_DEG), 1).sum())


def spread_figures(per_scene: list[dict]) -> dict | None:
    """Medians of :func:`grasp_spread` over all labelled scenes and over the elongated ones (mask
    aspect at least :data:`ELONGATED_ASPECT`), and how many are labelled in one place only (grasps
    spanning less than :data:`SHORT_SPAN_SHARE` of the length)."""
    found = [s["grasp_spread"] for s in per_scene if "grasp_spread" in s]
    if not found:
        return None

    def medians(rows: list) -> dict:
        return {"scenes": len(rows),
                "range_share_median": float(np.median([r[1] for r in rows])) if rows else None,
                "rms_ratio_median": float(np.median([r[2] for r in rows])) if rows else None}

    elongated = [r for r in found if r[0] >= ELONGATED_ASPECT]
    return {"all": medians(found),
            "elongated": {**medians(elongated),
                          "short_span": sum(r[1] < SHORT_SPAN_SHARE for r in elongated)}}


def framing_figures(per_scene: list[dict]) -> dict | None:
    """How the objects are framed: scenes whose object reaches the border; the centroid's offset
    from the image centre, ``max(|dx|, |dy|)`` in % of the image size (quantiles), and its mean
    ``dx``, ``dy``; the object's share of the image (%). None without masks."""
    rows = [s["framing"] for s in per_scene if "framing" in s]
    if not rows:
        return None
    dx, dy = np.array([r[0] for r in rows]) * 100, np.array([r[1] for r in rows]) * 100
    offset = np.maximum(np.abs(dx), np.abs(dy))
    share = np.array([r[3] for r in rows]) * 100
    p50, p95 = np.percentile(offset, [50, 95])
    return {"scenes": len(rows), "touching_border": sum(bool(r[2]) for r in rows),
            "offset_pct_p50": float(p50), "offset_pct_p95": float(p95), "offset_pct_max": float(offset.max()),
            "dx_pct_mean": float(dx.mean()), "dy_pct_mean": float(dy.mean()),
            "object_share_pct_median": float(np.median(share)),
            "object_share_pct_range": [float(share.min()), float(share.max())]}


def scene_stats(scene: JacquardScene, camera: Camera | None) -> dict:
    """Per-scene figures; depth-based ones only when the scene has the files."""
    grasps = scene.grasps if scene.has("grasps") else []
    groups = scene.grasp_groups if grasps else []
    out: dict = {"object": scene.obj_id, "grasps": len(grasps), "positions": len(groups), "jaws_cm": [],
                 "openings_px": [g.opening for g in groups], "openings_cm": [],
                 "variants": [len(g.jaws) for g in groups]}
    if scene.has("mask"):
        mask = scene.mask > 0
        offset = image_offset(mask)
        if offset is not None:
            out["framing"] = (*offset, touches_border(mask), float(mask.mean()))
    if groups and scene.has("mask"):
        out["near_pairs"] = near_pairs(groups, scene.mask.shape[1])
    if grasps and scene.has("mask"):
        spread_here = grasp_spread(scene.mask > 0, np.array([[g.x, g.y] for g in grasps]))
        if spread_here is not None:
            out["grasp_spread"] = spread_here
    if scene.has("perfect_depth"):
        depth = scene.perfect_depth
        out["perfect_depth_range"] = (float(depth.min()), float(depth.max()))
        if camera is not None and scene.has("mask"):
            size = object_size_cm(scene.mask, depth, camera)
            if size is not None:
                out["object_size_cm"] = size
        if camera is not None and grasps:
            f = camera.intrinsics.fx
            for g in groups:
                z = _depth_at(depth, g.x, g.y)
                out["openings_cm"].append(g.opening * z / f * 100)
                out["jaws_cm"].extend(j * z / f * 100 for j in g.jaws)
    if scene.has("stereo_depth"):
        stereo = scene.stereo_depth
        invalid = stereo == STEREO_INVALID
        out["stereo_invalid_fraction"] = float(invalid.mean())
        valid = stereo[~invalid]
        if valid.size:
            out["stereo_depth_range"] = (float(valid.min()), float(valid.max()))
    return out


def dataset_stats(root: str | Path) -> dict:
    """Counts and distributions over a whole Jacquard root (real or generated)."""
    root = Path(root)
    ds = JacquardDataset(root)
    objects = ds.objects()
    per_scene = []
    camera: Camera | None = None
    for scene in ds.scenes():
        if camera is None and scene.has("perfect_depth"):
            camera = dataset_camera(root, scene.perfect_depth.shape[1])
        per_scene.append(scene_stats(scene, camera))

    def gather(key: str) -> list:
        return [v for s in per_scene for v in s[key]]

    def span(key: str) -> list[float] | None:
        ranges = [s[key] for s in per_scene if key in s]
        return [min(r[0] for r in ranges), max(r[1] for r in ranges)] if ranges else None

    jaw_classes = Counter(
        min(NOMINAL_JAWS_CM, key=lambda n, v=v: abs(n - v)) for v in gather("jaws_cm")
    )
    positions = [s["positions"] for s in per_scene]
    labelled = [s for s in per_scene if s["grasps"]]
    sizes: dict[str, list[tuple[float, float]]] = {}
    for st in per_scene:
        if "object_size_cm" in st:
            sizes.setdefault(st["object"], []).append(st["object_size_cm"])
    records = list(read_manifest(root).values())
    invalid = [s["stereo_invalid_fraction"] for s in per_scene if "stereo_invalid_fraction" in s]
    return {
        "root": str(root),
        "objects": len(objects),
        "scenes": len(per_scene),
        "grasps": sum(s["grasps"] for s in per_scene),
        "positions": sum(positions),
        "positions_per_scene_median": float(np.median(positions)) if positions else 0.0,
        # From the files, so real datasets have them too (the yield needs a manifest).
        "lines_per_labelled_scene": label_counts(s["grasps"] for s in labelled),
        "positions_per_labelled_scene": label_counts(s["positions"] for s in labelled),
        "near_pairs_per_position": (sum(s.get("near_pairs", 0) for s in per_scene) / sum(positions)
                                    if sum(positions) else None),
        "variants_per_position_mean": float(np.mean(gather("variants"))) if gather("variants") else 0.0,
        "jaw_size_histogram_cm": {f"{n:g} cm": jaw_classes.get(n, 0) for n in NOMINAL_JAWS_CM},
        "opening_histogram_px": _histogram(gather("openings_px"), OPENING_BINS_PX, "px"),
        "opening_histogram_cm": _histogram(gather("openings_cm"), OPENING_BINS_CM, "cm"),
        "perfect_depth_range_m": span("perfect_depth_range"),
        "stereo_depth_range_m": span("stereo_depth_range"),
        "stereo_invalid_fraction_mean": float(np.mean(invalid)) if invalid else None,
        "stereo_invalid_fraction_median": float(np.median(invalid)) if invalid else None,
        "object_size_cm": object_sizes(sizes),
        "grasp_spread": spread_figures(per_scene),
        "framing": framing_figures(per_scene),
        "yield": yield_figures(records) if records else None,
        "reference": REAL_JACQUARD,
        "manifest": manifest_summary(records),
        "card": card_summary(root),
    }


def object_sizes(sizes: dict[str, list[tuple[float, float]]]) -> dict | None:
    """Each object's long and short side (cm, median over its scenes), sorted, with their deciles."""
    if not sizes:
        return None
    long_side = sorted(float(np.median([s[0] for s in v])) for v in sizes.values())
    short_side = sorted(float(np.median([s[1] for s in v])) for v in sizes.values())
    return {"long_side": [round(v, 2) for v in long_side], "short_side": [round(v, 2) for v in short_side],
            "long_side_deciles": spread(long_side), "short_side_deciles": spread(short_side),
            "long_side_median": float(np.median(long_side)),
            "short_side_median": float(np.median(short_side))}


def manifest_summary(records: list[dict]) -> dict | None:
    """Generation records (``manifest.jsonl``), when the dataset is ours: scenes by status, mean
    seconds per stage."""
    if not records:
        return None
    by_status = Counter(r["status"] for r in records)
    timed = [r["seconds"] for r in records if r.get("seconds")]
    stages = sorted({k for s in timed for k in s})
    return {
        "scenes_by_status": dict(sorted(by_status.items())),
        "seconds_per_scene_mean": {k: float(np.mean([s.get(k, 0.0) for s in timed])) for k in stages},
        "errors": sorted({r["error"] for r in records if r.get("error")})[:20],
    }


def card_summary(root: Path) -> dict | None:

    card = read_card(root)
    if card is None:
        return None
    return {"objects": card.get("objects"), "counts": card.get("counts"), "versions": card.get("versions"),
            "resolution": card.get("config", {}).get("resolution")}
