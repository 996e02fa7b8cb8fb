"""Benchmark: seconds per generated scene by stage, the 1 → N worker speed-up, and a Jacquard-size cost.

Run: ``python benchmarks/bench_generate.py [--objects builtin:3 | real | FOLDER] [--scenes-per-object 4]
[--resolution 1024] [--workers 1 2] [--rounds 2] [--before JSON] [--keep DIR]``

``--objects real`` is the old part of the real-mesh evaluation set (``benchmarks/real_meshes.py``: the 27
meshes tuned on, fetched with pip).

The same jobs (default settings: 1024², 2000 candidates, rendering on) are generated once per run, each
into its own folder and in its own fresh process, so every run pays its own start-up (spawning
workers, starting Blender), as a user's run does. Objects are prepared once before timing so the
decomposition cache is warm for every run. Afterwards the folders are compared file for file (the
manifest and card record timings and are left out): no run may change a byte of the dataset.

The runs: W workers on W CPUs for each W of ``--workers`` (the process restricted to those CPUs, as
``taskset`` or a SLURM task would), which is the speed-up of the target (T on one core / T on W
cores); and one worker on every CPU, the user's ``--workers 1`` here, whose Cycles, OpenCV and
Blender pools then use all the cores while its physics uses one, so it is faster than one worker on
one core and the speed-up over it is smaller.

The ceiling: this machine's cores are virtual and may not run N busy processes N times as fast as
one (on the 2-core machine here the host took ~25% of the CPU time back when both were busy). So
the same run measures what N processes labelling a scene alone (no pipeline: no Blender, no files)
gain over one, before and after the generations, and prints the speed-up beside it; and each
scene's CPU seconds in its worker, which stay the same when the code scales and the cores don't.

Two speed-ups are printed: whole runs (start-up and the tail, when the last scenes run on fewer
workers than there are, included: they weigh more the shorter the run) and the steady state (scenes
per second from the first scene's end until the queue runs dry), which is what a Jacquard-size run
sees.

``--rounds R`` repeats the runs in alternating order and reports medians, since the machine's speed
drifts over minutes.

CPU seconds per scene, all stages: each object is decomposed first into an empty hull cache (CPU
seconds of this process and its CoACD children), and that cost is shared among Jacquard's 4.69 scenes
per object (54,485 scenes of 11,619 objects), and so is what a worker pays once per object: its
``prepare`` and ``store`` stages (loading, normalising and sizing the mesh, its mass properties, its
store entry) and, where an object has several scenes, what its first render costs more than its
later ones (Cycles keeps the object's BVH and shaders between its scenes); the scenes' own stages
are the rest of the worker's CPU seconds of the 1-worker-on-1-CPU run (target: ≤ 10 s at 1024²).
``--before JSON`` (overrides of the settings, e.g. ``'{"annotation": {"dedup": {"position_px":
12}}}'``) adds a run of 1 worker on 1 CPU with those settings to every round, its stages printed
beside the default's.

This host's speed drifts from day to day (the same scenes, file for file, have taken 0.7–1.0 × the
CPU seconds of another day), so the ceiling's reference workload alone on one core is printed too:
compare days in units of it, or rerun the baseline in the same run (``--before``).

Projected cost of a Jacquard-size run (54,485 scenes): from those CPU seconds, and from the wall time
of the largest worker count (median wall seconds × workers / scenes: what this machine's cores
deliver, start-up and tail included; a scene that fails costs its time too), in core-hours.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import multiprocessing
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench_real_meshes import DEFAULT_SET, cpu_now
from jacquard.annotate.annotate import annotate_scene
from jacquard.camera import jacquard_camera
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig, merge_settings
from jacquard.cpus import process_cpu_count, process_cpus
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.outcome import GenerateSummary
from jacquard.pipeline.run import generate_dataset
from jacquard.pipeline.stages import prepare_scene_object, settle_scene
from jacquard.raycast import MeshRaycaster
from jacquard.scene import Scene
from real_meshes import fetch_real_meshes

JACQUARD_SCENES = 54_485
JACQUARD_OBJECTS = 11_619
TIMING_FILES = {"manifest.jsonl", "dataset.json"}


def tree_digest(root: Path) -> dict[str, str]:
    """Relative path → SHA-256 of every dataset file (timing records excluded)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in TIMING_FILES}


@functools.cache
def _workload_scene(spec: str, index: int) -> tuple:
    config = GenerateConfig()
    obj = prepare_scene_object(resolve_objects(spec, seed=config.seed)[index], config)
    pose = settle_scene(obj, 0, config)[1].require().pose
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
    scene = Scene(obj, pose, camera, config.physics, config.gripper, config.trial, given_depth=depth,
                  given_mask=mask)
    annotate_scene(scene, np.random.default_rng(0), annotation)
    return time.perf_counter() - t0


@dataclass(frozen=True)
class Ceiling:
    """How much faster ``processes`` busy processes get the same trials done than one (median of
    rounds), and the seconds one alone takes: this host's speed on the day, by which runs of
    different days compare (a shared virtual machine's core speed drifts by tens of percent)."""

    ratio: float
    alone_s: float


def machine_ceiling(processes: int, rounds: int = 3) -> Ceiling:
    """The :class:`Ceiling` of ``processes`` processes, from the same trial workload."""
    ratios, alone_s = [], []
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        pool.map(trial_workload, [5] * processes, chunksize=1)  # imports, object and models
        for _ in range(rounds):
            alone = pool.apply(trial_workload)
            together = max(pool.map(trial_workload, [100] * processes, chunksize=1))
            ratios.append(processes * alone / together)
            alone_s.append(alone)
    return Ceiling(float(np.median(ratios)), float(np.median(alone_s)))


def stage_means(summary: GenerateSummary) -> dict[str, float]:
    """Mean seconds per scene of each stage, over every scene run (a stage a scene skipped counts 0)."""
    ran = summary.ran
    stages = sorted({k for s in ran for k in s.seconds})
    return {k: float(np.mean([s.seconds.get(k, 0.0) for s in ran])) for k in stages}


def decomposition_cpu(spec: str, config: GenerateConfig) -> dict[str, float]:
    """CPU seconds (this process and its CoACD children) to prepare each object with an empty hull
    cache; the objects stay in the cache for the runs."""
    out = {}
    for ref in resolve_objects(spec, seed=config.seed):
        t = cpu_now()
        prepare_scene_object(ref, config)
        out[ref.name] = cpu_now() - t
    return out


@dataclass(frozen=True)
class Run:
    workers: int
    cpus: int
    before: bool = False  # with the --before settings

    @property
    def label(self) -> str:
        w = f"{self.workers} worker{'s' if self.workers > 1 else ''}"
        return f"{w} on {self.cpus} CPU{'s' if self.cpus > 1 else ''}" + (", before" if self.before else "")

    def folder(self, base: Path, round_: int) -> Path:
        return base / f"round-{round_}" / (f"workers-{self.workers}-cpus-{self.cpus}"
                                           + ("-before" if self.before else ""))


def listed(values: list[float]) -> str:
    return ", ".join(f"{v:.2f}" for v in values)


@dataclass
class Timing:
    wall: float  # the whole run, start-up included
    finished: list[float]  # seconds from the start at which each scene finished, in order
    summary: GenerateSummary

    def steady_rate(self, workers: int) -> float:
        """Scenes per second while every worker is busy: from the first scene's end to the moment
        the queue runs dry (when the last ``workers - 1`` scenes are still running), so start-up
        and the tail of a short run drop out. NaN with fewer than 4 scenes in that window: one
        scene's length, not the rate, would decide it."""
        t = self.finished
        last = len(t) - workers
        return last / (t[last] - t[0]) if last >= 4 else float("nan")


def generate_on(cpus: int, spec: str, out: Path, config_json: str, workers: int) -> Timing:
    """In a fresh process restricted to ``cpus`` CPUs: a generation and when its scenes finished."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, sorted(process_cpus())[:cpus])
    finished: list[float] = []
    t0 = time.perf_counter()
    summary = generate_dataset(spec, out, GenerateConfig.model_validate_json(config_json),
                               progress=lambda _: finished.append(time.perf_counter() - t0), workers=workers)
    return Timing(time.perf_counter() - t0, finished, summary)


def timed_run(run: Run, spec: str, out: Path, config: GenerateConfig) -> Timing:
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(generate_on, run.cpus, spec, out, config.model_dump_json(), run.workers).result()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="builtin:3", help="an object spec, or real: the real-mesh set")
    ap.add_argument("--scenes-per-object", type=int, default=4)
    ap.add_argument("--resolution", type=int, default=1024)
    ap.add_argument("--candidates", type=int, default=None, help="default: the sampler's (2000)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=2, help="repeat the runs, alternating their order")
    ap.add_argument("--before", help="JSON overrides of the settings: also run 1 worker on 1 CPU with them")
    ap.add_argument("--keep", type=Path, help="generate here (a sub-folder per round and run)")
    args = ap.parse_args()

    if args.objects == "real":
        if not DEFAULT_SET.is_dir():
            fetch_real_meshes(DEFAULT_SET, which="old")
        args.objects = str(DEFAULT_SET)
    base = args.keep or Path(tempfile.mkdtemp(prefix="jacquard-bench-generate-"))
    overrides: dict = {"scenes_per_object": args.scenes_per_object, "resolution": args.resolution,
                       "objects": {"cache_dir": str(base / "hulls")}}
    if args.candidates:
        overrides["annotation"] = {"sampler": {"candidates": args.candidates}}
    config = GenerateConfig.load(None, overrides)
    before = GenerateConfig.load(None, merge_settings(overrides, json.loads(args.before))) \
        if args.before else None
    decomposition = decomposition_cpu(args.objects, config)  # also warms the cache for every run
    if before is not None and before.objects != config.objects:
        print("--before changes the objects' settings: their decomposition is timed with the default's")

    ncpu = process_cpu_count()
    top = max(args.workers)
    if top > ncpu:
        ap.error(f"{top} workers need {top} CPUs; this process may use {ncpu}")
    scaling = [Run(w, w) for w in sorted(args.workers)]
    runs = scaling + ([Run(1, ncpu)] if ncpu > 1 and Run(1, ncpu) not in scaling else [])
    runs += [Run(1, 1, before=True)] if before is not None else []
    ceiling_before = machine_ceiling(top)
    print(f"{args.objects} × {args.scenes_per_object} scenes at {args.resolution}², "
          f"{config.annotation.sampler.candidates} candidates, {ncpu} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}; output in {base}")
    timings: dict[Run, list[Timing]] = {run: [] for run in runs}
    for r in range(args.rounds):  # A B C, then C B A, ...: slow drifts of the machine cancel out
        for run in runs if r % 2 == 0 else runs[::-1]:
            timing = timed_run(run, args.objects, run.folder(base, r), before if run.before else config)
            timings[run].append(timing)
            wall, summary = timing.wall, timing.summary
            n = len(summary.ran)
            cpu = np.mean([s.cpu_seconds for s in summary.ran])
            print(f"round {r}, {run.label}: {n} scenes ({summary.ok} ok, {len(summary.failed)} "
                  f"without grasps or failed) in {wall:.1f} s → {wall / n:.1f} s/scene wall, CPU "
                  f"{cpu:.1f} s/scene (worker processes); load average {os.getloadavg()[0]:.2f}",
                  flush=True)

    ceiling_after = machine_ceiling(top)
    ceiling = (ceiling_before.ratio + ceiling_after.ratio) / 2
    reference_s = (ceiling_before.alone_s + ceiling_after.alone_s) / 2
    print("\nseconds per scene by stage (round 0, mean over the scenes):")
    shown = [run for run in dict.fromkeys((Run(1, 1), Run(1, 1, True), Run(1, ncpu))) if run in timings]
    means = {run: stage_means(timings[run][0].summary) for run in shown}
    stages = sorted({k for m in means.values() for k in m})
    print(f"  {'':12s}" + "".join(f"{run.label:>28s}" for run in shown))
    for stage in stages:
        print(f"  {stage:12s}" + "".join(f"{means[run].get(stage, 0.0):28.2f}" for run in shown))
    print(f"  {'sum':12s}" + "".join(f"{sum(means[run].values()):28.2f}" for run in shown))
    print(f"  {'wall/scene':12s}" + "".join(
        f"{timings[run][0].wall / len(timings[run][0].summary.ran):28.2f}" for run in shown))

    print_cpu_per_scene(decomposition, {run: timings[run][0].summary for run in shown})

    digests = [tree_digest(run.folder(base, r)) for r in range(args.rounds) for run in runs if not run.before]
    same = all(d == digests[0] for d in digests)
    print(f"\nidentical datasets across runs and rounds: {same} ({len(digests[0])} files)")

    def speedup(slow: Run, fast: Run, steady: bool = False) -> tuple[float, list[float]]:
        pairs = zip(timings[slow], timings[fast], strict=True)
        if steady:
            per_round = [b.steady_rate(fast.workers) / a.steady_rate(slow.workers) for a, b in pairs]
        else:
            per_round = [a.wall / b.wall for a, b in pairs]
        return float(np.median(per_round)), per_round

    one = scaling[0]
    for run in scaling[1:]:
        x, per_round = speedup(one, run)
        ideal = run.cpus / one.cpus
        print(f"speed-up {one.label} → {run.label}: {x:.2f}× (median of rounds: "
              f"{listed(per_round)}; ideal {ideal:.0f}×, efficiency "
              f"{x / ideal:.0%}{'; target ≥ 1.7×' if run.workers == 2 else ''})")
        x, per_round = speedup(one, run, steady=True)
        print(f"  the same in steady state (every worker busy; start-up and tail left out): {x:.2f}× "
              f"(median of rounds: {listed(per_round)})")
    if Run(1, ncpu) in timings and Run(1, ncpu) not in scaling:
        for run in scaling[1:]:
            x, per_round = speedup(Run(1, ncpu), run)
            print(f"speed-up {Run(1, ncpu).label} → {run.label}: {x:.2f}× (median of rounds: "
                  f"{listed(per_round)})")
    print(f"this machine's own ceiling, {top} busy processes vs 1: {ceiling:.2f}× "
          f"(before the runs {ceiling_before.ratio:.2f}×, after {ceiling_after.ratio:.2f}×)")
    print(f"this host's speed today: the reference trial workload (the built-in ring, 100 candidates) "
          f"takes {reference_s:.2f} s on one core (before the runs {ceiling_before.alone_s:.2f}, after "
          f"{ceiling_after.alone_s:.2f}); compare CPU seconds of other days in units of it")
    if top > 1:
        x, _ = speedup(one, scaling[-1])
        print(f"speed-up {one.label} → {scaling[-1].label} / ceiling: {x / ceiling:.0%}")
    wall = float(np.median([t.wall for t in timings[scaling[-1]]]))
    summary = timings[scaling[-1]][0].summary
    core_s = wall * top / len(summary.ran)
    print(f"projected Jacquard-size run ({JACQUARD_SCENES:,} scenes) at {top} workers' throughput: "
          f"{JACQUARD_SCENES * core_s / 3600:,.0f} core-hours "
          f"({JACQUARD_SCENES * core_s / 3600 / 24 / top:,.1f} days on {top} cores)")
    if Run(1, 1) in timings:
        cpu = all_stages_cpu(decomposition, timings[Run(1, 1)][0].summary).total
        print(f"projected from CPU seconds per scene, all stages ({cpu:.1f} s): "
              f"{JACQUARD_SCENES * cpu / 3600:,.0f} core-hours ({JACQUARD_SCENES * cpu / 3600 / 16:,.1f} h "
              f"on 16 cores)")


def decomposition_share(decomposition: dict[str, float]) -> float:
    """The objects' mean decomposition CPU seconds shared among Jacquard's scenes per object."""
    return float(np.mean(list(decomposition.values()))) * JACQUARD_OBJECTS / JACQUARD_SCENES


# Stages a worker pays once per object (its first scene of the object), not once per scene.
PER_OBJECT_STAGES = ("prepare", "store")


@dataclass(frozen=True)
class CpuPerScene:
    """CPU seconds per scene of a Jacquard-size run, from a run's scenes: what each scene pays, and
    what each object pays once, shared among Jacquard's 4.69 scenes per object: its preparation and
    store entry, its decomposition, and what its first render costs more than the next ones (Cycles
    keeps an object's BVH and shaders between its scenes; measured only where an object has several
    scenes)."""

    scene: float  # the worker's CPU per scene less what its object pays once
    per_object: float  # preparation, store entry and first-render excess, per scene of a Jacquard run
    decomposition: float  # the same, of the decomposition
    render_excess: float  # mean over objects of several scenes: first render less the later ones'

    @property
    def total(self) -> float:
        return self.scene + self.per_object + self.decomposition


def all_stages_cpu(decomposition: dict[str, float], summary: GenerateSummary) -> CpuPerScene:
    """CPU seconds per scene, all stages. The per-object parts are wall seconds of a worker on one
    CPU (so CPU seconds); a run of one or two scenes per object would otherwise charge each scene
    its object's whole preparation, where Jacquard's objects have 4.69 scenes each."""
    ran = summary.ran  # a scene that failed before any stage still cost its CPU
    once = {id(s): sum(s.seconds.get(k, 0.0) for k in PER_OBJECT_STAGES) for s in ran}
    by_object: dict[str, list] = {}
    for s in sorted(ran, key=lambda s: s.k):
        by_object.setdefault(s.object, []).append(s)
    excess = []
    for scenes in by_object.values():
        rendered = [s.seconds["render_rgb"] for s in scenes if "render_rgb" in s.seconds]
        if len(rendered) >= 2 and "render_rgb" in scenes[0].seconds:
            e = max(rendered[0] - float(np.mean(rendered[1:])), 0.0)
            once[id(scenes[0])] += e
            excess.append(e)
    return CpuPerScene(
        scene=float(np.mean([s.cpu_seconds - once[id(s)] for s in ran])),
        per_object=float(sum(once.values())) / max(len(by_object), 1) * JACQUARD_OBJECTS / JACQUARD_SCENES,
        decomposition=decomposition_share(decomposition),
        render_excess=float(np.mean(excess)) if excess else 0.0,
    )


def print_cpu_per_scene(decomposition: dict[str, float], summaries: dict[Run, GenerateSummary]) -> None:
    """CPU seconds per scene, all stages (target ≤ 10 s), for the runs on one CPU."""
    values = sorted(decomposition.values())
    worst = max(decomposition, key=decomposition.get)
    print(f"\ndecomposition, empty cache, {len(values)} objects: CPU s per object median "
          f"{np.median(values):.2f}, mean {np.mean(values):.2f}, worst {decomposition[worst]:.1f} ({worst}); "
          f"shared among {JACQUARD_SCENES / JACQUARD_OBJECTS:.2f} scenes per object: "
          f"{decomposition_share(decomposition):.2f} s per scene")
    for run, summary in summaries.items():
        if run.cpus != 1:
            continue
        cpu = all_stages_cpu(decomposition, summary)
        verdict = "ok" if cpu.total <= 10 else "MISSED"
        if cpu.render_excess:
            print(f"render, an object's first scene less its later ones, {run.label}: "
                  f"{cpu.render_excess:.2f} s (mean over objects; shared among its scenes below)")
        print(f"CPU s per scene, all stages, {run.label}: {cpu.total:.2f} (worker per scene "
              f"{cpu.scene:.2f} + object preparation, store and first-render share {cpu.per_object:.2f} + "
              f"decomposition share {cpu.decomposition:.2f}); target ≤ 10: {verdict}")


if __name__ == "__main__":
    main()
