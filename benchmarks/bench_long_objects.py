"""Benchmark: does a long object hold when grasped far from its centre, as real Jacquard labels it?

Run: ``python benchmarks/bench_long_objects.py [--data ROOT] [--min-long-cm 0]``

Real Jacquard labels elongated objects end to end (``jacquard stats``: the grasp centres of its
elongated samples span 88% of their length, with 1 cm jaws as often far out as near the centre).
This benchmark runs, on every elongated labelled scene of ROOT (mask aspect at least 2.5, long side at
least ``--min-long-cm``), grasps across the object at 0, 20, 40, 60, 80 and 90% of its half-length
from its centre (both sides; closing across the long axis, opening 1.5 × the mask's width there; jaws
1, 2, 4 and 6 cm) under several torsional frictions of the pads, and prints the success share at each
distance: where it falls with the distance, only the middle of long objects gets labels.

The scenes are only the settled objects: the pads' friction plays no part in settling, so any dataset
of ours serves. Without ``--data``, 27 built-in objects × 2 scenes are generated geometry-only at 512²
into /tmp/bench-long-objects (a few minutes).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np

from jacquard.config.sim import TORSIONAL_FRICTION_M
from jacquard.formats.jacquard import JacquardDataset, dataset_camera
from jacquard.grasp import Grasp, trial_pose
from jacquard.masks import mask_axes
from jacquard.scene import Scene
from jacquard.sgt.judge import load_scene
from jacquard.sim.trial import run_trials
from jacquard.stats import ELONGATED_ASPECT, object_size_cm

DISTANCES = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9)  # fractions of the half-length from the mask's centroid
JAWS_CM = (1, 2, 4, 6)
TORSIONS_M = (0.005, 0.05, 0.1, TORSIONAL_FRICTION_M, 0.4)
DEFAULT_DATA = Path("/tmp/bench-long-objects")


def axis_grasps(scene, camera) -> tuple[list[Grasp], list[float]] | None:
    """Grasps across an elongated scene's object along its long axis, and each one's distance (as a
    fraction of the half-length); None when the object is not elongated."""
    mask = scene.mask > 0
    axes = mask_axes(mask)
    if axes is None or axes.aspect < ELONGATED_ASPECT:
        return None
    centroid, long_axis, short_axis = axes.centroid, axes.major, axes.minor
    along, across = axes.offsets @ long_axis, axes.offsets @ short_axis
    px_per_cm = camera.intrinsics.fx * 0.01 / float(np.median(scene.perfect_depth[mask]))
    theta = float(np.degrees(np.arctan2(short_axis[1], short_axis[0])))
    grasps, distances = [], []
    for r in DISTANCES:
        for end in ((along.max(),) if r == 0 else (along.max(), along.min())):
            t = r * end
            centre = centroid + t * long_axis
            near = np.abs(along - t) < 1.0
            width = float(np.ptp(across[near]) + 1.0) if near.any() else 10.0
            for jaw in JAWS_CM:
                grasps.append(Grasp(float(centre[0]), float(centre[1]), theta, 1.5 * width, jaw * px_per_cm))
                distances.append(r)
    return grasps, distances


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=None, help="a dataset of ours (default: generate one)")
    p.add_argument("--min-long-cm", type=float, default=0.0, help="only objects at least this long")
    args = p.parse_args()
    root = args.data
    if root is None:
        root = DEFAULT_DATA
        if not (root / "dataset.json").is_file():
            subprocess.run([sys.executable, "-m", "jacquard.cli", "generate", "--objects", "builtin:27",
                            "--scenes-per-object", "2", "--resolution", "512", "--candidates", "600",
                            "--no-render", "--out", str(root)], check=True)
    counts = {t: {r: [0, 0] for r in DISTANCES} for t in TORSIONS_M}
    scenes = 0
    for scene in JacquardDataset(root).scenes():
        if not scene.has("mask") or not len(scene.grasps):
            continue
        camera = dataset_camera(root, scene.mask.shape[1])
        found = axis_grasps(scene, camera)
        if found is None:
            continue
        size = object_size_cm(scene.mask, scene.perfect_depth, camera)
        if size is None or size[0] < args.min_long_cm:
            continue
        grasps, distances = found
        loaded = load_scene(root, scene)
        rebuilt = Scene.from_record(loaded.record, loaded.obj)
        poses = [trial_pose(loaded.view, g, loaded.record.trial) for g in grasps]
        for torsion in TORSIONS_M:
            f = loaded.record.gripper.finger_friction
            gripper = loaded.record.gripper.model_copy(update={"finger_friction": (f[0], torsion, f[2])})
            results = run_trials(rebuilt.state, poses, physics=rebuilt.physics, gripper=gripper,
                                 trial=loaded.record.trial)
            for r, result in zip(distances, results, strict=True):
                counts[torsion][r][0] += result.success
                counts[torsion][r][1] += 1
        scenes += 1
        print(f"  {scene.name:<34} {size[0]:5.1f} cm long, {loaded.obj.mass:.2f} kg", flush=True)
    print(f"\n{scenes} elongated scenes of {root}: grasp success by distance from the centre "
          "(fraction of the half-length)")
    print("  torsional friction (m)   " + "".join(f"{r:>10.1f}" for r in DISTANCES))
    for torsion in TORSIONS_M:
        mark = "  (default)" if torsion == TORSIONAL_FRICTION_M else ""
        cells = "".join(f"{ok / n:>10.0%}" if n else f"{'-':>10}" for ok, n in counts[torsion].values())
        print(f"  {torsion:<24g} {cells}{mark}")


if __name__ == "__main__":
    main()
