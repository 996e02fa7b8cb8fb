"""Benchmark: do our labels hold up? SGT self-consistency, random baselines, per-scene statistics.

Run: ``python benchmarks/bench_labels.py [--objects builtin:10] [--out /tmp/bench-labels]
[--scenes-per-object 1] [--resolution 1024] [--candidates 2000] [--determinism]``

1. ``jacquard generate --no-render`` writes a geometry-only dataset (skipped with ``--reuse``).
2. ``jacquard sgt`` in a fresh process re-simulates every written grasp (the peers' ``--jacquard-output``
   format, full precision): target >= 99 % success.
3. The same for random rectangles on the same scenes: centres uniform over the image, and centres
   uniform on the object mask (random angle, opening 1–10 cm, 2 cm jaw).
4. Per-scene statistics beside the real samples' (median distinct positions, jaw variants per position).
5. With ``--determinism``: a second generation in another process must write identical files.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from jacquard.annotate.sampler import sample_uniform
from jacquard.config.annotate import SamplerConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.pipeline.manifest import MANIFEST
from jacquard.scene import SceneRecord
from jacquard.sgt.predictions import Prediction
from jacquard.stats import dataset_stats

SAMPLES = Path(__file__).resolve().parents[1].parent / "shared" / "jacquard-samples"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "jacquard.cli", *args], capture_output=True, text=True)


def write_predictions(preds: list[Prediction], path: Path) -> Path:
    path.write_text("".join(f"{p.scene}\n{';'.join(repr(v) for v in p.grasp.as_tuple())}\n" for p in preds))
    return path


def sgt(dataset: Path, preds: Path) -> dict:
    t0 = time.perf_counter()
    r = cli("sgt", "--dataset", str(dataset), "--predictions", str(preds), "--json")
    if r.returncode != 0:
        raise SystemExit(r.stderr)
    out = json.loads(r.stdout)
    out["seconds"] = time.perf_counter() - t0
    return out


def random_rectangles(dataset: Path, per_scene: int, on_mask: bool, seed: int) -> list[Prediction]:
    rng = np.random.default_rng(seed)
    preds: list[Prediction] = []
    for scene in JacquardDataset(dataset):
        record = SceneRecord.from_dict(scene.scene_info)
        mask = scene.mask if on_mask else None
        for g in sample_uniform(record.camera, scene.perfect_depth, SamplerConfig(), rng, per_scene, mask):
            preds.append(Prediction(scene.name, g, len(preds)))
    return preds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="builtin:10")
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench-labels"))
    ap.add_argument("--scenes-per-object", default="1")
    ap.add_argument("--resolution", default="1024")
    ap.add_argument("--candidates", default="2000")
    ap.add_argument("--seed", default="0")
    ap.add_argument("--random-per-scene", type=int, default=200)
    ap.add_argument("--reuse", action="store_true", help="use an existing dataset at --out")
    ap.add_argument("--determinism", action="store_true", help="generate twice and compare files")
    args = ap.parse_args()
    data = args.out / "data"
    gen_args = ["generate", "--no-render", "--objects", args.objects, "--scenes-per-object",
                args.scenes_per_object, "--resolution", args.resolution, "--candidates", args.candidates,
                "--seed", args.seed]
    if not args.reuse:
        t0 = time.perf_counter()
        r = cli(*gen_args, "--out", str(data))
        print(r.stdout[-3000:])
        print(f"generation: {time.perf_counter() - t0:.0f} s, exit code {r.returncode}")

    ours = [Prediction(s.name, g, 0) for s in JacquardDataset(data) for g in s.grasps]
    rows = [("written grasps", sgt(data, write_predictions(ours, args.out / "ours.txt")))]
    for on_mask, label in ((False, "random, image"), (True, "random, on mask")):
        preds = random_rectangles(data, args.random_per_scene, on_mask, seed=1)
        rows.append((label, sgt(data, write_predictions(preds, args.out / f"random_{on_mask}.txt"))))
    print(f"\n{'SGT (fresh process)':22s} {'trials':>7s} {'successes':>9s} {'rate':>8s} {'seconds':>8s}")
    for label, r in rows:
        rate, secs = r["success_rate"], r["seconds"]
        print(f"{label:22s} {r['trials']:7d} {r['successes']:9d} {rate:8.2%} {secs:8.1f}")

    ours_stats = dataset_stats(data)
    print(f"\n{'per scene':34s} {'ours':>8s} {'real samples':>13s}")
    real = dataset_stats(SAMPLES) if SAMPLES.is_dir() else None
    for key in ("scenes", "positions_per_scene_median", "variants_per_position_mean"):
        rv = f"{real[key]:.4g}" if real else "n/a"
        print(f"{key:34s} {ours_stats[key]:8.4g} {rv:>13s}")
    print("jaw sizes (rows):", ours_stats["jaw_size_histogram_cm"])

    if args.determinism:
        again = args.out / "again"
        r = cli(*gen_args, "--out", str(again))
        # Every file but the manifest, which records timings.
        files = sorted(p.relative_to(data) for p in data.rglob("*") if p.is_file() and p.name != MANIFEST)
        same = all(filecmp.cmp(data / f, again / f, shallow=False) for f in files)
        print(f"\ndeterminism: {len(files)} files (scenes and card), identical in a second process: {same}")


if __name__ == "__main__":
    main()
