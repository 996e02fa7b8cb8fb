"""What a user sees during and after long work: progress bars and summary tables (rich)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from jacquard.generate import GenerateSummary, SceneOutcome


@contextmanager
def generation_progress(console: Console, total: int) -> Iterator[Callable[[SceneOutcome], None]]:
    """A bar of scenes done / total with failures and grasps so far; yields the per-scene callback."""
    counts = Counter()
    with Progress(TextColumn("[bold]scenes"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TextColumn("eta"),
                  TimeRemainingColumn(), console=console) as bar:
        task = bar.add_task("generate", total=total, info="")

        def on_scene(o: SceneOutcome) -> None:
            counts[o.status] += 1
            counts["grasps"] += o.grasps
            bar.update(task, advance=1, info=f"{counts['grasps']} grasps, "
                                              f"{counts['failed'] + counts['no_grasps']} failed")

        yield on_scene


def print_generation_summary(console: Console, summary: GenerateSummary, out: Path) -> None:
    """Per-status counts, mean seconds per stage, and each failure with its reason."""
    scenes = summary.scenes
    t = Table(title=f"generated into {out}")
    t.add_column("scenes ok", justify="right")
    t.add_column("failed", justify="right")
    t.add_column("grasps", justify="right")
    t.add_column("positions", justify="right")
    t.add_column("s / scene", justify="right")
    total_s = sum(sum(s.seconds.values()) for s in scenes)
    t.add_row(str(summary.ok), str(len(summary.failed)), str(sum(s.grasps for s in scenes)),
              str(sum(s.positions for s in scenes)), f"{total_s / max(len(scenes), 1):.2f}")
    console.print(t)
    stages = sorted({k for s in scenes for k in s.seconds})
    if stages:
        st = Table(title="seconds per scene by stage (mean)")
        for k in stages:
            st.add_column(k, justify="right")
        st.add_row(*(f"{sum(s.seconds.get(k, 0) for s in scenes) / len(scenes):.2f}" for k in stages))
        console.print(st)
    if summary.failed:
        ft = Table(title="failures")
        ft.add_column("scene")
        ft.add_column("status")
        ft.add_column("reason", overflow="fold")
        for s in summary.failed:
            ft.add_row(f"{s.k}_{s.object}", s.status, s.error or "")
        console.print(ft)
