"""Benchmark: fidelity of our stereo depth to real Jacquard's, and Cycles vs ray-cast IR pairs.

Run: ``python benchmarks/bench_stereo_fidelity.py [--objects builtin:10] [--scenes-per-object 2]
[--resolution 1024] [--from DATASET] [--ir raycast|blender|both] [--samples ../shared/jacquard-samples]``

In one run, for the real samples and for our scenes alike, per scene: stereo invalid fraction
(whole image, object pixels) and mean absolute error of stereo vs perfect depth (whole image,
object pixels; over pixels valid in both); then medians over scenes. Target: every figure within
×1.5 of the real one.

Our scenes are built as ``jacquard generate`` builds them (objects prepared and settled with the same
derived seeds, the Jacquard camera, perfect depth and mask by ray casting) but without annotation,
or read from a generated dataset (``--from``, its ``scene.json`` files). Stereo depth comes from
:func:`jacquard.render.stereo.render_stereo_depth` with the default :class:`StereoConfig`.

``--ir blender`` (or ``both``) also renders each IR pair with Cycles (``BlenderRenderer``) and
compares its SGM error with the ray-cast pair's on the same scenes, the ray caster then given
Cycles' IR albedo for every surface so that both render the same physics. "Within noise" is
judged against the ray-cast path's own seed-to-seed spread (the same scene, two noise seeds).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from jacquard.camera import jacquard_camera
from jacquard.config.generate import GenerateConfig
from jacquard.config.render import StereoConfig
from jacquard.formats.jacquard import STEREO_INVALID, JacquardDataset, scene_name
from jacquard.objects.source import resolve_objects
from jacquard.objects.types import PreparedObject
from jacquard.pipeline.stages import make_scene_record, prepare_scene_object, settle_scene
from jacquard.raycast import MeshRaycaster
from jacquard.render.stereo import render_stereo_depth
from jacquard.scene import SceneRecord
from jacquard.seeds import derive_seed
from jacquard.store import put_object

SAMPLES = Path(__file__).resolve().parents[1].parent / "shared" / "jacquard-samples"
FIGURES = ("invalid_image_%", "invalid_image_no_left_band_%", "invalid_per_object_px_%",
           "invalid_object_%", "mae_image_mm", "mae_object_mm")
REAL = {"invalid_image_%": 0.18, "invalid_image_no_left_band_%": 0.10, "invalid_per_object_px_%": 6.1,
        "invalid_object_%": 2.4, "mae_image_mm": 2.3, "mae_object_mm": 3.2}
# Half of real Jacquard's invalid image pixels (0.18%) lie in the leftmost eighth of the columns: a
# band along the left edge (its two leftmost columns are 13.7% invalid), where its sensor's other
# camera did not see. Our rig covers the whole RGB view by design (tests/test_stereo.py
# ::test_no_invalid_band_at_image_edges), so the fair image figure leaves those columns out (real:
# 0.10% of the remaining pixels).
LEFT_BAND = 1 / 8
# Shadows and occlusions hug the object, so an image's invalid share grows with the object's size in
# the view: a set of larger objects than the ten real samples (their masks fill at most 7.9% of the
# image) misses the image figures at the same sensor. "invalid_per_object_px_%" (invalid pixels
# outside the left band per object pixel there) compares the sensor itself across object mixes.
TOLERANCE = 1.5
Scene = tuple[SceneRecord, PreparedObject, MeshRaycaster, np.ndarray, np.ndarray]


def figures(stereo: np.ndarray, perfect: np.ndarray, mask: np.ndarray) -> dict[str, float]:
    """The figures of one scene (and the invalid fraction of the 2-px image border)."""
    invalid = stereo == STEREO_INVALID
    valid = ~invalid & np.isfinite(perfect) & (perfect > 0)
    error = np.abs(stereo.astype(np.float64) - perfect)
    border = max(invalid[:, :2].mean(), invalid[:, -2:].mean(), invalid[:2].mean(), invalid[-2:].mean())
    band = int(invalid.shape[1] * LEFT_BAND)
    object_px = int(mask[:, band:].sum())
    return {
        "invalid_image_%": 100 * invalid.mean(),
        "invalid_image_no_left_band_%": 100 * invalid[:, band:].mean(),
        "invalid_per_object_px_%": 100 * invalid[:, band:].sum() / object_px if object_px else float("nan"),
        "invalid_object_%": 100 * invalid[mask].mean() if mask.any() else float("nan"),
        "mae_image_mm": 1000 * error[valid].mean(),
        "mae_object_mm": 1000 * error[valid & mask].mean() if (valid & mask).any() else float("nan"),
        "edge_band_%": 100 * border,
    }


def real_figures(root: Path) -> list[dict[str, float]]:
    return [figures(s.stereo_depth, s.perfect_depth, s.mask) for s in JacquardDataset(root)]


def built_scenes(spec: str, per_object: int, resolution: int, seed: int) -> Iterator[Scene]:
    """Settled scenes as ``jacquard generate`` makes them, without annotation."""
    config = GenerateConfig(seed=seed, resolution=resolution)
    camera = jacquard_camera(resolution)
    store = Path(tempfile.mkdtemp(prefix="jacquard-bench-stereo-"))  # the records' object store
    for ref in resolve_objects(spec, seed=seed):
        obj = prepare_scene_object(ref, config)
        raycaster = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces)
        for k in range(per_object):
            settle_seed, result = settle_scene(obj, k, config)
            if not result.settled:
                print(f"  skipped {scene_name(k, obj.name)}: did not settle ({result.reason})")
                continue
            seeds = {"global": seed, "settle": settle_seed}
            record = make_scene_record(obj, k, result.pose, camera, config, seeds, put_object(store, obj))
            yield _with_truth(record, obj, raycaster)


def dataset_scenes(root: Path, resolution: int | None) -> Iterator[Scene]:
    """Scenes of a generated dataset, from their ``scene.json`` (optionally at another resolution)."""
    for s in JacquardDataset(root):
        if not s.has("scene"):
            continue
        record = SceneRecord.from_dict(s.scene_info, str(s.path("scene")))
        if resolution and resolution != record.camera.width:
            record = dataclasses.replace(record, camera=record.camera.with_resolution(resolution))
        obj = record.rebuild_object(root, str(s.path("scene")))
        yield _with_truth(record, obj, MeshRaycaster(obj.mesh_vertices, obj.mesh_faces))


def _with_truth(record: SceneRecord, obj: PreparedObject, raycaster: MeshRaycaster) -> Scene:
    depth, mask = raycaster.render(record.camera, (record.pose.position, record.pose.quaternion))
    return record, obj, raycaster, depth, mask


def blender_ir() -> Callable | None:
    """Cycles' IR pair as a ``render_stereo_depth`` renderer, or None when Blender is unavailable."""
    try:
        from jacquard.render.blender import BlenderRenderer
    except ImportError as e:
        print(f"Blender IR path unavailable: {e}")
        return None
    renderer = BlenderRenderer()
    return lambda record, obj, config: renderer.render_ir_pair(record, obj, config)


def cycles_like(config: StereoConfig) -> StereoConfig:
    """The ray-cast rig with Cycles' IR material (one albedo for every surface)."""
    from jacquard.render.materials import IR_ALBEDO

    return config.model_copy(update={"plane_albedo": IR_ALBEDO, "object_albedo": IR_ALBEDO})


def median(rows: list[dict[str, float]], key: str) -> float:
    values = [r[key] for r in rows if np.isfinite(r[key])]
    return statistics.median(values) if values else float("nan")


def print_fidelity(real: list[dict], ours: dict[str, list[dict]]) -> None:
    names = list(ours)
    head = f"{'figure (median over scenes)':30s} {'real':>8s}" + "".join(
        f" {n:>9s} {'ratio':>6s}" for n in names)
    print(head)
    print("-" * len(head))
    for key in (*FIGURES, "edge_band_%"):
        line = f"{key:30s} {median(real, key):8.3f}"
        for n in names:
            value = median(ours[n], key)
            ratio = value / REAL[key] if key in REAL else float("nan")
            ok = "" if key not in REAL else (" ok" if 1 / TOLERANCE <= ratio <= TOLERANCE else " !!")
            line += f" {value:9.3f} {ratio:6.2f}" + ok if key in REAL else f" {value:9.3f} {'':6s}"
        print(line)
    print(f"scenes: real {len(real)}, " + ", ".join(f"{n} {len(r)}" for n, r in ours.items()))


def print_comparison(cycles: list[dict], raycast: list[dict], reseeded: list[dict]) -> None:
    """Paired differences (Cycles − ray cast) against the ray cast's own seed-to-seed spread."""
    print("\nCycles IR vs ray-cast IR (same scenes, same albedo), SGM error and invalid fraction")
    print(f"{'figure':20s} {'cycles':>8s} {'raycast':>8s} {'mean diff':>10s} {'±sd':>7s} "
          f"{'seed-to-seed sd':>16s}")
    for key in FIGURES:
        c = np.array([r[key] for r in cycles])
        a = np.array([r[key] for r in raycast])
        b = np.array([r[key] for r in reseeded])
        ok = np.isfinite(c) & np.isfinite(a) & np.isfinite(b)
        diff, noise = c[ok] - a[ok], a[ok] - b[ok]
        print(f"{key:20s} {np.median(c[ok]):8.3f} {np.median(a[ok]):8.3f} {diff.mean():10.3f} "
              f"{diff.std():7.3f} {noise.std():16.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="builtin:10", help="object spec, as for jacquard generate")
    ap.add_argument("--scenes-per-object", type=int, default=2)
    ap.add_argument("--resolution", type=int, default=1024)
    ap.add_argument("--from", dest="dataset", type=Path, help="a generated dataset to read scenes from")
    ap.add_argument("--samples", type=Path, default=SAMPLES, help="real Jacquard samples")
    ap.add_argument("--ir", choices=("raycast", "blender", "both"), default="raycast")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    real = real_figures(args.samples)
    config = StereoConfig()
    cycles = blender_ir() if args.ir in ("blender", "both") else None
    scenes = (dataset_scenes(args.dataset, args.resolution) if args.dataset
              else built_scenes(args.objects, args.scenes_per_object, args.resolution, args.seed))
    rows: dict[str, list[dict]] = {"raycast": [], "cycles": [], "rc_albedo": [], "rc_reseed": []}
    seconds: dict[str, list[float]] = {}
    t_start = time.perf_counter()
    for record, obj, raycaster, depth, mask in scenes:
        timings: dict[str, float] = {}
        stereo = render_stereo_depth(record, obj, config, raycaster=raycaster, timings=timings)
        rows["raycast"].append(figures(stereo, depth, mask))
        for key, value in timings.items():
            seconds.setdefault(f"raycast {key}", []).append(value)
        line = f"  {record.name:40s} object {100 * mask.mean():5.2f}% of image | raycast " + " ".join(
            f"{rows['raycast'][-1][k]:6.3f}" for k in FIGURES)
        if cycles is not None:
            timings = {}
            stereo = render_stereo_depth(record, obj, config, cycles, timings=timings)
            rows["cycles"].append(figures(stereo, depth, mask))
            seconds.setdefault("cycles ir", []).append(timings["ir"])
            like = cycles_like(config)
            for name, seed in (("rc_albedo", None), ("rc_reseed", 1 + derive_seed(args.seed, record.name))):
                stereo = render_stereo_depth(record, obj, like, raycaster=raycaster, seed=seed)
                rows[name].append(figures(stereo, depth, mask))
            line += " | cycles " + " ".join(f"{rows['cycles'][-1][k]:6.3f}" for k in FIGURES)
        print(line, flush=True)

    print(f"\nresolution {args.resolution}², {time.perf_counter() - t_start:.0f} s\n")
    ours = {"raycast": rows["raycast"]}
    if rows["cycles"]:
        ours["cycles"] = rows["cycles"]
    print_fidelity(real, ours)
    print("\nseconds per scene (median): " + ", ".join(
        f"{k} {statistics.median(v):.2f}" for k, v in seconds.items()))
    if rows["cycles"]:
        print_comparison(rows["cycles"], rows["rc_albedo"], rows["rc_reseed"])
    elif args.ir != "raycast":
        print("\nno Cycles comparison: the Blender IR path is unavailable")


if __name__ == "__main__":
    main()
