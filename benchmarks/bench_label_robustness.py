"""Benchmark: do our labels hold up when moved as a gripper or a detector would miss them?

Run: ``python benchmarks/bench_label_robustness.py --from DATASET [--labels-per-scene 40]
[--scenes N] [--pictures DIR] [--json OUT]``, or ``--objects SRC --out DIR [--config FILE.toml]
[--scenes-per-object 1] [--resolution 1024]`` to generate a geometry-only dataset first (default
settings as a new user runs them; ``--config`` for another trial).

Each written grasp (up to ``--labels-per-scene`` per scene, chosen with the seed) is moved, one
copy per set, and judged by SGT in its own scene (``jacquard.sgt.judge.judge_grasps``, what
``jacquard sgt`` runs):

* ``unmoved``; the centre moved 1, 2 or 4 px in a random direction; the angle turned 3° or 8°
  (random sign); the opening scaled by ±3% or ±15%;
* ``1px/3deg/3%``: centre uniform in a 1-px disc, angle uniform in ±3°, opening × U(0.97, 1.03);
* ``detector``: a good detector's near-miss, centre in a 4-px disc (about 3 mm), angle ±8°, opening
  × U(0.85, 1.15), kept only where it still passes the rectangle metric against its label;
* ``random, mask`` / ``random, image``: random rectangles (``sample_uniform``) on the object or
  anywhere, SGT's floor; also by the object's longest side (below 12 cm, 12–25 cm, above) and
  weighted to real Jacquard's mix of sizes, since a 10 cm opening lifts a 10 cm object at almost
  any angle. On the mask the opening is the one the opening law gives a candidate there (the
  object's width across the rectangle); ``random, mask, any opening`` (not in the default sets, no
  ceiling) draws it uniformly from 1 cm to the gripper's maximum instead, as off the object: the
  floor of a rectangle that knows nothing of the object's width.

Pixel distances are at 1024 px and scale with the image. For each set: success and outcomes by
reason; for rejections, where (stage: ``start``, ``approach``, ``grasp pose``) and what touches
what (``finger``/``palm`` into ``object``/``plane``), from ``Precheck.explain``. ``--pictures``
draws typical failures: the label (blue) and its moved copy (red) on the depth image.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import zlib
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from PIL import Image

from jacquard.annotate.sampler import sample_uniform
from jacquard.config.annotate import SamplerConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.grasp import Grasp, trial_pose
from jacquard.metrics import is_correct
from jacquard.sgt.judge import LoadedScene, judge_grasps, load_scene
from jacquard.sim.gripper import snap_jaw
from jacquard.sim.trial import simulator_for
from jacquard.visualize import colorize, draw_grasps, label
from jacquard.yields import REAL_JACQUARD
from real_meshes import set_of

SETS = ("unmoved", "centre 1px", "centre 2px", "centre 4px", "angle 3deg", "angle 8deg",
        "opening 3%", "opening 15%", "1px/3deg/3%", "detector", "random, mask", "random, image")
TARGETS = {"unmoved": 0.995, "1px/3deg/3%": 0.97, "centre 2px": 0.95, "detector": 0.90}
CEILINGS = {"random, mask": 0.25, "random, image": 0.01}
ANY_OPENING = "random, mask, any opening"
# The random sets: (centres on the mask, opening blind to the object's width).
RANDOM_SETS = {"random, mask": (True, False), "random, image": (False, False), ANY_OPENING: (True, True)}
KNOWN_SETS = SETS + (ANY_OPENING,)

# Random rectangles on the mask succeed more often on small objects (a 10 cm opening over a 10 cm
# object lifts it at most angles, on a real gripper too), so the floor is also reported by the
# object's longest side, and weighted to real Jacquard's sizes (its 10 sample objects' long sides
# in their masks: 3 below 12 cm, 2 from 12 to 25 cm, 5 above; ours are the 3-D longest side, which
# a lying object shows whole).
SIZE_BANDS_CM = ((0.0, 12.0), (12.0, 25.0), (25.0, float("inf")))
BAND_NAMES = ("< 12 cm", "12-25 cm", ">= 25 cm")


def size_band(longest_side_m: float) -> str:
    """The name of the band the object's longest side falls in."""
    cm = 100 * longest_side_m
    return next(name for (lo, hi), name in zip(SIZE_BANDS_CM, BAND_NAMES, strict=True) if lo <= cm < hi)


REAL_BAND_SHARES = {name: float(np.mean([size_band(cm / 100) == name
                                         for cm in REAL_JACQUARD["object_long_side_cm"]]))
                    for name in BAND_NAMES}


def size_matched_rate(by_band: dict[str, Tally]) -> float:
    """The success rate at real Jacquard's size mix: each band's rate weighted by its share of real
    objects (NaN where a band has no trial)."""
    return float(sum(share * (by_band[name].rate() if name in by_band else float("nan"))
                     for name, share in REAL_BAND_SHARES.items()))


def moved(g: Grasp, which: str, rng: np.random.Generator, scale: float) -> Grasp:
    """One copy of ``g`` moved as set ``which`` says (pixel distances at 1024 px × ``scale``)."""
    def shift(r: float) -> Grasp:
        a = rng.uniform(0, 2 * np.pi)
        return g.translated(r * scale * np.cos(a), r * scale * np.sin(a))

    def disc(r: float) -> Grasp:
        a, rr = rng.uniform(0, 2 * np.pi), r * np.sqrt(rng.uniform())
        return g.translated(rr * scale * np.cos(a), rr * scale * np.sin(a))

    sign = rng.choice((-1.0, 1.0))
    if which == "unmoved":
        return g
    if which.startswith("centre"):
        return shift(float(which.split()[1][:-2]))
    if which.startswith("angle"):
        return replace(g, theta=g.theta + sign * float(which.split()[1][:-3]))
    if which.startswith("opening"):
        return replace(g, opening=g.opening * (1 + sign * float(which.split()[1][:-1]) / 100))
    if which == "1px/3deg/3%":
        out = disc(1.0)
        return replace(out, theta=g.theta + rng.uniform(-3, 3), opening=g.opening * rng.uniform(0.97, 1.03))
    if which == "detector":
        for _ in range(20):  # a near-miss that the rectangle metric still calls correct
            out = disc(4.0)
            out = replace(out, theta=g.theta + rng.uniform(-8, 8),
                          opening=g.opening * rng.uniform(0.85, 1.15))
            if is_correct(out, [g]):
                return out
        return g
    raise ValueError(which)


@dataclass
class Tally:
    """Outcomes of one set: successes, reasons, and where the rejections touch."""

    trials: int = 0
    successes: int = 0
    reasons: Counter = field(default_factory=Counter)
    where: Counter = field(default_factory=Counter)
    failures: list = field(default_factory=list)  # (scene, label, moved, reason) for pictures

    def add(self, other: Tally) -> None:
        self.trials += other.trials
        self.successes += other.successes
        self.reasons.update(other.reasons)
        self.where.update(other.where)
        self.failures += other.failures[: max(0, 400 - len(self.failures))]

    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")


def explain(loaded: LoadedScene, grasp: Grasp) -> str:
    """``stage: gripper→other`` for a rejected grasp."""
    scene = loaded.scene
    pose = trial_pose(loaded.view, grasp, scene.trial)
    jaw = snap_jaw(pose.jaw, tuple(sorted(scene.gripper.jaw_sizes)))
    sim = simulator_for(scene.objects, jaw, scene.physics, scene.gripper, scene.trial)
    e = sim.precheck.explain(scene.poses, sim.plan(pose))
    if e["outcome"] is None:
        return "none"
    depth = e["penetration"] * 1000
    band = "<0.5" if depth < 0.5 else "0.5-5" if depth < 5 else ">5"
    return f"{e['stage']}: {e['gripper']}->{e['other']} {band} mm"


def judge_set(loaded: LoadedScene, labels: list[Grasp], which: str, rng: np.random.Generator,
              tally: Tally) -> None:
    width = loaded.record.camera.width
    scale = width / 1024
    if which in RANDOM_SETS:
        on_mask, blind = RANDOM_SETS[which]
        mask = np.asarray(loaded.scene.mask) if on_mask else None
        camera = loaded.record.camera
        instances = loaded.scene.instances if on_mask and loaded.scene.cluttered else None
        # No object under any centre for the opening law: the opening is drawn as off the object.
        width_mask = np.zeros_like(mask) if blind else None
        tried = list(sample_uniform(camera, loaded.depth, SamplerConfig(), rng, len(labels), mask,
                                    width_mask=width_mask, instances=instances))
        pairs = [(None, g) for g in tried]
    else:
        pairs = [(g, moved(g, which, rng, scale)) for g in labels]
    outcomes = judge_grasps(loaded, [m for _, m in pairs])
    for (g, m), o in zip(pairs, outcomes, strict=True):
        tally.trials += 1
        tally.successes += o.success
        tally.reasons[o.reason] += 1
        if o.reason.startswith("rejected"):
            tally.where[explain(loaded, m)] += 1
        if not o.success and g is not None and len(tally.failures) < 400:
            tally.failures.append((loaded.name, g, m, o.reason))


def pictures(dataset: JacquardDataset, tallies: dict[str, Tally], out: Path, per_set: int = 6) -> None:
    """One row of crops per set: the label (blue) and the moved copy (red) on the depth image."""
    out.mkdir(parents=True, exist_ok=True)
    for which, t in tallies.items():
        if which in RANDOM_SETS or not t.failures:
            continue
        picked = t.failures[:: max(1, len(t.failures) // per_set)][:per_set]
        crops = []
        for name, g, m, reason in picked:
            depth = dataset.scene(name).perfect_depth
            img = colorize(np.asarray(depth))
            img = draw_grasps(img, [g, m], colours=[(60, 140, 255), (255, 40, 40)])
            r = int(max(g.opening, 40) * 1.2)
            x0, y0 = int(max(0, g.x - r)), int(max(0, g.y - r))
            crop = Image.fromarray(img[y0 : y0 + 2 * r, x0 : x0 + 2 * r]).resize((220, 220))
            crops.append(label(crop, f"{name} {reason}"))
        row = Image.new("RGB", (220 * len(crops), crops[0].height), "white")
        for i, c in enumerate(crops):
            row.paste(c, (220 * i, 0))
        row.save(out / f"{which.replace('/', '_').replace(' ', '_').replace('%', 'pc')}.png")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--from", dest="source", type=Path, help="an existing dataset")
    ap.add_argument("--objects", help="generate a geometry-only dataset from these objects first")
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench-robustness"))
    ap.add_argument("--config", help="TOML settings for that generation (e.g. another trial)")
    ap.add_argument("--scenes-per-object", default="1")
    ap.add_argument("--resolution", default="1024")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--labels-per-scene", type=int, default=40)
    ap.add_argument("--scenes", type=int, default=0, help="at most this many scenes (0: all)")
    ap.add_argument("--sets", default=";".join(SETS), help="set names separated by ';'")
    ap.add_argument("--pictures", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    data = args.source
    if data is None:
        if not args.objects:
            ap.error("give --from DATASET or --objects SRC")
        data = args.out / "data"
        cmd = [sys.executable, "-m", "jacquard.cli", "generate", "--no-render", "--objects", args.objects,
               "--scenes-per-object", args.scenes_per_object, "--resolution", args.resolution,
               "--seed", str(args.seed), "--out", str(data)]
        if args.config:
            cmd += ["--config", args.config]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True)
        print(r.stdout[-2500:], r.stderr[-1500:])
        print(f"generation: {time.perf_counter() - t0:.0f} s, exit code {r.returncode}")
    dataset = JacquardDataset(data)
    sets = [s.strip() for s in args.sets.split(";")]
    unknown = [s for s in sets if s not in KNOWN_SETS]
    if unknown:
        ap.error(f"unknown set(s) {unknown}; known: {'; '.join(KNOWN_SETS)}")
    tallies = {s: Tally() for s in sets}
    # Objects of the real-mesh evaluation set are also counted by their set (old: the 27 meshes
    # everything was tuned on; new: the ones added after), reported apart.
    mesh_sets = set_of()
    by_set: dict[str, dict[str, Tally]] = {}
    random_sets = [w for w in sets if w in RANDOM_SETS]
    by_band: dict[str, dict[str, Tally]] = {w: {} for w in random_sets}
    band_objects: dict[str, set[str]] = {}
    rng = np.random.default_rng(args.seed)
    scenes = [s for s in dataset.scenes() if s.grasps]
    if args.scenes:
        scenes = scenes[: args.scenes]
    if not scenes:
        sys.exit(f"{data}: no labelled scenes (a Jacquard dataset folder, or --objects to make one)")
    trial_defs: Counter = Counter()
    t0 = time.perf_counter()
    labels_total = 0
    for scene in scenes:
        loaded = load_scene(dataset.root, scene)
        trial_defs[loaded.scene.trial.definition] += 1
        group = mesh_sets.get(scene.name.split("_", 1)[1])
        part = by_set.setdefault(group, {s: Tally() for s in sets}) if group else None
        grasps = list(scene.grasps)
        pick = rng.permutation(len(grasps))[: args.labels_per_scene]
        labels = [grasps[i] for i in sorted(pick)]
        labels_total += len(labels)
        band = size_band(max(float(o.extents.max()) for o in loaded.objects))  # clutter: the largest
        band_objects.setdefault(band, set()).add(scene.name.split("_", 1)[1])
        for which in sets:
            one = Tally()
            judge_set(loaded, labels, which, np.random.default_rng([args.seed, zlib.crc32(which.encode()),
                                                                      labels_total]), one)
            for t in [tallies[which]] + ([part[which]] if part else []):
                t.add(one)
            if which in by_band:
                by_band[which].setdefault(band, Tally()).add(one)
    seconds = time.perf_counter() - t0
    print(f"\n{data}: {len(scenes)} labelled scenes, {labels_total} labels, trial definition "
          f"{dict(trial_defs)}, {seconds:.0f} s")
    report(tallies)
    for group, part in sorted(by_set.items()):
        n = sum(1 for s in scenes if mesh_sets.get(s.name.split("_", 1)[1]) == group)
        print(f"\nreal-mesh set {group!r} only ({n} scenes):")
        report(part, where=False)
    report_bands(by_band, band_objects)
    if args.pictures:
        pictures(dataset, tallies, args.pictures)
        print(f"pictures: {args.pictures}")
    if args.json:
        out = {"all": tallies, **by_set}
        figures = {g: {w: {"trials": t.trials, "successes": t.successes, "rate": t.rate(),
                           "reasons": dict(t.reasons), "where": dict(t.where)} for w, t in ts.items()}
                   for g, ts in out.items()}
        figures["size bands"] = {w: {"size-matched rate": size_matched_rate(bands),
                                     **{b: {"trials": t.trials, "rate": t.rate()} for b, t in bands.items()}}
                                 for w, bands in by_band.items()}
        args.json.write_text(json.dumps(figures, indent=1))


def report_bands(by_band: dict[str, dict[str, Tally]], band_objects: dict[str, set[str]]) -> None:
    """The random sets by object size, and at real Jacquard's size mix."""
    if not any(by_band.values()):
        return
    print("\nrandom rectangles by the object's longest side (objects; trials; success):")
    shares = "/".join(f"{v:.0%}" for v in REAL_BAND_SHARES.values())
    w = max([14, *map(len, by_band)])
    for which, bands in by_band.items():
        cells = [f"{b}: {len(band_objects.get(b, ()))} obj, {bands[b].trials}, {bands[b].rate():.2%}"
                 for b in BAND_NAMES if b in bands]
        print(f"  {which:{w}s} " + "; ".join(cells)
              + f"; at real Jacquard's sizes ({shares}): {size_matched_rate(bands):.2%}")


def report(tallies: dict[str, Tally], where: bool = True) -> None:
    """One line per set: success beside its target, the outcomes; then where rejections touch."""
    w = max([16, *map(len, tallies)])
    print(f"{'set':{w}s} {'trials':>6s} {'success':>8s} {'target':>8s}  outcomes")
    for which, t in tallies.items():
        target = TARGETS.get(which)
        ceiling = CEILINGS.get(which)
        rate = t.rate()
        verdict = ""
        if target is not None:
            verdict = f">={target:.1%} {'ok' if rate >= target else 'MISSED'}"
        elif ceiling is not None:
            verdict = f"<={ceiling:.0%} {'ok' if rate <= ceiling else 'MISSED'}"
        reasons = ", ".join(f"{k} {v}" for k, v in t.reasons.most_common() if k != "success")
        print(f"{which:{w}s} {t.trials:6d} {rate:8.2%} {verdict:>14s}  {reasons}")
    if not where:
        return
    print("\nwhere rejections touch (stage: gripper->other, penetration):")
    for which, t in tallies.items():
        if t.where and which not in RANDOM_SETS:
            print(f"  {which:{w}s} " + "; ".join(f"{k} {v}" for k, v in t.where.most_common(6)))


if __name__ == "__main__":
    main()
