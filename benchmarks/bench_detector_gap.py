"""Benchmark: how far SGT sits from the rectangle metric for trained detectors, run by run and over seeds.

Run: ``python benchmarks/bench_detector_gap.py --run RUN [--run RUN ...] --part old=ROOT
[--part new=ROOT ...] [--cache DIR] [--target 10] [--threads 1]``

Each run (a ``jacquard train`` folder, e.g. one per training seed) is evaluated on every part (top-1
predictions, ``--metric both``: what ``jacquard evaluate`` prints), the parts being disjoint sets of
scenes such as the old 27 and the new 22 real meshes. A run's figures on all parts are pooled from
the parts' counts, so no scene is judged twice. Printed per run: rectangle and SGT accuracy and their
gap with its 95% interval (Newcombe's paired interval), per part, and split by whether the label the
prediction is judged against opens within the gripper's opening; then, over the runs, the mean and
standard deviation of each, how many runs are within ``--target`` points, and the mask baseline's
gap (one figure: the baseline does not depend on the run).

The runs share their evaluation scenes, so the spread between runs is the training's (the seed's),
and each run's interval is the scenes'; the mean over runs has the first shrunk by √runs, never the
second. Evaluations are cached as JSON in ``--cache`` (by run folder and part name): a rerun with
more runs or parts evaluates only what is new. Delete the cache after retraining a run.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from jacquard.learn.device import use_threads
from jacquard.learn.evaluate import pooled_gap, pooled_proportion
from jacquard.learn.train import evaluate_run, load_run
from jacquard.progress import gap_text

OPENINGS = ("within_gripper", "beyond_gripper")
# Of real Jacquard's grasp positions, the share whose written opening is wider than the gripper opens
# (10 cm): 28.6% of the 48 samples' (docs/openings.md). A set with more of them, whose prediction
# has a few millimetres to spare, is harder for SGT than for the rectangle metric.
REAL_BEYOND_SHARE = 0.286


def evaluate_part(run: Path, name: str, root: Path, cache: Path) -> dict:
    """``jacquard evaluate --metric both --json`` of one run on one part, from the cache when there."""
    path = cache / f"{run.name}-{name}.json"
    if path.is_file():
        return json.loads(path.read_text())
    evaluation, _ = evaluate_run(load_run(run), root, metric="both", device="cpu")
    figures = evaluation.to_dict()
    cache.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(figures) + "\n")
    tmp.replace(path)
    return figures


def _weighted(parts: list[dict], key: str, weight: str) -> float | None:
    """The ``weight``-weighted mean of ``key`` over the parts that have it."""
    have = [(p[key], p[weight]) for p in parts if p.get(key) is not None and p.get(weight)]
    total = sum(w for _, w in have)
    return sum(v * w for v, w in have) / total if total else None


def pool(parts: list[dict]) -> dict:
    """One evaluation's figures from those of disjoint parts (counts added, rates recomputed)."""
    gap = pooled_gap([p["rect_sgt_gap"] for p in parts])
    base = pooled_gap([p["baseline_rect_sgt_gap"] for p in parts])
    images = sum(p["images"] for p in parts)
    openings = {}
    for key in OPENINGS:
        bands = [p["by_label_opening"][key] for p in parts if p.get("by_label_opening")]
        openings[key] = {"images": sum(b["images"] for b in bands),
                         "rect_accuracy": _weighted(bands, "rect_accuracy", "images"),
                         "sgt_accuracy": _weighted(bands, "sgt_accuracy", "sgt_trials")}
    return {
        "images": images,
        "rect_accuracy": sum(p["rect_correct"] for p in parts) / images if images else None,
        "sgt_accuracy": (gap["both"] + gap["sgt_only"]) / gap["images"] if gap else None,
        "rect_sgt_gap": gap,
        "baseline_rect_accuracy": _weighted(parts, "baseline_rect_accuracy", "baseline_images"),
        "baseline_sgt_accuracy": (base["both"] + base["sgt_only"]) / base["images"] if base else None,
        "baseline_rect_sgt_gap": base,
        "rect_correct_sgt_failures": pooled_proportion([p["rect_correct_sgt_failures"] for p in parts]),
        "by_label_opening": openings,
    }


def band_gap(band: dict) -> float | None:
    """One opening band's rect − SGT, points (None when the band has no image)."""
    if band["rect_accuracy"] is None or band["sgt_accuracy"] is None:
        return None
    return 100 * (band["rect_accuracy"] - band["sgt_accuracy"])


def gap_at_share(figures: dict, beyond_share: float) -> float | None:
    """The gap, points, with the images split by the label's opening reweighted to ``beyond_share``
    beyond the gripper's opening (each band's own rect − SGT)."""
    within, beyond = (band_gap(figures["by_label_opening"][k]) for k in OPENINGS)
    if within is None or beyond is None:
        return None
    return (1 - beyond_share) * within + beyond_share * beyond


def pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f}"


def mean_sd(values: list[float]) -> str:
    if not values:
        return "-"
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):.2f} (s.d. {sd:.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, action="append", required=True, help="a jacquard train folder")
    parser.add_argument("--part", action="append", required=True,
                        help="NAME=ROOT: a dataset of scenes none of the runs trained on (parts disjoint)")
    parser.add_argument("--cache", type=Path, default=Path("detector-gap-cache"))
    parser.add_argument("--target", type=float, default=10.0, help="points: the issue's bound on the gap")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = parser.parse_args()
    use_threads(args.threads)
    parts = dict(p.split("=", 1) for p in args.part)

    rows = []
    for run in args.run:
        per_part = {name: evaluate_part(run, name, Path(root), args.cache) for name, root in parts.items()}
        rows.append((run.name, pool(list(per_part.values())), per_part))

    names = list(parts)
    print("| run | images | rect | SGT | gap, points (95% interval) | "
          + " | ".join(f"{n}: rect / SGT (gap)" for n in names)
          + " | label within the gripper's opening: rect / SGT (images) | beyond it"
          + " | rect-correct that SGT fails |")
    print("|---" * (8 + len(names)) + "|")
    for name, figures, per_part in rows:
        cells = [f"{pct(p['rect_accuracy'])} / {pct(p['sgt_accuracy'])} "
                 f"({p['rect_sgt_gap']['gap_points']:.1f})" for p in per_part.values()]
        bands = [f"{pct(b['rect_accuracy'])} / {pct(b['sgt_accuracy'])} ({b['images']})"
                 for b in (figures["by_label_opening"][k] for k in OPENINGS)]
        fails = figures["rect_correct_sgt_failures"]
        why = ", ".join(f"{k} {v}" for k, v in sorted(fails["reasons"].items(), key=lambda kv: -kv[1]))
        first = [name, str(figures["images"]), pct(figures["rect_accuracy"]), pct(figures["sgt_accuracy"]),
                 gap_text(figures["rect_sgt_gap"])]
        print("| " + " | ".join([*first, *cells, *bands, f"{fails['count']} / {fails['of']}: {why}"]) + " |")

    gaps = [f["rect_sgt_gap"]["gap_points"] for _, f, _ in rows]
    print(f"\nover {len(rows)} runs: rect {mean_sd([100 * f['rect_accuracy'] for _, f, _ in rows])}, "
          f"SGT {mean_sd([100 * f['sgt_accuracy'] for _, f, _ in rows])}, gap {mean_sd(gaps)} points; "
          f"{sum(g < args.target for g in gaps)} of {len(gaps)} runs below {args.target:g}")
    if len(gaps) > 1:
        error = statistics.stdev(gaps) / len(gaps) ** 0.5
        print(f"  standard error of the mean gap over runs: {error:.2f} points")
    for part in names:
        part_gaps = [pp[part]["rect_sgt_gap"]["gap_points"] for _, _, pp in rows]
        print(f"  {part}: gap {mean_sd(part_gaps)}")
    for key in OPENINGS:
        diffs = [g for _, f, _ in rows if (g := band_gap(f["by_label_opening"][key])) is not None]
        print(f"  label {key.replace('_', ' the ')}'s opening: rect - SGT {mean_sd(diffs)}")
    reweighted = [g for _, f, _ in rows if (g := gap_at_share(f, REAL_BEYOND_SHARE)) is not None]
    if reweighted:
        share = statistics.fmean(f["by_label_opening"]["beyond_gripper"]["images"] / f["images"]
                                 for _, f, _ in rows)
        print(f"  with the bands reweighted to real Jacquard's {100 * REAL_BEYOND_SHARE:.1f}% of positions "
              f"beyond the gripper's opening (here {100 * share:.1f}% of images): gap per run "
              + ", ".join(f"{g:.1f}" for g in reweighted) + f"; mean {mean_sd(reweighted)}")
    first = rows[0][1]
    print(f"mask baseline: rect {pct(first['baseline_rect_accuracy'])}, "
          f"SGT {pct(first['baseline_sgt_accuracy'])}, gap {gap_text(first['baseline_rect_sgt_gap'])}; "
          + ", ".join(f"{n} {pp['baseline_rect_sgt_gap']['gap_points']:.1f}" for n, pp in rows[0][2].items()))


if __name__ == "__main__":
    main()
