"""Benchmark: seconds per generated scene by stage, the 1 → N worker speed-up, and a Jacquard-size cost.

Run: ``python benchmarks/bench_generate.py [--objects builtin:6] [--scenes-per-object 2]
[--resolution 1024] [--workers 1 2] [--rounds 1] [--keep DIR]``

The same jobs (default settings: 1024², 2000 candidates, rendering on) are generated once per worker
count, each into its own folder, in this one process's run, so the ratios compare like with like on a
shared machine. Every run pays its own start-up (spawning workers, starting Blender), as a user's run
does. Objects are prepared once before timing so the decomposition cache is warm for every run.
Afterwards the folders are compared file for file (the manifest and card record timings and are left
out): the worker count must not change a byte of the dataset.

The ceiling: this machine's cores are virtual and may not run N busy processes N times as fast as
one (on the 2-core machine here the host took ~25% of the CPU time back when both were busy). So
the same run measures what N processes labelling a scene alone (no pipeline: no Blender, no files)
gain over one, before and after the generations, and prints the speed-up beside it; and
each scene's CPU seconds in its worker, which stay the same when the code scales and the cores don't.

``--rounds R`` repeats the runs in alternating order (1 2, 2 1, ...) and reports medians, since the
machine's speed drifts over minutes.

Projected cost of a Jacquard-size run: 54,000 scenes × (median wall seconds × workers / scenes) of the
largest worker count, in core-hours (on this machine's cores; a scene that fails costs its time too).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import multiprocessing
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from jacquard.annotate.annotate import AnnotationConfig, annotate_scene
from jacquard.annotate.sampler import SamplerConfig
from jacquard.camera import jacquard_camera
from jacquard.generate import GenerateConfig, GenerateSummary, derive_seed
from jacquard.objects.source import prepare_object, resolve_objects
from jacquard.pipeline.run import generate_dataset
from jacquard.raycast import MeshRaycaster
from jacquard.sim.settle import settle

JACQUARD_SCENES = 54_000
TIMING_FILES = {"manifest.jsonl", "dataset.json"}


def tree_digest(root: Path) -> dict[str, str]:
    """Relative path → SHA-256 of every dataset file (timing records excluded)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in TIMING_FILES}


@functools.cache
def _workload_scene(spec: str, index: int) -> tuple:
    config = GenerateConfig()
    ref = resolve_objects(spec, seed=0)[index]
    obj = prepare_object(ref, derive_seed(0, ref.name, "object"), config.objects)
    pose = settle(obj, derive_seed(0, ref.name, 0, "settle"), config.physics, config.settle).require().pose
    camera = jacquard_camera()
    caster = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces)
    depth, mask = caster.render(camera, (pose.position, pose.quaternion))
    return obj, pose, camera, depth, mask, config


def trial_workload(candidates: int = 100, spec: str = "builtin:5", index: int = 4) -> float:
    """Wall seconds of labelling one scene (the ring, ``candidates`` candidates) on one core.

    The generation's dominant work on a real object: dense physics shares a core's caches and units
    far worse than a small model does (measured here: 1.9× for a box's trials on 2 busy cores, 1.5×
    for this), so the ceiling must be measured on this.
    """
    obj, pose, camera, depth, mask, config = _workload_scene(spec, index)
    annotation = AnnotationConfig(sampler=SamplerConfig(candidates=candidates), stale_chunks=0)
    t0 = time.perf_counter()
    annotate_scene(obj, pose, camera, depth, mask, np.random.default_rng(0), annotation,
                   config.physics, config.gripper, config.trial)
    return time.perf_counter() - t0


def machine_ceiling(processes: int, rounds: int = 3) -> float:
    """How much faster ``processes`` processes get the same trials done than one (median of rounds)."""
    ratios = []
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        pool.map(trial_workload, [5] * processes, chunksize=1)  # imports, object and models
        for _ in range(rounds):
            alone = pool.apply(trial_workload)
            together = max(pool.map(trial_workload, [100] * processes, chunksize=1))
            ratios.append(processes * alone / together)
    return float(np.median(ratios))


def stage_means(summary: GenerateSummary) -> dict[str, float]:
    """Mean seconds per scene of each stage, over every scene run (a stage a scene skipped counts 0)."""
    ran = summary.ran
    stages = sorted({k for s in ran for k in s.seconds})
    return {k: float(np.mean([s.seconds.get(k, 0.0) for s in ran])) for k in stages}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="builtin:6")
    ap.add_argument("--scenes-per-object", type=int, default=2)
    ap.add_argument("--resolution", type=int, default=1024)
    ap.add_argument("--candidates", type=int, default=None, help="default: the sampler's (2000)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=1, help="repeat the runs, alternating their order")
    ap.add_argument("--keep", type=Path, help="generate here (a sub-folder per round and worker count)")
    args = ap.parse_args()

    overrides: dict = {"scenes_per_object": args.scenes_per_object, "resolution": args.resolution}
    if args.candidates:
        overrides["annotation"] = {"sampler": {"candidates": args.candidates}}
    config = GenerateConfig.load(None, overrides)
    for ref in resolve_objects(args.objects, seed=config.seed):  # warm the decomposition cache
        prepare_object(ref, derive_seed(config.seed, ref.name, "object"), config.objects)

    top = max(args.workers)
    ceiling_before = machine_ceiling(top)
    base = args.keep or Path(tempfile.mkdtemp(prefix="jacquard-bench-generate-"))
    print(f"{args.objects} × {args.scenes_per_object} scenes at {args.resolution}², "
          f"{config.annotation.sampler.candidates} candidates, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f}; output in {base}")
    runs: dict[int, list[tuple[float, GenerateSummary]]] = {w: [] for w in args.workers}
    for r in range(args.rounds):  # A B, then B A, ...: slow drifts of the machine cancel out
        for workers in args.workers if r % 2 == 0 else args.workers[::-1]:
            out = base / f"round-{r}" / f"workers-{workers}"
            t0 = time.perf_counter()
            summary = generate_dataset(args.objects, out, config, workers=workers)
            wall = time.perf_counter() - t0
            runs[workers].append((wall, summary))
            n = len(summary.ran)
            cpu = np.mean([s.cpu_seconds for s in summary.ran])
            print(f"round {r}, workers {workers}: {n} scenes ({summary.ok} ok, {len(summary.failed)} "
                  f"without grasps or failed) in {wall:.1f} s → {wall / n:.1f} s/scene wall, CPU "
                  f"{cpu:.1f} s/scene (worker processes); load average {os.getloadavg()[0]:.2f}")

    ceiling = (ceiling_before + machine_ceiling(top)) / 2
    first = args.workers[0]
    wall1, summary1 = runs[first][0]
    print(f"\nseconds per scene by stage ({first} worker{'s' if first > 1 else ''}, round 0, "
          f"mean over {len(summary1.ran)} scenes):")
    means = stage_means(summary1)
    for stage, seconds in means.items():
        print(f"  {stage:12s} {seconds:7.2f}")
    print(f"  {'sum':12s} {sum(means.values()):7.2f}   (wall per scene {wall1 / len(summary1.ran):.2f})")

    digests = [tree_digest(base / f"round-{r}" / f"workers-{w}") for r in range(args.rounds)
               for w in args.workers]
    same = all(d == digests[0] for d in digests)
    print(f"\nidentical datasets across worker counts and rounds: {same} ({len(digests[0])} files)")
    speedups = {}
    for workers in args.workers[1:]:
        per_round = [a[0] / b[0] for a, b in zip(runs[first], runs[workers], strict=True)]
        speedups[workers] = float(np.median(per_round))
        ideal = workers / first
        print(f"speed-up {first} → {workers} workers: {speedups[workers]:.2f}× (median of rounds: "
              f"{', '.join(f'{x:.2f}' for x in per_round)}; ideal {ideal:.0f}×, "
              f"efficiency {speedups[workers] / ideal:.0%}; target ≥ 1.7× for 1 → 2)")
    print(f"this machine's own ceiling, {top} busy processes vs 1: {ceiling:.2f}× "
          f"(before the runs {ceiling_before:.2f}×, after {2 * ceiling - ceiling_before:.2f}×)")
    if first == 1 and top > 1:
        print(f"speed-up 1 → {top} workers / ceiling: {speedups[top] / ceiling:.0%}")
    wall = float(np.median([w for w, _ in runs[top]]))
    summary = runs[top][0][1]
    core_s = wall * top / len(summary.ran)
    print(f"projected Jacquard-size run ({JACQUARD_SCENES:,} scenes) at {top} workers' throughput: "
          f"{JACQUARD_SCENES * core_s / 3600:,.0f} core-hours "
          f"({JACQUARD_SCENES * core_s / 3600 / 24 / top:,.1f} days on {top} cores)")


if __name__ == "__main__":
    main()
