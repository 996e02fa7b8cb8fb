"""What a user sees during and after long work: progress bars and summary tables (rich)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from jacquard.pipeline.failures import BUG, CRASHED, MAX_CRASHES, TIMEOUT, RunStopped
from jacquard.pipeline.outcome import GenerateSummary, SceneOutcome
from jacquard.yields import comparison_rows, label_count_rows, yield_figures


@contextmanager
def generation_progress(console: Console) -> Iterator[tuple[Callable[[int, int], None],
                                                             Callable[[SceneOutcome], None]]]:
    """A bar of scenes done / to do with grasps and failures so far.

    Yields ``on_plan(total, todo)`` (called once the finished scenes are known) and the per-scene
    callback.
    """
    counts: Counter = Counter()
    with Progress(TextColumn("[bold]scenes"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TextColumn("eta"),
                  TimeRemainingColumn(), console=console) as bar:
        task = bar.add_task("generate", total=None, info="")

        def on_plan(total: int, todo: int) -> None:
            skipped = total - todo
            counts["skipped"] = skipped
            bar.update(task, total=todo, info=f"({skipped} done before)" if skipped else "")

        def on_scene(o: SceneOutcome) -> None:
            counts[o.status] += 1
            counts["grasps"] += o.grasps
            info = f"{counts['grasps']} grasps, {counts['failed'] + counts['no_grasps']} failed"
            for status in (CRASHED, BUG):
                if counts[status]:
                    info += f", {counts[status]} {status}"
            bar.update(task, advance=1, info=info)

        yield on_plan, on_scene


def print_comparison(console: Console, title: str, rows: list[tuple[str, str, str]]) -> None:
    """A (figure, this dataset, real Jacquard) table."""
    t = Table(title=title)
    for name in ("figure", "this dataset", "real Jacquard"):
        t.add_column(name, justify="right" if name != "figure" else "left")
    for row in rows:
        t.add_row(*row)
    console.print(t)


def print_yield(console: Console, figures: dict) -> None:
    """Yield and label counts beside real Jacquard's; the objects that got no grasp at their size."""
    print_comparison(console, "yield", comparison_rows(figures))
    if figures["ungraspable_at_size"]:
        names = figures["ungraspable_at_size"]
        console.print(f"ungraspable at their size ({len(names)}): {', '.join(names[:20])}"
                      + (" …" if len(names) > 20 else ""), highlight=False)


def print_generation_summary(console: Console, summary: GenerateSummary, out: Path) -> None:
    """Counts, throughput, mean seconds per stage, and each failure with its reason."""
    scenes, ran = summary.scenes, summary.ran
    t = Table(title=f"generated into {out}")
    for name in ("scenes ok", "failed", "crashed", "done before", "grasps", "positions", "scenes / min",
                 "cpu s / scene"):
        t.add_column(name, justify="right")
    wall = summary.wall_seconds
    cpu = sum(s.cpu_seconds for s in ran)  # the worker process's CPU time, all its threads
    crashed = sum(s.status == CRASHED for s in scenes)
    t.add_row(str(summary.ok), str(len(summary.failed) - crashed), str(crashed), str(len(scenes) - len(ran)),
              str(sum(s.grasps for s in scenes)), str(sum(s.positions for s in scenes)),
              f"{60 * len(ran) / wall:.1f}" if wall > 0 and ran else "-",
              f"{cpu / len(ran):.2f}" if ran else "-")
    console.print(t)
    print_yield(console, yield_figures(asdict(s) for s in scenes))
    stages = sorted({k for s in ran for k in s.seconds})
    if stages:
        st = Table(title="seconds per scene by stage (mean over the scenes run)")
        for k in stages:
            st.add_column(k, justify="right")
        st.add_row(*(f"{sum(s.seconds.get(k, 0) for s in ran) / len(ran):.2f}" for k in stages))
        console.print(st)
    if summary.failed:
        reasons = Counter((s.error or s.status).split(": ")[-1][:80] for s in summary.failed)
        ft = Table(title=f"{len(summary.failed)} failed scenes")
        ft.add_column("scene")
        ft.add_column("status")
        ft.add_column("reason", overflow="fold")
        for s in summary.failed[:50]:
            ft.add_row(f"{s.k}_{s.object}", s.status, s.error or "")
        console.print(ft)
        if len(summary.failed) > 50:
            console.print(f"... and {len(summary.failed) - 50} more; by reason: {dict(reasons)}")
    crashed = [s for s in summary.failed if s.status == CRASHED]
    if crashed:
        retried = sum(s.crashes < MAX_CRASHES for s in crashed)
        console.print(f"{len(crashed)} scene(s) crashed their worker: {retried} will be retried by the "
                      f"next run, {len(crashed) - retried} crashed {MAX_CRASHES} times and are skipped from "
                      "now on (--retry-failed redoes them)", highlight=False)
    timeouts = sum(s.status == TIMEOUT for s in summary.scenes)
    if timeouts:
        console.print(f"{timeouts} scenes timed out in decomposition (the machine's clock, not the object): "
                      "run the same command again to retry them, or raise "
                      "objects.decomposition.time_limit_s (not a dataset setting).")


def print_run_stopped(console: Console, stop: RunStopped) -> None:
    """A bug stopped the run: its traceback, then one line saying what happened and what to do."""
    console.print(stop.traceback.rstrip(), highlight=False, markup=False, soft_wrap=True)
    console.print(f"[bold red]bug:[/] scene {stop.scene} raised {escape(stop.error)}", highlight=False,
                  soft_wrap=True)
    console.print("The run stopped: this is a bug in jacquard, not a problem with the object. Finished "
                  "scenes are kept; after the fix, the same command resumes.", highlight=False,
                  soft_wrap=True)


def training_progress(console: Console) -> Progress:
    """The bar of a training run: iterations done, the last loss (a ``loss`` field), time left."""
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("loss {task.fields[loss]}"), TimeElapsedColumn(), TextColumn("eta"),
                    TimeRemainingColumn(), console=console)


def percent(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2%}"


def print_training_summary(console: Console, out: Path, result) -> None:
    """One row: iterations, last loss, held-out rectangle accuracy beside the mask baseline."""
    t = Table(title=f"trained {out}")
    for name in ("iterations", "last loss", "held-out rect accuracy", "mask baseline"):
        t.add_column(name, justify="right")
    loss = "n/a" if math.isnan(result.last_loss) else f"{result.last_loss:.4g}"  # no iteration run
    t.add_row(str(result.iterations), loss, percent(result.heldout_rect_accuracy),
              percent(result.baseline_rect_accuracy))
    console.print(t)


def print_evaluation(console: Console, err_console: Console, title: str, figures: dict) -> None:
    """Accuracy of the predictions beside the mask baseline's, by each metric computed."""
    t = Table(title=title)
    paired_column = "only predictions / only baseline right"
    for name in ("metric", "predictions", "mask baseline", "images", paired_column):
        t.add_column(name, justify="left" if name == "metric" else "right")
    t.add_row("rectangle (IoU > 25%, angle < 30°)", percent(figures["rect_accuracy"]),
              percent(figures["baseline_rect_accuracy"]), str(figures["images"]),
              _paired(figures.get("rect_paired")))
    if figures["sgt_accuracy"] is not None or figures["sgt_trials"] is not None:
        t.add_row("SGT (simulated grasp trials)", percent(figures["sgt_accuracy"]),
                  percent(figures["baseline_sgt_accuracy"]), str(figures["sgt_trials"]),
                  _paired(figures.get("sgt_paired")))
    ours, base = figures.get("rect_sgt_gap"), figures.get("baseline_rect_sgt_gap")
    if ours is not None or base is not None:
        t.add_row("rect − SGT, points (95% interval)", gap_text(ours), gap_text(base),
                  str((ours or base)["images"]), "")
    for label, ours, base in _disagreement_rows(figures):
        t.add_row(label, ours, base, "", "")
    for label, cells, images in _opening_rows(figures.get("by_label_opening")):
        t.add_row(label, cells, "", images, "")
    console.print(t)
    if figures["sgt_unjudged"]:
        err_console.print(f"[bold yellow]warning:[/] {figures['sgt_unjudged']} scenes could not be judged "
                          "by SGT; they are left out of its accuracy", highlight=False, soft_wrap=True)
    if figures["unknown_scenes"]:
        names = figures["unknown_scenes"]
        err_console.print(f"[bold yellow]warning:[/] {len(names)} predicted scenes are not in the dataset "
                          f"(left out): {', '.join(names[:5])}", highlight=False, soft_wrap=True)


def _paired(p: dict | None) -> str:
    """``only predictions / only baseline (sign test p)``, e.g. ``12 / 3 (p 0.035)``."""
    return "n/a" if p is None else f"{p['only_predictions']} / {p['only_baseline']} (p {p['p_value']:.2g})"


def gap_text(g: dict | None) -> str:
    """``gap (low to high)`` in accuracy points, e.g. ``12.8 (5.1 to 20.0)``."""
    if g is None:
        return "n/a"
    low, high = g["ci95_points"]
    return f"{g['gap_points']:.1f} ({low:.1f} to {high:.1f})"


DISAGREEMENT_LABELS = {"rect_correct_sgt_failures": "rect-correct, SGT fails",
                       "sgt_successes_rect_wrong": "SGT succeeds, rect-wrong"}


def _disagreement_rows(figures: dict) -> list[tuple[str, str, str]]:
    """(label, predictions, baseline) per disagreement of the two metrics, then one per SGT reason
    (``  rejected_collision``: count and share of the rect-correct ones); none where not computed."""
    rows = []
    for key, label in DISAGREEMENT_LABELS.items():
        ours, base = figures.get(key), figures.get(f"baseline_{key}")
        if ours is None and base is None:
            continue
        rows.append((label, _proportion(ours), _proportion(base)))
        counts = Counter((ours or {}).get("reasons", {})) + Counter((base or {}).get("reasons", {}))
        for reason, _ in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])):
            rows.append((f"  {reason}", _proportion(ours, reason), _proportion(base, reason)))
    return rows


OPENING_LABELS = {"within_gripper": "rect / SGT, label opening within the gripper's",
                  "beyond_gripper": "rect / SGT, label opening beyond the gripper's"}


def _opening_rows(by_opening: dict | None) -> list[tuple[str, str, str]]:
    """(label, ``rect / SGT`` of the predictions, images) per band of the judged label's opening."""
    if not by_opening:
        return []
    return [(label, f"{percent(b['rect_accuracy'])} / {percent(b['sgt_accuracy'])}", str(b["images"]))
            for key, label in OPENING_LABELS.items() if (b := by_opening[key])["images"]]


def _proportion(p: dict | None, reason: str | None = None) -> str:
    """``count / of (share)``, e.g. ``3 / 12 (25.00%)``; with ``reason``, that reason's count and share."""
    if p is None:
        return "n/a"
    if reason is None:
        return f"{p['count']} / {p['of']} ({percent(p['share'])})"
    n = p["reasons"].get(reason, 0)
    return f"{n} ({percent(n / p['of'] if p['of'] else None)})"


def print_crossval(console: Console, title: str, result) -> None:
    """A row per fold and the mean ± std of every accuracy, as the paper's Table II."""
    t = Table(title=title)
    t.add_column("fold")
    for name in ("rect", "baseline rect", "SGT", "baseline SGT", "images"):
        t.add_column(name, justify="right")
    keys = ("rect_accuracy", "baseline_rect_accuracy", "sgt_accuracy", "baseline_sgt_accuracy")
    for f in result.folds:
        t.add_row(str(f["fold"]), *(percent(f[k]) for k in keys), str(f["images"]))

    def mean_std(key: str) -> str:
        s = result.summary[key]
        return "n/a" if s["mean"] is None else f"{s['mean']:.2%} ± {s['std']:.2%}"

    t.add_row("mean ± std", *(mean_std(k) for k in keys), "")
    console.print(t)
    for metric, key in (("rectangle", "rect_paired"), ("SGT", "sgt_paired")):
        if result.summary.get(key):
            console.print(f"{metric}, all folds' images: only predictions / only baseline right "
                          f"{_paired(result.summary[key])}", highlight=False)
    ours, base = result.summary.get("rect_sgt_gap"), result.summary.get("baseline_rect_sgt_gap")
    if ours is not None or base is not None:
        console.print(f"rect − SGT, all folds' images, points (95% interval): predictions {gap_text(ours)}, "
                      f"mask baseline {gap_text(base)}", highlight=False)
    for label, ours, base in _disagreement_rows(result.summary):
        what = f"{label}:" if label.startswith(" ") else f"{label}, all folds' images:"
        console.print(f"{what} predictions {ours}, mask baseline {base}", highlight=False)


def print_dataset_stats(console: Console, s: dict) -> None:
    """``jacquard stats``'s tables: counts, histograms, sizes, grasp spread and yield, each figure the
    real samples also have shown beside theirs."""
    ref = s["reference"]
    summary = Table(title=f"Jacquard dataset {s['root']}", show_header=False)
    for key in ("objects", "scenes", "grasps", "positions", "positions_per_scene_median",
                "near_pairs_per_position", "variants_per_position_mean", "perfect_depth_range_m",
                "stereo_depth_range_m", "stereo_invalid_fraction_mean", "stereo_invalid_fraction_median"):
        v = s[key]
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, list):
            v = " – ".join(f"{x:.4f}" for x in v)
        real = ref.get(key)
        if v is not None and isinstance(real, int | float):
            v = f"{v} (real Jacquard {real:g})"
        summary.add_row(key.replace("_", " "), "n/a" if v is None else str(v))
    console.print(summary)
    for key, title, unit in (("jaw_size_histogram_cm", "jaw sizes", "grasps"),
                             ("opening_histogram_px", "openings (px)", "positions"),
                             ("opening_histogram_cm", "openings (cm, at the centre's depth)", "positions")):
        t = Table(title=title)
        t.add_column("bin")
        t.add_column(unit, justify="right")
        for k, v in s[key].items():
            t.add_row(k, str(v))
        console.print(t)
    print_size_and_yield(console, s)
    if s["manifest"]:
        m = s["manifest"]
        t = Table(title="generation (manifest.jsonl)")
        t.add_column("scenes by status")
        t.add_column("mean seconds per scene by stage")
        t.add_row(", ".join(f"{k}: {v}" for k, v in m["scenes_by_status"].items()),
                  ", ".join(f"{k}: {v:.2f}" for k, v in m["seconds_per_scene_mean"].items()))
        console.print(t)
        for err in m["errors"]:
            console.print(f"  failed: {err}", highlight=False)


def print_framing(console: Console, ours: dict, real: dict) -> None:
    """Where the objects sit in the image, beside the real samples (``jacquard.stats.framing_figures``)."""
    t = Table(title="framing: the mask centroid's offset from the image centre (max of |dx|, |dy|, % of "
                    "the image), the object's share of the image (%)")
    for col in ("", "scenes", "on border", "offset p50", "p95", "max", "dx mean", "dy mean",
                "share median (range)"):
        t.add_column(col)
    for who, f in (("this dataset", ours), ("real samples", real)):
        lo, hi = f["object_share_pct_range"]
        t.add_row(who, str(f["scenes"]), str(f["touching_border"]), f"{f['offset_pct_p50']:.2f}",
                  f"{f['offset_pct_p95']:.2f}", f"{f['offset_pct_max']:.2f}", f"{f['dx_pct_mean']:+.2f}",
                  f"{f['dy_pct_mean']:+.2f}", f"{f['object_share_pct_median']:.2f} ({lo:.2f}–{hi:.2f})")
    console.print(t)


def print_size_and_yield(console: Console, s: dict) -> None:
    """Object sizes and, for our datasets, the yield, each beside real Jacquard's."""
    sizes, ref = s["object_size_cm"], s["reference"]
    if sizes:
        t = Table(title="object size (cm at the object's depth; median over each object's scenes)")
        t.add_column("side")
        t.add_column("this dataset: min, deciles, max", overflow="fold")
        t.add_column("real Jacquard samples (sorted)", overflow="fold")
        for side in ("long", "short"):
            ours = " ".join(f"{v:.1f}" for v in sizes[f"{side}_side_deciles"].values())
            t.add_row(side, ours, " ".join(f"{v:g}" for v in ref[f"object_{side}_side_cm"]))
        console.print(t)
    spread_now, spread_real = s["grasp_spread"], ref["grasp_spread"]
    if spread_now:
        t = Table(title="grasp centres along the object's long axis (medians over scenes)")
        for col in ("scenes", "count", "5–95% range / length", "RMS / object's RMS",
                    "elongated: grasps span < ½ the length"):
            t.add_column(col)
        for kind in ("all", "elongated"):
            for who, f in (("this dataset", spread_now[kind]), ("real Jacquard samples", spread_real[kind])):
                if f["scenes"]:
                    short = f"{f['short_span']}" if "short_span" in f else "-"
                    t.add_row(f"{kind}, {who}", str(f["scenes"]), f"{f['range_share_median']:.2f}",
                              f"{f['rms_ratio_median']:.2f}", short)
        console.print(t)
    if s.get("framing"):
        print_framing(console, s["framing"], ref["framing"])
    if s["yield"]:
        print_yield(console, s["yield"])
    elif s["lines_per_labelled_scene"]:  # no manifest (real Jacquard, say): the label counts of the files
        print_comparison(console, "labels per labelled scene",
                         label_count_rows(s["lines_per_labelled_scene"], s["positions_per_labelled_scene"]))
