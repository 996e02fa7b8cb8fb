"""Benchmark: where a trial's CPU goes, one object per scene against a pile, and what would cut it.

Run: ``python benchmarks/bench_trial_cost.py --from DIR [--from DIR ...] [--scenes 8] [--labels 25]
[--variants no-object-contacts,hulls32]``

For each dataset (e.g. ``bench_clutter.py``'s ``n1`` and ``n5``), its own labels are tried again in
the step loop of their scene's trial model (``GraspSimulator.run``, every object rebuilt as SGT
rebuilds it) with MuJoCo's timers on, and the figures are those of all their steps together:

* milliseconds per step, and the share of a step by MuJoCo stage (narrow-phase collision, the
  constraint solver, ...);
* contacts and constraint rows per step, and the kinematic trees awake per step (the gripper is
  one; a resting object that sleeps is not counted);
* per scene: its objects' hull counts and its milliseconds per step, the heaviest first.

A label succeeds again by construction; what differs between the datasets is what a step costs.

The kinematic pre-check is timed too, on the same labels and as many random rectangles on the
mask (most of what annotation checks are misses): CPU per check with its bounding-sphere filter
(``jacquard.sim.reject``) against every gripper–hull pair handed to MuJoCo, and whether every
verdict and stopping point agree.

``--variants`` tries the same labels again, in the same run (so that the ratios are the figures
on a shared machine), on a changed model:

* ``no-object-contacts``: objects do not collide with each other (the gripper and the plane still
  collide with everything): what object-against-object contacts cost. The objects then pass
  through each other, so only the time is a figure, not the outcomes;
* ``hulls<B>`` (e.g. ``hulls32``): every object's hulls merged to at most B, as a hull budget in
  the decomposition would make them (:func:`merge_hulls`): the time, the share of outcomes (and of
  the object lifted) the same as the scene's own, and the hulls' volume growth.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import itertools
import time
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from jacquard.annotate.sampler import sample_uniform
from jacquard.config.annotate import AnnotationConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.grasp import trial_pose
from jacquard.objects.types import PreparedObject
from jacquard.sgt.judge import load_scene
from jacquard.sim import reject
from jacquard.sim.model import usable_hulls
from jacquard.sim.trial import GraspSimulator, TrialResult

STAGES = ("COL_NARROW", "COL_BROAD", "CONSTRAINT", "POS_MAKE", "POS_KINEMATICS", "VELOCITY", "ADVANCE")
AS_MADE = "as-made"
NO_OBJECT_CONTACTS = "no-object-contacts"
NEAR_HULLS = 0.01  # hulls whose boxes come this close (× the object's longest side) may merge


def merge_hulls(hulls: list[np.ndarray], budget: int) -> list[np.ndarray]:
    """Hulls merged pairwise, the neighbouring pair whose union's convex hull adds the least volume
    first, until at most ``budget`` are left (what a hull cap in a decomposition does)."""
    pieces: dict[int, np.ndarray] = {}
    volume: dict[int, float] = {}
    for i, h in enumerate(hulls):
        hull = ConvexHull(h)
        pieces[i], volume[i] = h[hull.vertices], hull.volume
    gap = NEAR_HULLS * float(np.ptp(np.concatenate(hulls), axis=0).max())
    boxes = {i: (p.min(axis=0), p.max(axis=0)) for i, p in pieces.items()}
    heap: list[tuple[float, int, int]] = []

    def consider(a: int, b: int, near: bool = True) -> None:
        (lo_a, hi_a), (lo_b, hi_b) = boxes[a], boxes[b]
        if near and not (np.all(lo_a - gap <= hi_b) and np.all(lo_b - gap <= hi_a)):
            return
        added = ConvexHull(np.concatenate([pieces[a], pieces[b]])).volume - volume[a] - volume[b]
        heapq.heappush(heap, (added, a, b))

    for a, b in itertools.combinations(sorted(pieces), 2):
        consider(a, b)
    new = len(hulls)
    while len(pieces) > budget:
        if not heap:  # no neighbours left: any pair
            for a, b in itertools.combinations(sorted(pieces), 2):
                consider(a, b, near=False)
        _, a, b = heapq.heappop(heap)
        if a not in pieces or b not in pieces:
            continue
        union = np.concatenate([pieces.pop(a), pieces.pop(b)])
        hull = ConvexHull(union)
        pieces[new], volume[new] = union[hull.vertices], hull.volume
        boxes[new] = (pieces[new].min(axis=0), pieces[new].max(axis=0))
        del volume[a], volume[b]
        for other in list(pieces):
            if other != new:
                consider(other, new)
        new += 1
    return [pieces[i] for i in sorted(pieces)]


def with_hull_budget(obj: PreparedObject, budget: int) -> tuple[PreparedObject, float | None]:
    """The object with its hulls merged to ``budget``, and the merged hulls' volume over the
    original's (None: it had no more hulls than that, and is unchanged)."""
    hulls = usable_hulls(obj.hulls)
    if len(hulls) <= budget:
        return obj, None
    merged = merge_hulls(hulls, budget)
    growth = sum(ConvexHull(h).volume for h in merged) / sum(ConvexHull(h).volume for h in hulls)
    return dataclasses.replace(obj, hulls=merged, hull_hash=f"{obj.hull_hash}-hulls{budget}"), growth


def without_object_contacts(model: mujoco.MjModel) -> None:
    """Objects stop colliding with each other; the plane and the gripper still collide with them.

    Objects get contype 2 / conaffinity 1, the plane 1 / 2, the gripper 1 / 3: a pair collides when
    one's contype meets the other's conaffinity, which two objects' bits never do."""
    objects = {int(model.jnt_bodyid[j]) for j in range(model.njnt)
               if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE}
    for g in range(model.ngeom):
        if not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue  # visual-only geoms stay so
        body = int(model.geom_bodyid[g])
        bits = (2, 1) if body in objects else (1, 2) if body == 0 else (1, 3)
        model.geom_contype[g], model.geom_conaffinity[g] = bits


class Tally:
    """Steps, wall time, MuJoCo stage times and per-step counts of one variant's trials."""

    def __init__(self) -> None:
        self.timers = {name: 0.0 for name in STAGES}
        self.totals = {"steps": 0, "contacts": 0, "rows": 0, "awake": 0}
        self.wall = 0.0
        self.trials = 0
        self.same = 0
        self.growth: list[float] = []

    def count(self, _: int, d: mujoco.MjData) -> None:
        self.totals["steps"] += 1
        self.totals["contacts"] += d.ncon
        self.totals["rows"] += d.nefc
        self.totals["awake"] += d.ntree_awake

    def run(self, sim: GraspSimulator, scene, pose) -> TrialResult:
        for t in sim.data.timer:
            t.duration, t.number = 0.0, 0
        t0 = time.perf_counter()
        result = sim.run(scene, pose, callback=self.count)
        self.wall += time.perf_counter() - t0
        for name in STAGES:
            self.timers[name] += sim.data.timer[getattr(mujoco.mjtTimer, f"mjTIMER_{name}")].duration
        self.trials += 1
        return result

    def ms_per_step(self) -> float:
        return 1e3 * self.wall / max(1, self.totals["steps"])

    def figures(self) -> dict:
        n = max(1, self.totals["steps"])
        return {"ms per step": self.ms_per_step(),
                "share of a step": {k: v / self.wall for k, v in self.timers.items()} if self.wall else {},
                "contacts per step": self.totals["contacts"] / n,
                "constraint rows per step": self.totals["rows"] / n,
                "trees awake per step": self.totals["awake"] / n,
                "same outcome": self.same / max(1, self.trials),
                "objects merged": len(self.growth),
                "hull volume growth, median": float(np.median(self.growth)) if self.growth else 1.0,
                "hull volume growth, max": float(np.max(self.growth)) if self.growth else 1.0}


def time_precheck(loaded, grasps, rng: np.random.Generator) -> dict:
    """CPU of the pre-check on ``grasps`` and as many random rectangles, filtered and unfiltered."""
    s = loaded.scene
    randoms = sample_uniform(s.camera, np.asarray(s.depth, dtype=np.float32), AnnotationConfig().sampler,
                             rng, n=len(grasps), mask=s.mask)
    poses = []
    for g in [*grasps, *randoms]:
        try:
            poses.append(trial_pose(loaded.view, g, s.trial))
        except ValueError:  # off the image or without depth: no pose to check
            continue
    sims = {j: GraspSimulator(s.state.objects, j, s.physics, s.gripper, s.trial)
            for j in sorted({p.jaw for p in poses})}
    plans = [(sims[p.jaw], sims[p.jaw].plan(p)) for p in poses]
    cpu, verdicts = {}, {}
    few = reject.FEW_HULLS
    for name, limit in (("every pair", 10**9), ("filtered", few)):
        reject.FEW_HULLS = limit
        try:
            start = time.process_time()
            verdicts[name] = [(o, q.mocap_pos.tobytes()) for o, q in
                              (sim.precheck.admit(s.state.poses, plan) for sim, plan in plans)]
            cpu[name] = time.process_time() - start
        finally:
            reject.FEW_HULLS = few
    for sim in sims.values():
        sim.close()
    return {"checks": len(plans), "cpu": cpu, "agree": verdicts["filtered"] == verdicts["every pair"]}


def variant_objects(objects: tuple[PreparedObject, ...], variant: str, tally: Tally,
                    budgets: dict[tuple[str, int], tuple[PreparedObject, float | None]]
                    ) -> tuple[PreparedObject, ...]:
    if not variant.startswith("hulls"):
        return objects
    budget = int(variant.removeprefix("hulls"))
    out = []
    for o in objects:
        key = (o.hull_hash, budget)
        if key not in budgets:
            budgets[key] = with_hull_budget(o, budget)
        obj, growth = budgets[key]
        if growth is not None:
            tally.growth.append(growth)
        out.append(obj)
    return tuple(out)


def measure(root: Path, scenes: int, labels: int, seed: int, variants: list[str]) -> dict:
    rng = np.random.default_rng(seed)
    tallies = {v: Tally() for v in [AS_MADE, *variants]}
    budgets: dict[tuple[str, int], tuple[PreparedObject, float | None]] = {}
    per_scene = []
    pre = {"checks": 0, "filtered": 0.0, "every pair": 0.0, "agree": True}
    for scene in list(JacquardDataset(root))[:scenes]:
        loaded = load_scene(root, scene)
        s = loaded.scene
        grasps = [scene.grasps[i] for i in rng.choice(len(scene.grasps), min(labels, len(scene.grasps)),
                                                      replace=False)]
        poses = [trial_pose(loaded.view, g, s.trial) for g in grasps]
        timed = time_precheck(loaded, grasps, rng)
        pre["checks"] += timed["checks"]
        pre["agree"] &= timed["agree"]
        for name, seconds in timed["cpu"].items():
            pre[name] += seconds
        base = tallies[AS_MADE]
        steps_before, wall_before = base.totals["steps"], base.wall
        reference: list[TrialResult] = []
        for variant, tally in tallies.items():
            objects = variant_objects(s.state.objects, variant, tally, budgets)
            sims: dict[float, GraspSimulator] = {}
            for i, pose in enumerate(poses):
                if pose.jaw not in sims:
                    sims[pose.jaw] = GraspSimulator(objects, pose.jaw, s.physics, s.gripper, s.trial)
                    if variant == NO_OBJECT_CONTACTS:
                        without_object_contacts(sims[pose.jaw].model)
                result = tally.run(sims[pose.jaw], s.state.poses, pose)
                if variant == AS_MADE:
                    reference.append(result)
                tally.same += (result.reason, result.lifted) == (reference[i].reason, reference[i].lifted)
            for sim in sims.values():
                sim.close()
        steps = base.totals["steps"] - steps_before
        per_scene.append((1e3 * (base.wall - wall_before) / max(1, steps), scene.name,
                          [len(usable_hulls(o.hulls)) for o in s.state.objects]))
    return {"root": str(root), **tallies[AS_MADE].figures(),
            "variants": {v: t.figures() for v, t in tallies.items() if v != AS_MADE}, "precheck": pre,
            "scenes": sorted(per_scene, reverse=True)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--from", dest="roots", type=Path, action="append", required=True)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--labels", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", default="", help="comma-separated: no-object-contacts, hulls<B>")
    args = ap.parse_args()
    variants = [v for v in args.variants.split(",") if v]
    for v in variants:
        if v != NO_OBJECT_CONTACTS and not (v.startswith("hulls") and v.removeprefix("hulls").isdigit()):
            ap.error(f"unknown variant {v!r} (no-object-contacts or hulls<B>)")
    mujoco.set_mjcb_time(time.perf_counter)  # the timers read this clock
    for root in args.roots:
        r = measure(root, args.scenes, args.labels, args.seed, variants)
        shares = ", ".join(f"{k.lower()} {v:.0%}" for k, v in r["share of a step"].items())
        print(f"{r['root']}: {r['ms per step']:.3f} ms/step ({shares}); per step: contacts "
              f"{r['contacts per step']:.1f}, constraint rows {r['constraint rows per step']:.1f}, "
              f"trees awake {r['trees awake per step']:.2f}")
        pre = r["precheck"]
        print(f"  pre-check: {pre['checks']} checks, {1e3 * pre['filtered'] / max(1, pre['checks']):.2f} ms "
              f"each with the sphere filter, {1e3 * pre['every pair'] / max(1, pre['checks']):.2f} ms with "
              f"every pair (× {pre['filtered'] / max(pre['every pair'], 1e-9):.2f}); verdicts "
              f"{'all the same' if pre['agree'] else 'DIFFER'}")
        for v, f in r["variants"].items():
            narrow = f["share of a step"].get("COL_NARROW", 0.0)
            ratio = f["ms per step"] / r["ms per step"]
            line = (f"  {v:<20} {f['ms per step']:.3f} ms/step (× {ratio:.2f}), "
                    f"narrow phase {narrow:.0%}, contacts {f['contacts per step']:.1f}")
            if v != NO_OBJECT_CONTACTS:
                line += (f", same outcome {f['same outcome']:.1%}; {f['objects merged']} objects' hulls "
                         f"merged, their volume × {f['hull volume growth, median']:.3f} median, "
                         f"× {f['hull volume growth, max']:.3f} most")
            print(line)
        for ms, name, hulls in r["scenes"]:
            print(f"  {name:<24} {ms:6.3f} ms/step  hulls per object {hulls}")


if __name__ == "__main__":
    main()
