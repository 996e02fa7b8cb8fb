"""Benchmark: seconds per scene of each Blender pass (RGB + depth + mask; IR pair) at 1024² and 512².

Run: ``python benchmarks/bench_render.py [--objects builtin:10] [--resolutions 1024 512] [--samples 2]
[--ir-samples 4] [--no-cycles-ir] [--quality] [--save rgb.png] [--save-ir ir_left.png]``

Scenes are built-in objects settled on the table (no annotation: it does not change the render) with
the default Jacquard camera. One long-lived renderer renders them all, as a generation worker does;
the first render of each resolution is a warm-up and is not counted. Wall seconds are per scene;
CPU seconds are this process's (all render threads), which stay meaningful when other jobs share the
machine (the load average is printed); docs/speed.md keeps the figures. A bare reference render (grey plane
and sun, no denoising) is timed last, as a yardstick of how fast the machine is at the moment.

``--quality`` also renders each scene at the first resolution with 32 samples
(``--reference-samples``) and OIDN HIGH and prints the default's error against it (RMS and 99th
percentile, in 8-bit levels), so "looks clean" has a number beside the picture.

``--sweep [SETTING ...]`` instead compares RGB settings on the same scenes at the first resolution:
each ``SAMPLES:QUALITY:PREFILTER:BOUNCES`` (e.g. ``8:FAST:FAST:4``; OIDN quality and prefilter, light
path bounces) gets its CPU and wall seconds per scene and its error against the reference (RMS, 99th
percentile and the share of pixels off by more than 8 levels), beside the default's; ``--panel PNG``
writes one scene's crops side by side (reference, each setting) for the eye.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from jacquard.camera import jacquard_camera
from jacquard.config.generate import GenerateConfig
from jacquard.config.render import RenderConfig, StereoConfig
from jacquard.objects.source import resolve_objects
from jacquard.objects.types import PreparedObject
from jacquard.pipeline.stages import make_scene_record, prepare_scene_object, settle_scene
from jacquard.raycast import MeshRaycaster
from jacquard.render.blender import BlenderRenderer
from jacquard.render.rig import dot_pattern
from jacquard.render.stereo import render_stereo_depth
from jacquard.scene import SceneRecord
from jacquard.store import put_object


def make_records(spec: str, seed: int = 0) -> list[tuple[SceneRecord, PreparedObject]]:
    """One settled scene (k = 0) per object of ``spec``, as ``jacquard generate`` would record it."""
    config = GenerateConfig(seed=seed)
    store = Path(tempfile.mkdtemp(prefix="jacquard-bench-render-"))  # the records' object store
    out = []
    for ref in resolve_objects(spec, seed=seed):
        obj = prepare_scene_object(ref, config)
        result = settle_scene(obj, 0, config)[1]
        if not result.settled:
            continue
        out.append((make_scene_record(obj, 0, result.pose, jacquard_camera(), config, {"global": seed},
                                 put_object(store, obj)), obj))
    return out


def timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[float, float, Any]:
    """(wall seconds, this process's CPU seconds, result) of ``fn(*args, **kwargs)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    value = fn(*args, **kwargs)
    return time.perf_counter() - wall, time.process_time() - cpu, value


def reference_seconds(res: int, samples: int) -> tuple[float, float]:
    """Wall and CPU seconds of a bare Cycles render (grey plane, sun, no denoising) in this Blender.

    A yardstick for the machine's state: compare it, not only the wall time, across runs.
    """
    from jacquard.render.blender import import_bpy

    bpy = import_bpy()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples, scene.cycles.use_adaptive_sampling = samples, False
    scene.cycles.use_denoising, scene.cycles.max_bounces = False, 4
    scene.render.resolution_x = scene.render.resolution_y = res
    plane = bpy.data.meshes.new("plane")
    plane.from_pydata([(-5, -5, 0), (5, -5, 0), (5, 5, 0), (-5, 5, 0)], [], [(0, 1, 2, 3)])
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    camera.location = (0.0, 0.0, 1.5)
    for obj in (bpy.data.objects.new("plane", plane), camera,
                bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))):
        scene.collection.objects.link(obj)
    scene.camera = camera
    bpy.ops.render.render()  # warm-up; nothing is written (nor "Saved:" printed)
    wall, cpu, _ = timed(bpy.ops.render.render)
    return wall, cpu


def rgb_error(image: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """RMS and 99th-percentile absolute difference of two 8-bit images, in levels."""
    diff = np.abs(image.astype(np.float64) - reference.astype(np.float64))
    return float(np.sqrt(np.mean(diff**2))), float(np.percentile(diff, 99))


SWEEP = ("1:FAST:FAST:4", "2:FAST:FAST:4", "4:FAST:FAST:4", "8:FAST:FAST:4", "16:FAST:FAST:4",
         "2:HIGH:ACCURATE:4", "2:FAST:NONE:4", "2:FAST:FAST:2", "2:FAST:FAST:8")


def parse_setting(text: str) -> RenderConfig:
    samples, quality, prefilter, bounces = text.split(":")
    return RenderConfig(samples=int(samples), denoise_quality=quality, denoise_prefilter=prefilter,
                        max_bounces=int(bounces))


def setting_label(c: RenderConfig) -> str:
    return f"{c.samples} spp, OIDN {c.denoise_quality}/{c.denoise_prefilter}, {c.max_bounces} bounces"


def crop_around(image: np.ndarray, mask: np.ndarray, size: int) -> np.ndarray:
    """A ``size``-px square of ``image`` centred on the mask's centroid (clipped to the image)."""
    if mask.any():
        ys, xs = np.nonzero(mask)
        cy, cx = int(ys.mean()), int(xs.mean())
    else:
        cy, cx = image.shape[0] // 2, image.shape[1] // 2
    y0 = int(np.clip(cy - size // 2, 0, image.shape[0] - size))
    x0 = int(np.clip(cx - size // 2, 0, image.shape[1] - size))
    return image[y0:y0 + size, x0:x0 + size]


def sweep(scenes: list, settings: list[RenderConfig], res: int, reference_samples: int, threads: int,
          panel: str | None, panel_index: int) -> None:
    """Speed and error of each RGB setting on the same scenes (see the module docstring)."""
    ref_config = RenderConfig(samples=reference_samples, denoise_quality="HIGH", denoise_prefilter="ACCURATE",
                              max_bounces=8, threads=threads)
    references, masks = [], []
    with BlenderRenderer(ref_config) as renderer:
        for record, obj in scenes:
            result = renderer.render(record, obj, res)
            references.append(result.rgb)
            masks.append(result.mask)
    default = RenderConfig()
    rows, crops = [], []
    for config in settings:
        with BlenderRenderer(config.model_copy(update={"threads": threads})) as renderer:
            renderer.render(*scenes[0], res)  # warm-up
            times, errors = [], []
            for i, (record, obj) in enumerate(scenes):
                wall, cpu, result = timed(renderer.render, record, obj, res)
                times.append((wall, cpu))
                diff = np.abs(result.rgb.astype(np.float64) - references[i].astype(np.float64))
                errors.append((float(np.sqrt(np.mean(diff**2))), float(np.percentile(diff, 99)),
                               float(np.mean(diff.max(axis=-1) > 8))))
                if i == panel_index:
                    crops.append((setting_label(config), crop_around(result.rgb, masks[i], res // 3)))
        rows.append((config, np.mean([t[1] for t in times]), np.mean([t[0] for t in times]),
                     *np.mean(errors, axis=0)))
    print(f"\nRGB settings at {res}², {len(scenes)} scenes; error against {reference_samples} spp + OIDN "
          f"HIGH/ACCURATE, 8 bounces (8-bit levels)")
    print(f"  {'setting':44s} {'CPU s':>7s} {'wall s':>7s} {'RMS':>6s} {'p99':>6s} {'> 8 levels':>10s}")
    base = next((r for r in rows if r[0].model_dump() == default.model_dump()), None)
    for config, cpu, wall, rms, p99, off in rows:
        mark = "  (default)" if config.model_dump() == default.model_dump() else ""
        ratio = f"  ×{cpu / base[1]:.2f} CPU" if base is not None else ""
        print(f"  {setting_label(config):44s} {cpu:7.2f} {wall:7.2f} {rms:6.2f} {p99:6.1f} {off:10.2%}"
              f"{ratio}{mark}")
    if panel:
        size = res // 3
        reference = crop_around(references[panel_index], masks[panel_index], size)
        tiles = [("reference", reference), *crops]
        sheet = np.full((size + 30, len(tiles) * (size + 4), 3), 255, np.uint8)
        from PIL import ImageDraw

        image = Image.fromarray(sheet)
        draw = ImageDraw.Draw(image)
        for k, (label, tile) in enumerate(tiles):
            image.paste(Image.fromarray(tile), (k * (size + 4), 30))
            draw.text((k * (size + 4) + 3, 3), label.replace(", OIDN", "\nOIDN"), fill=(0, 0, 0))
        image.save(panel)
        print(f"panel of {scenes[panel_index][0].name}: {panel}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default="builtin:10")
    ap.add_argument("--resolutions", type=int, nargs="+", default=[1024, 512])
    ap.add_argument("--samples", type=int, default=RenderConfig().samples, help="RGB samples (denoised)")
    ap.add_argument("--no-cycles-ir", action="store_true", help="skip the (optional) Cycles IR pass")
    ap.add_argument("--quality", action="store_true",
                    help="compare each RGB with a many-sample, OIDN HIGH reference (slow)")
    ap.add_argument("--reference-samples", type=int, default=32, help="samples of the --quality reference")
    ap.add_argument("--ir-samples", type=int, default=StereoConfig().samples)
    ap.add_argument("--threads", type=int, default=0, help="render threads (0: all cores)")
    ap.add_argument("--save", help="write one scene's RGB at the first resolution here (PNG)")
    ap.add_argument("--save-ir", help="write that scene's left IR image here (PNG)")
    ap.add_argument("--save-index", type=int, default=0, help="which scene --save and --save-ir show")
    ap.add_argument("--sweep", nargs="*", metavar="SETTING", help="compare RGB settings instead "
                    f"(SAMPLES:QUALITY:PREFILTER:BOUNCES; none given: {' '.join(SWEEP)})")
    ap.add_argument("--panel", help="--sweep: write one scene's crops side by side here (PNG)")
    args = ap.parse_args()

    scenes = make_records(args.objects)
    if args.sweep is not None:
        settings = [parse_setting(s) for s in (args.sweep or SWEEP)]
        sweep(scenes, settings, args.resolutions[0], args.reference_samples, args.threads, args.panel,
              args.save_index)
        return
    stereo = StereoConfig(samples=args.ir_samples)
    pattern = dot_pattern(stereo, 0)
    wall, _, renderer = timed(BlenderRenderer, RenderConfig(threads=args.threads))
    print(f"device: {renderer.device}; {os.cpu_count()} cores; start-up {wall:.2f} s; "
          f"{len(scenes)} scenes ({', '.join(r.name for r, _ in scenes)}); "
          f"load average {os.getloadavg()[0]:.2f}")
    kept_rgb: list[np.ndarray] = []  # the first resolution's RGBs, for --quality
    rows = []
    for res in args.resolutions:
        record, obj = scenes[0]
        renderer.render(record, obj, resolution=res, samples=args.samples)  # warm-up
        if not args.no_cycles_ir:
            renderer.render_ir_pair(record, obj, stereo, pattern, resolution=res)
        times: dict[str, list[tuple[float, float]]] = {"rgb": [], "ir": [], "geo": [], "stereo": []}
        for i, (record, obj) in enumerate(scenes):
            cam = record.camera.with_resolution(res)
            res_record = replace(record, camera=cam)
            caster = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces)
            pose = (record.pose.position, record.pose.quaternion)
            times["geo"].append(timed(caster.render, cam, pose)[:2])
            times["stereo"].append(timed(render_stereo_depth, res_record, obj, stereo, "raycast",
                                         raycaster=caster)[:2])
            w, c, result = timed(renderer.render, record, obj, res, args.samples)
            times["rgb"].append((w, c))
            if i == args.save_index and args.save and res == args.resolutions[0]:
                Image.fromarray(result.rgb).save(args.save)
            if args.quality and res == args.resolutions[0]:
                kept_rgb.append(result.rgb)
            if args.no_cycles_ir:
                continue
            w, c, pair = timed(renderer.render_ir_pair, record, obj, stereo, pattern, res)
            times["ir"].append((w, c))
            if i == args.save_index and args.save_ir and res == args.resolutions[0]:
                Image.fromarray((np.asarray(pair[0]) * 255).round().astype(np.uint8)).save(args.save_ir)
        quality = renderer.config.denoise_quality
        rows.append((res, "RGB + depth + mask", f"{args.samples} + OIDN {quality}", times["rgb"]))
        if times["ir"]:
            rows.append((res, "IR pair (2 views)", f"{args.ir_samples}, no denoise", times["ir"]))
        rows.append((res, "depth + mask (ray)", "-", times["geo"]))
        rows.append((res, "stereo (ray IR+SGM)", "-", times["stereo"]))
    print(f"\n{'res':>5s}  {'pass':20s} {'samples':16s} {'wall s/scene':>12s} {'CPU s/scene':>12s}")
    for res, name, samples, t in rows:
        w = np.mean([x[0] for x in t])
        c = np.mean([x[1] for x in t])
        print(f"{res:5d}  {name:20s} {samples:16s} {w:12.2f} {c:12.2f}")
    for res in args.resolutions:
        mean = {name: np.mean([x[0] for x in t]) for r, name, _, t in rows if r == res}
        default = mean["RGB + depth + mask"] + mean["depth + mask (ray)"] + mean["stereo (ray IR+SGM)"]
        print(f"{res:5d}  {'full scene, ray IR':20s} {'(the default)':16s} {default:12.2f}")
        if "IR pair (2 views)" in mean:
            cycles_ir = mean["RGB + depth + mask"] + mean["IR pair (2 views)"] + mean["stereo (ray IR+SGM)"]
            print(f"{res:5d}  {'full scene, Cycles IR':20s} {'(SGM ~ as ray)':16s} {cycles_ir:12.2f}")
    per_scene = {}
    for res, name, _, t in rows:
        if name == "RGB + depth + mask":
            per_scene[res] = [x[0] for x in t]
    for res, walls in per_scene.items():
        print(f"{res:5d}  RGB pass per scene (s): " + ", ".join(
            f"{r.name.split('-', 2)[-1]} {w:.1f}" for (r, _), w in zip(scenes, walls, strict=True)))
    errors = []
    if kept_rgb:  # one Blender per process: the reference settings come after the timings
        config = RenderConfig(samples=args.reference_samples, denoise_quality="HIGH")
        with BlenderRenderer(config) as reference:
            for (record, obj), rgb in zip(scenes, kept_rgb, strict=True):
                truth = reference.render(record, obj, args.resolutions[0]).rgb
                errors.append((record.name, *rgb_error(rgb, truth)))
    if errors:
        print(f"\nRGB error against {args.reference_samples} spp + OIDN HIGH at "
              f"{args.resolutions[0]}² (8-bit levels):")
        for name, rms, p99 in errors:
            print(f"  {name:32s} RMS {rms:5.2f}  p99 {p99:5.1f}")
        print(f"  {'mean':32s} RMS {np.mean([e[1] for e in errors]):5.2f}  "
              f"p99 {np.mean([e[2] for e in errors]):5.1f}")
    renderer.close()
    for res in args.resolutions:
        wall, cpu = reference_seconds(res, args.samples)
        label = f"{args.samples}, no denoise"
        print(f"{res:5d}  {'bare reference':20s} {label:16s} {wall:12.2f} {cpu:12.2f}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
