"""Benchmark: seconds per generated scene by stage, the 1 → N worker speed-up, and a Jacquard-size cost.

Run: ``python benchmarks/bench_generate.py [--objects builtin:6] [--scenes-per-object 2]
[--resolution 1024] [--workers 1 2] [--keep DIR]``

The same jobs (default settings: 1024², 2000 candidates, rendering on) are generated once per worker
count, each into its own folder, in this one process's run, so the ratios compare like with like on a
shared machine. Every run pays its own start-up (spawning workers, starting Blender), as a user's run
does. Objects are prepared once before timing so the decomposition cache is warm for every run.
Afterwards the folders are compared file for file (the manifest and card record timings and are left
out): the worker count must not change a byte of the dataset.

Projected cost of a Jacquard-size run: 54,000 scenes × (wall seconds × workers / scenes) of the
largest worker count, in core-hours (on this machine's cores; a scene that fails costs its time too).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from jacquard.generate import GenerateConfig, GenerateSummary, derive_seed
from jacquard.objects.source import prepare_object, resolve_objects
from jacquard.pipeline.run import generate_dataset

JACQUARD_SCENES = 54_000
TIMING_FILES = {"manifest.jsonl", "dataset.json"}


def tree_digest(root: Path) -> dict[str, str]:
    """Relative path → SHA-256 of every dataset file (timing records excluded)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in TIMING_FILES}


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
    ap.add_argument("--keep", type=Path, help="generate here (one sub-folder per worker count)")
    args = ap.parse_args()

    overrides: dict = {"scenes_per_object": args.scenes_per_object, "resolution": args.resolution}
    if args.candidates:
        overrides["annotation"] = {"sampler": {"candidates": args.candidates}}
    config = GenerateConfig.load(None, overrides)
    for ref in resolve_objects(args.objects, seed=config.seed):  # warm the decomposition cache
        prepare_object(ref, derive_seed(config.seed, ref.name, "object"), config.objects)

    base = args.keep or Path(tempfile.mkdtemp(prefix="jacquard-bench-generate-"))
    print(f"{args.objects} × {args.scenes_per_object} scenes at {args.resolution}², "
          f"{config.annotation.sampler.candidates} candidates, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f}; output in {base}")
    runs: dict[int, tuple[float, GenerateSummary]] = {}
    for workers in args.workers:
        out = base / f"workers-{workers}"
        t0 = time.perf_counter()
        summary = generate_dataset(args.objects, out, config, workers=workers)
        runs[workers] = (time.perf_counter() - t0, summary)
        wall = runs[workers][0]
        n = len(summary.ran)
        print(f"workers {workers}: {n} scenes ({summary.ok} ok, {len(summary.failed)} without grasps "
              f"or failed) in {wall:.1f} s → {wall / n:.1f} s/scene wall, "
              f"{wall * workers / n:.1f} core-s/scene; load average {os.getloadavg()[0]:.2f}")

    first = args.workers[0]
    wall1, summary1 = runs[first]
    print(f"\nseconds per scene by stage ({first} worker{'s' if first > 1 else ''}, "
          f"mean over {len(summary1.ran)} scenes):")
    means = stage_means(summary1)
    for stage, seconds in means.items():
        print(f"  {stage:12s} {seconds:7.2f}")
    print(f"  {'sum':12s} {sum(means.values()):7.2f}   (wall per scene {wall1 / len(summary1.ran):.2f})")

    digests = {w: tree_digest(base / f"workers-{w}") for w in args.workers}
    same = all(d == digests[first] for d in digests.values())
    print(f"\nidentical datasets across worker counts: {same} ({len(digests[first])} files)")
    for workers in args.workers[1:]:
        speedup = wall1 / runs[workers][0]
        ideal = workers / first
        print(f"speed-up {first} → {workers} workers: {speedup:.2f}× (ideal {ideal:.0f}×, "
              f"efficiency {speedup / ideal:.0%}; target ≥ 1.7× for 1 → 2)")
    top = max(args.workers)
    wall, summary = runs[top]
    core_s = wall * top / len(summary.ran)
    print(f"projected Jacquard-size run ({JACQUARD_SCENES:,} scenes) at {top} workers' throughput: "
          f"{JACQUARD_SCENES * core_s / 3600:,.0f} core-hours "
          f"({JACQUARD_SCENES * core_s / 3600 / 24 / top:,.1f} days on {top} cores)")


if __name__ == "__main__":
    main()
