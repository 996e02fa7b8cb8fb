"""Benchmark: distinct successful grasps per 1000 trials, edge-density sampler vs uniform sampling.

Run: ``python benchmarks/bench_sampling.py [--objects builtin:6] [--candidates 1000] [--resolution 512]``

Both strategies label the same settled scenes with the real annotation pipeline (pass 1 with the
2 cm jaw, then near-duplicate removal; pass 2 is skipped, it does not depend on the sampler) and
try every candidate (no early stop). A *trial* is one candidate tried: rejected kinematically or
simulated. "Distinct" means positions left after deduplication. Target: edges >= 5x uniform.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from jacquard.annotate.annotate import annotate_scene
from jacquard.camera import jacquard_camera
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.stages import prepare_scene_object, settle_scene
from jacquard.raycast import MeshRaycaster
from jacquard.scene import Scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="builtin:6")
    ap.add_argument("--candidates", type=int, default=1000)
    ap.add_argument("--resolution", type=int, default=512)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    base = GenerateConfig(seed=args.seed, resolution=args.resolution)
    camera = jacquard_camera(args.resolution)
    totals = {"edges": [0, 0, 0], "uniform": [0, 0, 0]}  # distinct, trials, simulated
    header = ("scene", "strategy", "trials", "simulated", "successes", "distinct")
    print(f"{header[0]:32s} {header[1]:8s} " + " ".join(f"{h:>9s}" for h in header[2:]))
    t0 = time.perf_counter()
    for ref in resolve_objects(args.objects, seed=args.seed):
        obj = prepare_scene_object(ref, base)
        result = settle_scene(obj, 0, base)[1]
        pose = result.pose
        depth, mask = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces).render(
            camera, (pose.position, pose.quaternion))
        for strategy in ("edges", "uniform"):
            config = AnnotationConfig(
                sampler=SamplerConfig(candidates=args.candidates, strategy=strategy),
                stale_chunks=0, first_jaw_m=0.02)
            # No pass 2: a gripper with the 2 cm jaw only.
            gripper = base.gripper.model_copy(update={"jaw_sizes": (0.02,)})
            scene = Scene(obj, pose, camera, base.physics, gripper, base.trial, given_depth=depth,
                          given_mask=mask)
            ann = annotate_scene(scene, np.random.default_rng(7), config)
            s = ann.stats
            tot = totals[strategy]
            tot[0] += s["positions"]
            tot[1] += s["pass1_tried"]
            tot[2] += s["simulated_trials"]
            row = (s["pass1_tried"], s["simulated_trials"], s["pass1_successes"], s["positions"])
            print(f"{obj.name:32s} {strategy:8s} " + " ".join(f"{v:9d}" for v in row))
    print()
    rate = {k: 1000 * v[0] / max(v[1], 1) for k, v in totals.items()}
    per_sim = {k: 1000 * v[0] / max(v[2], 1) for k, v in totals.items()}
    for k in totals:
        print(f"{k:8s}: {rate[k]:7.2f} distinct successful grasps per 1000 trials "
              f"({per_sim[k]:.2f} per 1000 simulated trials)")
    ratio = rate["edges"] / rate["uniform"] if rate["uniform"] else float("inf")
    print(f"ratio edges / uniform: {ratio:.1f}x (target >= 5x)   [{time.perf_counter() - t0:.0f} s]")


if __name__ == "__main__":
    main()
