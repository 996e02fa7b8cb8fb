"""Benchmark: scenes of several objects, against one object per scene on the same objects.

Run: ``python benchmarks/bench_clutter.py [--objects builtin:8 | --set all|old|new] [--counts 1,3,5]
[--scenes-per-object 1] [--resolution 256] [--candidates 500] [--seed 0] [--workers 2]
[--out DIR] [--dedup-within image|object] [--check-workers] [--json OUT]``

For each objects-per-scene count N (1: one object per scene, as real Jacquard), a geometry-only
dataset of the same objects and the same number of scenes (``--scenes-per-object`` × the number of
objects) is generated with ``jacquard.generate`` at default settings otherwise, and read back:

* scene yield (labelled / attempted), why the others failed, and the drops redone because the pile
  did not come to rest wholly in view;
* written rows and positions per labelled scene and per object of it, and the share of the objects
  of labelled scenes that got no grasp (boxed in, hidden or ungraspable where they lie);
* occlusion: per object, the pixels it shows (``_instances.png``) over the pixels it would show
  alone (ray cast without the others);
* pass-1 trial outcomes by reason (``double_pick``: two objects lifted at once);
* openings as real Jacquard's (``opening_figures``, each position measured on the object under
  its centre): median opening / closing width (real 1.503) and the share wider than 10 cm (28.6%);
* CPU seconds per scene (the worker's, all stages) and wall seconds by stage, and each count's CPU
  per scene over N = 1's (the issue's bound: at most N× for N objects);
* ``--check-workers``: the largest N generated again on one worker, its files compared byte for
  byte with the run on ``--workers``.

The labels' robustness is measured on these datasets by ``bench_label_robustness.py --from DIR``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from jacquard.annotate.openings import opening_figures
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import ClutterConfig, GenerateConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate
from jacquard.sgt.judge import load_scene
from real_meshes import real_mesh_folder


def config_for(count: int, args: argparse.Namespace) -> GenerateConfig:
    return GenerateConfig(seed=args.seed, scenes_per_object=args.scenes_per_object,
                          resolution=args.resolution, render={"enabled": False},
                          annotation=AnnotationConfig(sampler=SamplerConfig(candidates=args.candidates),
                                                      dedup_within=args.dedup_within),
                          clutter=ClutterConfig(objects_per_scene=count))


def occlusion(root: Path, scene) -> list[float]:
    """Per object of a scene: pixels shown / pixels it would show alone."""
    loaded = load_scene(root, scene).scene
    plane = loaded.camera.plane_depth(0.0)
    shown = scene.instances if scene.has("instances") else scene.mask.astype(np.uint16)
    out = []
    for i, (caster, pose) in enumerate(zip(loaded.raycasters, loaded.poses, strict=True)):
        alone = int((caster.object_depth(loaded.camera, (pose.position, pose.quaternion)) < plane).sum())
        out.append(float((shown == i + 1).sum()) / alone if alone else float("nan"))
    return out


def digest(root: Path) -> dict[str, str]:
    """SHA-256 of every scene file (the record without its package versions)."""
    out = {}
    for p in sorted(root.glob("*/*_*")):
        if p.parent.name == "objects":
            continue
        data = p.read_bytes()
        if p.name.endswith("_scene.json"):
            info = json.loads(data)
            info.pop("versions", None)
            data = json.dumps(info, sort_keys=True).encode()
        out[str(p.relative_to(root))] = hashlib.sha256(data).hexdigest()
    return out


def measure(count: int, spec: str, out: Path, args: argparse.Namespace) -> dict[str, Any]:
    start = time.perf_counter()
    summary = generate(spec, out, config_for(count, args), workers=args.workers)
    wall = time.perf_counter() - start
    ran = [s for s in summary.scenes if not s.skipped]
    ok = [s for s in summary.scenes if s.status == "ok"]
    failed: dict[str, int] = {}
    for s in summary.scenes:
        if s.status != "ok":
            key = s.status if s.status == "no_grasps" else f"{s.status}: {(s.error or '')[:60]}"
            failed[key] = failed.get(key, 0) + 1
    rows, positions, per_object, empty, seen, redraws = [], [], [], 0, [], 0
    reasons: dict[str, int] = {}
    objects_total = 0
    for scene in JacquardDataset(out):
        info = scene.scene_info
        stats = info["stats"]
        rows.append(stats["rows"])
        positions.append(stats["positions"])
        by_object = stats.get("positions_by_object", [stats["positions"]])
        per_object += by_object
        objects_total += len(by_object)
        empty += sum(n == 0 for n in by_object)
        redraws += int(info.get("settling", {}).get("redraws", 0))
        for reason, n in stats["pass1_outcomes"].items():
            reasons[reason] = reasons.get(reason, 0) + n
        seen += occlusion(out, scene)
    tried = sum(reasons.values())
    stages: dict[str, list[float]] = {}
    for s in ran:
        for stage, sec in s.seconds.items():
            stages.setdefault(stage, []).append(sec)
    cpu = [s.cpu_seconds for s in ran if s.status in ("ok", "no_grasps")]
    openings = opening_figures(out) if ok else {}
    return {
        "objects per scene": count, "scenes": len(summary.scenes), "labelled": len(ok),
        "yield": len(ok) / max(1, len(summary.scenes)), "failed": failed, "redraws": redraws,
        "rows per scene median": float(np.median(rows)) if rows else 0.0,
        "positions per scene median": float(np.median(positions)) if positions else 0.0,
        "positions per scene q10": float(np.quantile(positions, 0.1)) if positions else 0.0,
        "positions per object median": float(np.median(per_object)) if per_object else 0.0,
        "objects without a grasp": empty / max(1, objects_total),
        "shown / alone median": float(np.nanmedian(seen)) if seen else float("nan"),
        "shown / alone q10": float(np.nanquantile(seen, 0.1)) if seen else float("nan"),
        "pass-1 outcomes": {r: n / max(1, tried) for r, n in sorted(reasons.items())},
        "opening / width median": openings.get("ratio_median", float("nan")),
        "openings above 10 cm": openings.get("share_above_10cm", float("nan")),
        "cpu s per scene mean": float(np.mean(cpu)) if cpu else float("nan"),
        "cpu s per scene median": float(np.median(cpu)) if cpu else float("nan"),
        "wall s by stage mean": {k: float(np.mean(v)) for k, v in sorted(stages.items())},
        "wall s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--objects", default="builtin:8", help="objects source (default builtin:8)")
    src.add_argument("--set", choices=("all", "old", "new"), help="the real-mesh set instead")
    ap.add_argument("--counts", default="1,3,5")
    ap.add_argument("--scenes-per-object", type=int, default=1)
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--candidates", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench-clutter"))
    ap.add_argument("--dedup-within", choices=("image", "object"), default="image",
                    help="annotation.dedup_within (clutter only)")
    ap.add_argument("--check-workers", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    spec = str(real_mesh_folder(args.set)) if args.set else args.objects
    counts = [int(c) for c in args.counts.split(",")]
    results = []
    for count in counts:
        r = measure(count, spec, args.out / f"n{count}", args)
        results.append(r)
        print(json.dumps(r), flush=True)
    base = next((r for r in results if r["objects per scene"] == 1), None)
    print(f"\n{'N':>2} {'yield':>12} {'redraws':>7} {'rows/sc':>7} {'pos/sc':>6} {'pos/obj':>7} "
          f"{'no grasp':>8} {'shown':>6} {'double':>6} {'open/w':>6} {'>10cm':>6} {'cpu s/sc':>8} "
          f"{'x N=1':>6}")
    for r in results:
        ratio = r["cpu s per scene mean"] / base["cpu s per scene mean"] if base else float("nan")
        print(f"{r['objects per scene']:>2} {r['labelled']:>4}/{r['scenes']:<3} {r['yield']:5.1%} "
              f"{r['redraws']:>7} {r['rows per scene median']:>7.1f} {r['positions per scene median']:>6.1f} "
              f"{r['positions per object median']:>7.1f} {r['objects without a grasp']:>8.1%} "
              f"{r['shown / alone median']:>6.2f} {r['pass-1 outcomes'].get('double_pick', 0.0):>6.2%} "
              f"{r['opening / width median']:>6.3f} {r['openings above 10 cm']:>6.1%} "
              f"{r['cpu s per scene mean']:>8.2f} {ratio:>6.2f}")
    figures: dict[str, Any] = {"source": spec, "runs": results}
    if args.check_workers:
        count = max(counts)
        other = args.out / f"n{count}-one-worker"
        generate(spec, other, config_for(count, args), workers=1)
        same = digest(other) == digest(args.out / f"n{count}")
        figures[f"identical on 1 and {args.workers} workers"] = same
        print(f"\nN = {count}: files on 1 worker and on {args.workers} identical: {same}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
