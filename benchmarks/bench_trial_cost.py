"""Benchmark: where a trial's CPU goes, one object per scene against a pile.

Run: ``python benchmarks/bench_trial_cost.py --from DIR [--from DIR ...] [--scenes 8] [--labels 25]``

For each dataset (e.g. ``bench_clutter.py``'s ``n1`` and ``n5``), its own labels are tried again in
the step loop of their scene's trial model (``GraspSimulator.run``, every object rebuilt as SGT
rebuilds it) with MuJoCo's timers on, and the figures are those of all their steps together:

* milliseconds per step, and the share of a step by MuJoCo stage (narrow-phase collision, the
  constraint solver, ...);
* contacts and constraint rows per step, and the kinematic trees awake per step (the gripper is
  one; a resting object that sleeps is not counted);
* per scene: its objects' hull counts and its milliseconds per step, the heaviest first.

A label succeeds again by construction; what differs between the datasets is what a step costs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mujoco
import numpy as np

from jacquard.formats.jacquard import JacquardDataset
from jacquard.grasp import trial_pose
from jacquard.sgt.judge import load_scene
from jacquard.sim.model import usable_hulls
from jacquard.sim.trial import simulator_for

STAGES = ("COL_NARROW", "COL_BROAD", "CONSTRAINT", "POS_MAKE", "POS_KINEMATICS", "VELOCITY", "ADVANCE")


def measure(root: Path, scenes: int, labels: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    timers = {name: 0.0 for name in STAGES}
    totals = {"steps": 0, "contacts": 0, "rows": 0, "awake": 0}
    wall = 0.0
    per_scene = []
    for scene in list(JacquardDataset(root))[:scenes]:
        loaded = load_scene(root, scene)
        s = loaded.scene
        grasps = [scene.grasps[i] for i in rng.choice(len(scene.grasps), min(labels, len(scene.grasps)),
                                                      replace=False)]
        steps_before, wall_before = totals["steps"], wall

        def count(_: int, d: mujoco.MjData) -> None:
            totals["steps"] += 1
            totals["contacts"] += d.ncon
            totals["rows"] += d.nefc
            totals["awake"] += d.ntree_awake

        for g in grasps:
            pose = trial_pose(loaded.view, g, s.trial)
            sim = simulator_for(s.state.objects, pose.jaw, s.physics, s.gripper, s.trial)
            for t in sim.data.timer:
                t.duration, t.number = 0.0, 0
            t0 = time.perf_counter()
            sim.run(s.state.poses, pose, callback=count)
            wall += time.perf_counter() - t0
            for name in STAGES:
                timers[name] += sim.data.timer[getattr(mujoco.mjtTimer, f"mjTIMER_{name}")].duration
        steps = totals["steps"] - steps_before
        per_scene.append((1e3 * (wall - wall_before) / max(1, steps), scene.name,
                          [len(usable_hulls(o.hulls)) for o in s.state.objects]))
    n = max(1, totals["steps"])
    return {"root": str(root), "ms per step": 1e3 * wall / n,
            "share of a step": {k: v / wall for k, v in timers.items()} if wall else {},
            "contacts per step": totals["contacts"] / n, "constraint rows per step": totals["rows"] / n,
            "trees awake per step": totals["awake"] / n, "scenes": sorted(per_scene, reverse=True)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--from", dest="roots", type=Path, action="append", required=True)
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--labels", type=int, default=25)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    mujoco.set_mjcb_time(time.perf_counter)  # the timers read this clock
    for root in args.roots:
        r = measure(root, args.scenes, args.labels, args.seed)
        shares = ", ".join(f"{k.lower()} {v:.0%}" for k, v in r["share of a step"].items())
        print(f"{r['root']}: {r['ms per step']:.3f} ms/step ({shares}); per step: contacts "
              f"{r['contacts per step']:.1f}, constraint rows {r['constraint rows per step']:.1f}, "
              f"trees awake {r['trees awake per step']:.2f}")
        for ms, name, hulls in r["scenes"]:
            print(f"  {name:<24} {ms:6.3f} ms/step  hulls per object {hulls}")


if __name__ == "__main__":
    main()
