"""Benchmark: are objects framed as real Jacquard frames them? Without and with framing, beside real.

Run: ``python benchmarks/bench_framing.py [--objects builtin:20 | FOLDER] [--scenes-per-object 2]
[--resolution 1024] [--seed 0] [--hull-cache DIR]``

For every scene, as ``jacquard generate`` makes it (object prepared with its size draw, dropped,
settled): the mask is ray cast where the object came to rest and again after framing
(``jacquard.framing``), and the figures of ``jacquard stats`` (``stats.framing_figures``) are
printed for both beside the 48 real samples': scenes whose object touches the image border, the
centroid offset ``max(|dx|, |dy|)`` (p50, p95, max, % of the image), its mean ``dx`` and ``dy``, the
object's share of the image. Targets (issue 23): no scene on the border; p50 and p95 within 2 points
of real. No annotation runs, so this takes seconds per scene; ``bench_real_meshes.py`` gives the same
framing figures of a labelled dataset with its yield and labels.

The "before" row is the generator without framing (``framing.enabled = false``: no view fit in the
size draw, the object where it came to rest); the objects whose size the view fit redrew are
counted.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from jacquard.config.generate import GenerateConfig
from jacquard.config.sim import FramingConfig
from jacquard.masks import image_offset, touches_border
from jacquard.objects.mesh import ObjectError
from jacquard.objects.source import resolve_objects
from jacquard.pipeline.stages import frame_scene, prepare_scene_object, scene_at_rest, settle_scene
from jacquard.stats import framing_figures
from jacquard.yields import REAL_JACQUARD


def framing_row(mask: np.ndarray) -> dict:
    return {"framing": (*image_offset(mask), touches_border(mask), float(mask.mean()))}


def line(name: str, f: dict | None) -> str:
    if f is None:
        return f"  {name:<22} (no scenes)"
    lo, hi = f["object_share_pct_range"]
    return (f"  {name:<22} {f['scenes']:>6} {f['touching_border']:>9} {f['offset_pct_p50']:>8.2f} "
            f"{f['offset_pct_p95']:>6.2f} {f['offset_pct_max']:>6.2f} {f['dx_pct_mean']:>+7.2f} "
            f"{f['dy_pct_mean']:>+7.2f}   {f['object_share_pct_median']:.2f} ({lo:.2f}–{hi:.2f})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="builtin:20")
    p.add_argument("--scenes-per-object", type=int, default=2)
    p.add_argument("--resolution", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hull-cache", default=None, help="hull cache folder (default: the generator's)")
    args = p.parse_args()
    # A busy machine must not time decompositions out here: the limits change no output.
    limits = {"time_limit_s": 900, "coarse_time_limit_s": 900}
    objects = {"cache_dir": args.hull_cache, "decomposition": limits}
    config = GenerateConfig(seed=args.seed, resolution=args.resolution, render={"enabled": False},
                            objects=objects)
    unframed = config.model_copy(update={"framing": FramingConfig(enabled=False)})
    before, after, failed, redrawn, seconds = [], [], [], 0, []
    refs = resolve_objects(args.objects, seed=args.seed)
    for ref in refs:
        try:
            obj = prepare_scene_object(ref, config)
        except ObjectError as e:
            failed.append(f"{ref.name}: {e}")
            continue
        plain = prepare_scene_object(ref, unframed)  # as before framing: no view fit
        redrawn += plain.extra["size"]["longest_side_m"] != obj.extra["size"]["longest_side_m"]
        for k in range(args.scenes_per_object):
            as_before = settle_scene(plain, k, unframed)[1]
            if as_before.settled:
                before.append(framing_row(scene_at_rest(plain, as_before.pose, unframed).mask))
            settled = settle_scene(obj, k, config)[1]
            if not settled.settled:
                failed.append(f"{k}_{ref.name}: did not settle")
                continue
            t0 = time.process_time()
            try:
                framing = frame_scene(obj, k, settled.pose, config)
            except ObjectError as e:
                failed.append(f"{k}_{ref.name}: {e}")
                continue
            seconds.append(time.process_time() - t0)
            assert framing is not None
            after.append(framing_row(scene_at_rest(obj, framing.pose, config).mask))
    real = REAL_JACQUARD["framing"]
    print(f"{len(refs)} objects from {args.objects}, {args.scenes_per_object} scenes each at "
          f"{args.resolution}², seed {args.seed}; {redrawn} objects' sizes redrawn for the view")
    print(f"  {'':<22} {'scenes':>6} {'on border':>9} {'p50 %':>8} {'p95 %':>6} {'max %':>6} "
          f"{'dx %':>7} {'dy %':>7}   share of image %, median (range)")
    print(line("before (no framing)", framing_figures(before)))
    f = framing_figures(after)
    print(line("framed (default)", f))
    print(line("real Jacquard samples", real))
    if f is not None:
        print(f"  target: no scene on the border: {f['touching_border'] == 0}; p50 within 2 points: "
              f"{abs(f['offset_pct_p50'] - real['offset_pct_p50']) <= 2}; p95 within 2 points: "
              f"{abs(f['offset_pct_p95'] - real['offset_pct_p95']) <= 2}")
    if seconds:
        print(f"  framing CPU s per scene: median {np.median(seconds):.3f}, max {max(seconds):.3f}")
    for message in failed:
        print(f"  not framed: {message}")


if __name__ == "__main__":
    main()
