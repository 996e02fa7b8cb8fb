"""Benchmark: what an annotation setting costs and what it changes, on the same scenes.

Run: ``python benchmarks/bench_annotation_cost.py [--set all|old|new | --objects SRC]
[--scenes-per-object 2] [--resolution 512] [--seed 1] [--before JSON] [--after JSON] [--workers 2]
[--json OUT]``

Every scene of the real-mesh set (``benchmarks/real_meshes.py``, fetched with pip) is settled,
framed and ray cast once, then annotated twice in the same worker: with the ``--before`` overrides
of ``AnnotationConfig`` (default ``{"skip_failed_regions": 0}``: pass 1 as it was before failed
regions were skipped) and with ``--after`` (default: none, today's defaults), in alternating order
so that the machine's drift falls on both. Geometry only (annotation does not read the RGB).

Per set (old, new) and over all: scene yield, lines and positions per labelled scene (median and
10th percentile), the scenes whose grasps are identical, simulated pass-1 trials, robust and pass-2
trials, and the CPU seconds of annotation per scene (median, mean, sum; the ratio after / before).
"""

from __future__ import annotations

import argparse
import json
import time
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np

from jacquard.annotate.annotate import annotate_scene
from jacquard.config.annotate import AnnotationConfig
from jacquard.config.generate import GenerateConfig, merge_settings
from jacquard.objects.source import ObjectRef, resolve_objects
from jacquard.pipeline.stages import frame_scene, prepare_scene_object, scene_at_rest, settle_scene
from jacquard.seeds import derive_seed
from real_meshes import ALL, SETS, real_mesh_folder, set_of

SETTINGS: dict[str, Any] = {}  # filled in each worker: the generation config and the two annotations


def pass1_simulated(stats: dict) -> int:
    return sum(n for reason, n in stats["pass1_outcomes"].items() if not reason.startswith("rejected"))


def annotate_object(ref: ObjectRef) -> list[dict]:
    """Both annotations of each scene of one object (or why it has none)."""
    config: GenerateConfig = SETTINGS["config"]
    try:
        obj = prepare_scene_object(ref, config)
    except Exception as e:  # a broken mesh is a figure here, not a crash
        return [{"object": ref.name, "error": str(e)[:200]}]
    rows = []
    for k in range(config.scenes_per_object):
        row: dict[str, Any] = {"object": ref.name, "k": k}
        try:
            pose = settle_scene(obj, k, config)[1].require().pose
            framing = frame_scene(obj, k, pose, config)
            scene = scene_at_rest(obj, pose if framing is None else framing.pose, config)
            scene.depth  # noqa: B018  (ray cast once, for both)
        except Exception as e:
            rows.append({**row, "error": str(e)[:200]})
            continue
        order = ("before", "after") if k % 2 == 0 else ("after", "before")
        grasps = {}
        for which in order:
            rng = np.random.default_rng(derive_seed(config.seed, obj.name, k, "annotate"))
            cpu = time.process_time()
            ann = annotate_scene(scene, rng, SETTINGS[which])
            row[which] = {"cpu_s": time.process_time() - cpu, "lines": len(ann.grasps), **ann.stats}
            grasps[which] = ann.pose_records()
        row["identical"] = grasps["before"] == grasps["after"]
        rows.append(row)
    return rows


def init(config: GenerateConfig, before: AnnotationConfig, after: AnnotationConfig) -> None:
    SETTINGS.update(config=config, before=before, after=after)


def figures(rows: list[dict], which: str) -> dict[str, float]:
    runs = [r[which] for r in rows]
    labelled = [r for r in runs if r["lines"]]
    lines = [r["lines"] for r in labelled] or [0]
    positions = [r["positions"] for r in labelled] or [0]
    cpu = [r["cpu_s"] for r in runs]
    return {"scenes": len(runs), "labelled": len(labelled),
            "lines_median": float(np.median(lines)), "lines_q10": float(np.percentile(lines, 10)),
            "positions_median": float(np.median(positions)),
            "positions_q10": float(np.percentile(positions, 10)), "positions_sum": int(sum(positions)),
            "pass1_simulated": sum(pass1_simulated(r) for r in runs),
            "skipped_failed_regions": sum(r.get("pass1_skipped_failed_regions", 0) for r in runs),
            "robust_trials": sum(r["robust_trials"] for r in runs),
            "pass2_trials": sum(r["pass2_trials"] for r in runs),
            "cpu_median": float(np.median(cpu)), "cpu_mean": float(np.mean(cpu)), "cpu_sum": float(sum(cpu))}


def report(name: str, rows: list[dict]) -> dict:
    b, a = figures(rows, "before"), figures(rows, "after")
    same = sum(r["identical"] for r in rows)
    print(f"\n{name}: {len(rows)} scenes, grasps identical in {same}")
    print(f"  {'figure':<36} {'before':>10} {'after':>10} {'after/before':>13}")
    def shown(v: float) -> str:
        return f"{v:,.0f}" if float(v).is_integer() or abs(v) >= 1000 else f"{v:.2f}"

    for key in b:
        ratio = f"{a[key] / b[key]:.2f}" if b[key] else ""
        print(f"  {key:<36} {shown(b[key]):>10} {shown(a[key]):>10} {ratio:>13}")
    return {"before": b, "after": a, "identical": same}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default=None, help="an object spec or folder (default: the real-mesh set)")
    p.add_argument("--set", choices=SETS, default=ALL, dest="which")
    p.add_argument("--scenes-per-object", type=int, default=2)
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--before", default='{"skip_failed_regions": 0}', help="AnnotationConfig overrides, JSON")
    p.add_argument("--after", default="{}", help="AnnotationConfig overrides, JSON")
    p.add_argument("--decomposition-time-limit", type=float, default=400.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()

    source = args.objects or str(real_mesh_folder(args.which))
    config = GenerateConfig.load(None, {
        "seed": args.seed, "scenes_per_object": args.scenes_per_object, "resolution": args.resolution,
        "render": {"enabled": False},
        "objects": {"decomposition": {"time_limit_s": args.decomposition_time_limit}}})
    base = config.annotation.model_dump(mode="json")
    before = AnnotationConfig.model_validate(merge_settings(base, json.loads(args.before)))
    after = AnnotationConfig.model_validate(merge_settings(base, json.loads(args.after)))
    refs = resolve_objects(source, seed=args.seed)
    print(f"{len(refs)} objects from {source}, {args.scenes_per_object} scenes each at "
          f"{args.resolution}², seed {args.seed}; before {args.before}, after {args.after}", flush=True)
    rows: list[dict] = []
    with Pool(args.workers, initializer=init, initargs=(config, before, after)) as pool:
        for done in pool.imap_unordered(annotate_object, refs):
            for r in done:
                if "error" in r:
                    print(f"  {r['object']} {r.get('k', '')}: {r['error']}", flush=True)
                    continue
                rows.append(r)
                print(f"  {r['k']}_{r['object']:<20} lines {r['before']['lines']:4} → {r['after']['lines']:4}"
                      f"  CPU {r['before']['cpu_s']:5.1f} → {r['after']['cpu_s']:5.1f} s", flush=True)
    sets = set_of()
    out = {"all": report("all", rows)}
    for name in sorted({sets.get(r["object"], "other") for r in rows}):
        part = [r for r in rows if sets.get(r["object"], "other") == name]
        if len(part) < len(rows):
            out[name] = report(f"{name} set", part)
    if args.json:
        args.json.write_text(json.dumps({"summary": out, "scenes": rows}, indent=1))


if __name__ == "__main__":
    main()
