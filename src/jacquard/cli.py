"""The ``jacquard`` command line: parses arguments and calls the library, nothing more."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from jacquard.errors import JacquardError

app = typer.Typer(
    name="jacquard",
    help="Generate, evaluate and learn from robotic grasp datasets in the Jacquard format.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)


@app.command()
def show(
    path: Path = typer.Argument(..., help="A scene prefix (ROOT/OBJ/K_OBJ) or file, or an object folder."),
    out: Path = typer.Option(Path("show.png"), "-o", "--out", help="Output PNG."),
    size: int = typer.Option(512, help="Size in pixels of each panel."),
    all_jaws: bool = typer.Option(False, "--all-jaws", help="Draw every jaw variant, not one per position."),
) -> None:
    """Draw grasps on the RGB image beside perfect depth, stereo depth and mask."""
    from jacquard.visualize import show as draw

    written = draw(path, out, size=size, all_jaws=all_jaws)
    console.print(f"wrote {written}")


@app.command()
def stats(
    root: Path = typer.Argument(..., help="Dataset root (folders of objects)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables."),
) -> None:
    """Counts and distributions of a Jacquard dataset."""
    from jacquard.stats import dataset_stats

    s = dataset_stats(root)
    if as_json:
        typer.echo(json.dumps(s, indent=2))
        return
    summary = Table(title=f"Jacquard dataset {s['root']}", show_header=False)
    for key in ("objects", "scenes", "grasps", "positions", "positions_per_scene_median",
                "variants_per_position_mean", "perfect_depth_range_m", "stereo_depth_range_m",
                "stereo_invalid_fraction_mean", "stereo_invalid_fraction_median"):
        v = s[key]
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, list):
            v = " – ".join(f"{x:.4f}" for x in v)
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


def main() -> None:
    """Entry point: user errors print in one line and exit 1, without a traceback."""
    try:
        app()
    except JacquardError as e:
        err_console.print(f"[bold red]error:[/] {e}", highlight=False, soft_wrap=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
