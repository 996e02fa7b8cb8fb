"""The ``jacquard`` command line: parses arguments and calls the library, nothing more."""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import version as package_version
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from jacquard.config.annotate import SamplerConfig
from jacquard.config.generate import EXECUTORS, ClutterConfig, GenerateConfig
from jacquard.config.learn import (
    DATASET_FORMATS,
    DEFAULT_INPUT_SIZE,
    DEPTHS,
    DEVICE_CHOICES,
    INPUT_KINDS,
    METRICS,
    MODEL_NAMES,
    SPLIT_KINDS,
    TrainConfig,
)
from jacquard.config.objects import SIZE_LAWS, ObjectConfig
from jacquard.config.render import IR_MODES, RenderConfig, RenderSettings
from jacquard.errors import JacquardError
from jacquard.service.settings import Limits, ServiceSettings

app = typer.Typer(
    name="jacquard",
    help="Generate, evaluate and learn from robotic grasp datasets in the Jacquard format.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)


def _shown(value: Any) -> str:
    return "none" if value is None else str(value)


def _model_sizes(_: Any) -> str:
    return "each model's own: " + ", ".join(f"{k} {v} px" for k, v in DEFAULT_INPUT_SIZE.items())


def about(model: type, name: str, choices: Sequence[str] = (), shown: Callable[[Any], str] = _shown) -> str:
    """The help of an option that sets ``model``'s field ``name`` (a pydantic model's, or a dataclass
    field with ``metadata["help"]``): the setting's own description, its choices and its default, so
    that the help never repeats them by hand."""
    if dataclasses.is_dataclass(model):
        found = {f.name: f for f in dataclasses.fields(model)}[name]
        description, default = found.metadata["help"], found.default
    else:
        found = model.model_fields[name]
        description, default = found.description or name, found.get_default(call_default_factory=True)
    text = description[:1].upper() + description[1:]
    if choices:
        text += f"; one of {', '.join(choices)}"
    return f"{text} (default: {shown(default)})."


def _given(options: dict[str, Any]) -> dict[str, Any]:
    """The options the user gave (None: not given, so the setting keeps its own default)."""
    return {k: v for k, v in options.items() if v is not None}


def _megabytes(n: int) -> str:
    return f"{n / 2**20:g} MB"


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"jacquard {package_version('jacquard')}")
        raise typer.Exit()


@app.callback()
def _options(
    show_version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                      help="Print the version and exit."),
) -> None:
    """Generate, evaluate and learn from robotic grasp datasets in the Jacquard format."""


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
    from jacquard.progress import print_dataset_stats

    print_dataset_stats(console, s)


@app.command()
def generate(
    objects: str = typer.Option(
        "builtin", "--objects", help="builtin[:N], a folder of meshes, or a ShapeNetSem root."
    ),
    out: Path = typer.Option(Path("jacquard-data"), "--out", help="Output dataset root."),
    scenes_per_object: int | None = typer.Option(None, "--scenes-per-object", min=1,
                                                 help=about(GenerateConfig, "scenes_per_object")),
    candidates: int | None = typer.Option(None, "--candidates", min=1,
                                          help=about(SamplerConfig, "candidates")),
    resolution: int | None = typer.Option(None, "--resolution", min=16,
                                          help=about(GenerateConfig, "resolution")),
    seed: int | None = typer.Option(None, "--seed", help=about(GenerateConfig, "seed")),
    config_file: Path | None = typer.Option(None, "--config", help="TOML with any setting of any stage."),
    no_render: bool = typer.Option(False, "--no-render", help="Geometry only: ray-cast depth and mask."),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Worker processes (or Ray actors); default: this machine's cores."),
    executor: str = typer.Option("local", "--executor", help=f"Where scenes run: {' or '.join(EXECUTORS)} "
                                 "(worker processes here, or Ray actors)."),
    ray_address: str | None = typer.Option(None, "--ray-address", help="Ray cluster address (ray only)."),
    shard: str | None = typer.Option(None, "--shard", help="i/N: this run does a deterministic 1/N."),
    retry_failed: bool = typer.Option(False, "--retry-failed",
                                      help="Redo scenes recorded as failed or crashed."),
    size_law: str | None = typer.Option(None, "--size-law", help=about(ObjectConfig, "size_law", SIZE_LAWS)),
    unit: float | None = typer.Option(None, "--unit", min=0.0, help=about(ObjectConfig, "unit")),
    gripper_fit: bool | None = typer.Option(None, "--gripper-fit/--no-gripper-fit",
                                            help=about(ObjectConfig, "gripper_fit")),
    objects_per_scene: str | None = typer.Option(None, "--objects-per-scene",
                                                 help=about(ClutterConfig, "objects_per_scene")),
) -> None:
    """Generate a Jacquard dataset: settle objects, label grasps by simulated trials, write files.

    Re-running the same command resumes: finished scenes are skipped. A bug in the code stops the run
    with its traceback (exit code 3); a worker that dies costs only its scene (``crashed``).
    """
    from jacquard.generate import generate as run
    from jacquard.pipeline.executors import default_workers
    from jacquard.pipeline.failures import EXIT_BUG, RunStopped
    from jacquard.pipeline.jobs import parse_shard
    from jacquard.progress import generation_progress, print_generation_summary, print_run_stopped

    try:
        parse_shard(shard)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--shard") from None
    _check_choice(executor, EXECUTORS, "--executor")

    config = GenerateConfig.load(config_file, {
        "seed": seed, "scenes_per_object": scenes_per_object, "resolution": resolution,
        "annotation": {"sampler": {"candidates": candidates}},
        "objects": {"size_law": size_law, "unit": unit, "gripper_fit": gripper_fit},
        "render": {"enabled": False if no_render else None},
        "clutter": {"objects_per_scene": objects_per_scene},
    })
    try:
        with generation_progress(console) as (on_plan, on_scene):
            summary = run(objects, out, config, on_scene, workers=workers or default_workers(),
                          executor=executor, ray_address=ray_address, shard=shard, retry_failed=retry_failed,
                          on_plan=on_plan, isolated=True)
    except RunStopped as stop:
        print_generation_summary(console, stop.summary, out)
        print_run_stopped(err_console, stop)
        raise typer.Exit(EXIT_BUG) from None
    print_generation_summary(console, summary, out)
    if summary.failed:
        raise typer.Exit(2 if summary.ok else 1)


@app.command()
def render(
    scenes: list[Path] = typer.Argument(..., help="scene.json files (or any file or prefix of a scene)."),
    out: Path | None = typer.Option(None, "--out", help="Write into this root instead of in place."),
    resolution: int | None = typer.Option(None, "--resolution", min=16, help="Another resolution (px)."),
    samples: int | None = typer.Option(None, "--samples", min=1, help=about(RenderConfig, "samples")),
    ir: str | None = typer.Option(None, "--ir", help=about(RenderSettings, "ir", IR_MODES)),
    config_file: Path | None = typer.Option(None, "--config", help="TOML; its [render] table is used."),
) -> None:
    """Re-render existing scenes (RGB and stereo depth) from their scene.json."""
    from rich.progress import track

    from jacquard.render.rerender import rerender_scene

    settings = GenerateConfig.load(config_file, {
        "render": {"blender": {"samples": samples}, "ir": ir, "enabled": True}}).render
    for path in track(scenes, description="rendering", console=console):
        console.print(f"wrote {rerender_scene(path, settings, out, resolution)}")


@app.command()
def sgt(
    dataset: Path = typer.Option(..., "--dataset", help="Dataset root with scene.json files."),
    predictions: Path = typer.Option(
        ..., "--predictions", help="Predictions (peers' --jacquard-output, CSV or JSON)."
    ),
    out: Path | None = typer.Option(None, "--out", help="Write per-grasp outcomes to this CSV."),
    fmt: str | None = typer.Option(None, "--format", help="jacquard, csv or json (default: from content)."),
    resolution: int | None = typer.Option(
        None, "--resolution-of-predictions", min=1,
        help="Image size (px) the predictions were made at; they are rescaled to the dataset's. Default: "
        "1024 for --jacquard-output files (refused on a dataset of another size), the dataset's for "
        "CSV/JSON."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Simulated grasp trials: rebuild each scene and run the predicted grasps.

    Exit code 2 when some predictions could not be judged (unknown or unrebuildable scenes).
    """
    from rich.progress import Progress

    from jacquard.sgt.predictions import read_prediction_file
    from jacquard.sgt.report import evaluate_file

    found = read_prediction_file(predictions, fmt)
    with Progress(console=err_console, transient=True, disable=as_json) as bar:
        task = bar.add_task("simulated grasp trials", total=len(found.predictions))
        report = evaluate_file(dataset, found, resolution, lambda n: bar.advance(task, n))
    if out is not None:
        report.write_csv(out)
    if as_json:
        typer.echo(json.dumps(report.to_dict()))
    else:
        t = Table(title=f"SGT on {dataset}")
        t.add_column("outcome")
        t.add_column("trials", justify="right")
        for reason, n in report.reasons().items():
            t.add_row(reason, str(n))
        console.print(t)
        console.print(f"success rate: {report.successes}/{report.trials} = {report.success_rate:.2%}")
    if report.unjudged:
        why = ", ".join(f"{k}: {v}" for k, v in report.unjudged_reasons().items())
        err_console.print(f"[bold yellow]warning:[/] {report.unjudged} predictions on "
                          f"{len(report.unjudged_scenes)} scenes could not be judged ({why}); they are left "
                          "out of the success rate", highlight=False, soft_wrap=True)
        for scene, message in sorted(report.unjudged_scenes.items())[:5]:
            err_console.print(f"  {scene}: {message}", highlight=False, soft_wrap=True)
        raise typer.Exit(2)


@app.command()
def upgrade(
    root: Path = typer.Argument(..., help="Dataset root whose version-1 scene.json files to upgrade."),
) -> None:
    """Make an old dataset self-contained: version-1 scenes get their objects into ROOT/objects.

    Each object is rebuilt from the source its scenes recorded (which must still be reachable) and
    each scene.json rewritten atomically. Exit code 2 when some scenes could not be upgraded.
    """
    from jacquard.upgrade import upgrade_dataset

    report = upgrade_dataset(root)
    console.print(f"{root}: {report.upgraded} scenes upgraded, {report.current} already current, "
                  f"{len(report.failed)} failed", highlight=False)
    for scene, message in sorted(report.failed.items()):
        console.print(f"  failed: {scene}: {message}", highlight=False, soft_wrap=True)
    if report.failed:
        raise typer.Exit(2)


# --- learning (torch is imported inside these commands only) ---------------------------------------


def _check_choice(value: str, choices: tuple[str, ...], hint: str) -> None:
    if value not in choices:
        raise typer.BadParameter(f"choose from {', '.join(choices)}", param_hint=hint)


DEVICE_OPTION = typer.Option("auto", "--device", help=f"Torch device: {', '.join(DEVICE_CHOICES)} or cuda:N.")


def _use_threads(threads: int) -> int:
    """``--threads`` takes effect as it is parsed, for every command that has it (torch is imported
    only when a count is given)."""
    if threads:
        from jacquard.learn.device import use_threads

        use_threads(threads)
    return threads


THREADS_OPTION = typer.Option(0, "--threads", min=0, callback=_use_threads,
                              help="CPU threads torch uses (0: its default, one per core); 1 to run "
                              "several side by side. Results differ in the last bits between thread counts.")
# The options train and crossval share: each a TrainConfig setting, with its own help and default.
TRAIN_FORMAT = typer.Option(None, "--format", help=about(TrainConfig, "fmt", DATASET_FORMATS))
TRAIN_MODEL = typer.Option(None, "--model", help=about(TrainConfig, "model", MODEL_NAMES))
TRAIN_INPUT = typer.Option(None, "--input", help=about(TrainConfig, "input_kind", INPUT_KINDS))
TRAIN_INPUT_SIZE = typer.Option(None, "--input-size", min=16,
                                help=about(TrainConfig, "input_size", shown=_model_sizes))
TRAIN_DEPTH = typer.Option(None, "--depth", help=about(TrainConfig, "depth", DEPTHS))
TRAIN_SPLIT = typer.Option(None, "--split", help=about(TrainConfig, "split", SPLIT_KINDS))
TRAIN_BATCH = typer.Option(None, "--batch", min=1, help=about(TrainConfig, "batch"))
TRAIN_SEED = typer.Option(None, "--seed", help=about(TrainConfig, "seed"))
TRAIN_AUGMENT = typer.Option(None, "--augment/--no-augment",
                             help=about(TrainConfig, "augment"))


@app.command()
def train(
    data: Path = typer.Option(..., "--data", help="Dataset root to train on."),
    fmt: str | None = TRAIN_FORMAT,
    model: str | None = TRAIN_MODEL,
    input_kind: str | None = TRAIN_INPUT,
    input_size: int | None = TRAIN_INPUT_SIZE,
    depth: str | None = TRAIN_DEPTH,
    split: str | None = TRAIN_SPLIT,
    folds: int | None = typer.Option(None, "--folds", min=2, help=about(TrainConfig, "folds")),
    fold: int | None = typer.Option(None, "--fold", min=0, help=about(TrainConfig, "fold")),
    iterations: int | None = typer.Option(None, "--iterations", min=1, help=about(TrainConfig, "iterations")),
    batch: int | None = TRAIN_BATCH,
    seed: int | None = TRAIN_SEED,
    augment: bool | None = TRAIN_AUGMENT,
    textures: Path | None = typer.Option(None, "--textures", help=about(TrainConfig, "textures")),
    pretrained: Path | None = typer.Option(None, "--pretrained", help=about(TrainConfig, "pretrained")),
    device: str = DEVICE_OPTION,
    threads: int = THREADS_OPTION,
    out: Path = typer.Option(Path("run"), "--out", help="Run folder (must be empty unless --resume)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its checkpoint."),
) -> None:
    """Train a grasp detector; checkpoints, metrics.jsonl and curves.png go into the run folder."""
    from jacquard.learn.train import train as run_training
    from jacquard.progress import print_training_summary, training_progress

    options = {"data": str(data.resolve()), "fmt": fmt, "model": model, "input_kind": input_kind,
               "input_size": input_size, "depth": depth, "split": split, "folds": folds, "fold": fold,
               "iterations": iterations, "batch": batch, "seed": seed, "augment": augment,
               "textures": str(textures) if textures else None,
               "pretrained": str(pretrained) if pretrained else None}
    given = _given(options)
    config = TrainConfig(**given)
    with training_progress(err_console) as bar:
        task = bar.add_task("training", total=config.iterations, loss="-")
        result = run_training(config, out, resume=resume, device=device, changes=given,
                              on_iteration=lambda done, total, loss: bar.update(
                                  task, completed=done, total=total, loss=f"{loss:.4g}"))
    print_training_summary(console, out, result)


@app.command()
def evaluate(
    data: Path = typer.Option(..., "--data", help="Dataset root to evaluate on."),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="A run folder of jacquard train."),
    predictions: Path | None = typer.Option(
        None, "--predictions", help="Another tool's predictions (GG-CNN / GR-ConvNet --jacquard-output, "
        "CSV or JSON); the first per scene is its top-1."),
    fmt: str | None = typer.Option(None, "--format", help="Dataset format: jacquard or cornell "
                                   "(default: jacquard, or the run's)."),
    metric: str = typer.Option("both", "--metric", help=f"{', '.join(METRICS)} (SGT needs scene files)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    show: Path | None = typer.Option(None, "--show", help="Write a picture per image into this folder."),
    resolution: int | None = typer.Option(
        None, "--resolution-of-predictions", min=1, help="Image size (px) --predictions were made at "
        "(as for jacquard sgt: 1024 for --jacquard-output files, required on a dataset of another size)."),
    device: str = DEVICE_OPTION,
    threads: int = THREADS_OPTION,
) -> None:
    """Top-1 rectangle and SGT accuracy of a run or of a predictions file, beside the mask baseline.

    A run is evaluated on the held-out part of its split when --data is the data it trained on, and on
    every image otherwise.
    """
    _check_choice(metric, METRICS, "--metric")
    if (checkpoint is None) == (predictions is None):
        raise typer.BadParameter("give exactly one of --checkpoint RUN_DIR or --predictions FILE")
    if checkpoint is not None:
        from jacquard.learn.train import evaluate_run, load_run

        run = load_run(checkpoint)
        evaluation, heldout = evaluate_run(run, data, fmt, metric, device, show_dir=show)
        what = f"{checkpoint} on {'the held-out part of ' if heldout else ''}{data}"
    else:
        from jacquard.learn.evaluate import EvalData, evaluate_predictions, predictions_in_image_pixels
        from jacquard.sgt.predictions import read_prediction_file

        dataset = EvalData(data, fmt or "jacquard")
        preds = predictions_in_image_pixels(read_prediction_file(predictions), dataset, resolution)
        evaluation = evaluate_predictions(dataset, preds, metric, show)
        what = f"{predictions} on {data}"
    figures = evaluation.to_dict()
    if as_json:
        typer.echo(json.dumps(figures))
    else:
        from jacquard.progress import print_evaluation

        print_evaluation(console, err_console, f"top-1 accuracy: {what}", figures)


@app.command()
def predict(
    checkpoint: Path = typer.Option(..., "--checkpoint", help="A run folder of jacquard train."),
    data: Path = typer.Option(..., "--data", help="Jacquard root to predict on."),
    out: Path = typer.Option(..., "--out", help="Predictions file (--jacquard-output, 1024 px)."),
    all_images: bool = typer.Option(False, "--all-images", help="Also the run's training images."),
    device: str = DEVICE_OPTION,
    threads: int = THREADS_OPTION,
) -> None:
    """Top-1 grasp per image in the GG-CNN --jacquard-output format (which jacquard sgt reads).

    Like the peers' files it is at 1024-px scale: give jacquard sgt --resolution-of-predictions 1024
    on a dataset of another size. On the run's own data, only its held-out images unless --all-images.
    """
    from jacquard.learn.train import load_run, predict_file

    n, heldout = predict_file(load_run(checkpoint), data, out, all_images, device)
    console.print(f"wrote {n} predictions ({'held-out images' if heldout else 'every image'}) to {out}",
                  highlight=False)


@app.command()
def crossval(
    data: Path = typer.Option(..., "--data", help="Dataset root."),
    fmt: str | None = TRAIN_FORMAT,
    model: str | None = TRAIN_MODEL,
    input_kind: str | None = TRAIN_INPUT,
    input_size: int | None = TRAIN_INPUT_SIZE,
    depth: str | None = TRAIN_DEPTH,
    split: str | None = TRAIN_SPLIT,
    folds: int | None = typer.Option(None, "--folds", min=2, help=about(TrainConfig, "folds")
                                     + " One training per fold."),
    iterations: int | None = typer.Option(None, "--iterations", min=1, help=about(TrainConfig, "iterations")
                                          + " Per fold."),
    batch: int | None = TRAIN_BATCH,
    seed: int | None = TRAIN_SEED,
    augment: bool | None = TRAIN_AUGMENT,
    metric: str = typer.Option("both", "--metric", help=f"{', '.join(METRICS)}."),
    device: str = DEVICE_OPTION,
    threads: int = THREADS_OPTION,
    out: Path = typer.Option(Path("crossval"), "--out", help="Folder of the fold runs and crossval.json."),
    resume: bool = typer.Option(False, "--resume", help="Continue: finished folds are not retrained."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """k-fold cross-validation: train and evaluate every fold; mean ± std of each accuracy."""
    _check_choice(metric, METRICS, "--metric")
    from jacquard.learn.crossval import crossval as run_crossval
    from jacquard.progress import print_crossval, training_progress

    options = {"fmt": fmt, "model": model, "input_kind": input_kind, "input_size": input_size,
               "depth": depth, "split": split, "folds": folds, "iterations": iterations, "batch": batch,
               "seed": seed, "augment": augment}
    config = TrainConfig(data=str(data.resolve()), **_given(options))
    with training_progress(err_console) as bar:
        task = bar.add_task("fold", total=config.iterations, loss="-")
        result = run_crossval(
            config, out, resume=resume, device=device, metric=metric,
            on_fold=lambda i, k: bar.update(task, description=f"fold {i + 1}/{k}", completed=0),
            on_iteration=lambda done, total, loss: bar.update(task, completed=done, loss=f"{loss:.4g}"))
    if as_json:
        typer.echo(json.dumps(result.to_dict()))
        return
    print_crossval(console, f"{folds}-fold cross-validation ({split}-wise) of {model} on {data}", result)


@app.command()
def serve(
    dataset: Path = typer.Option(..., "--dataset", help="Dataset root to serve (generated by jacquard)."),
    host: str | None = typer.Option(None, "--host", help=about(ServiceSettings, "host")),
    port: int | None = typer.Option(None, "--port", min=0, max=65535, help=about(ServiceSettings, "port")),
    workers: int | None = typer.Option(None, "--workers", min=1, help=about(ServiceSettings, "workers")),
    db: Path | None = typer.Option(None, "--db", help=about(ServiceSettings, "db")),
    token_file: Path | None = typer.Option(None, "--token-file", help="Bearer tokens, one a line."),
    admin_token_file: Path | None = typer.Option(None, "--admin-token-file", help="Admin tokens, one a "
                                                 "line: they see every submission."),
    hide_labels: bool = typer.Option(False, "--hide-labels", help="Benchmark mode: publish only what a "
                                     "detector may see; judge against the hidden labels."),
    scene_rect_results: bool = typer.Option(False, "--scene-rect-results", help="With --hide-labels, "
                                            "also send each scene's rectangle result."),
    executor: str | None = typer.Option(None, "--executor",
                                        help=about(ServiceSettings, "executor", EXECUTORS)),
    ray_address: str | None = typer.Option(None, "--ray-address", help="Ray cluster address (ray only)."),
    limits_file: Path | None = typer.Option(None, "--limits", help="TOML file of limits (docs/service.md)."),
    max_grasps: int | None = typer.Option(None, "--max-grasps", min=1,
                                          help=about(Limits, "max_grasps_per_request")),
    max_upload_mb: float | None = typer.Option(None, "--max-upload-mb", min=0.001,
                                               help=about(Limits, "max_upload_bytes", shown=_megabytes)),
    rate: float | None = typer.Option(None, "--rate", min=0.001, help=about(Limits, "rate_per_second")),
    burst: int | None = typer.Option(None, "--burst", min=1, help=about(Limits, "rate_burst")),
) -> None:
    """Serve SGT over HTTP: /trials, submissions, scenes, and a web page at /."""
    from jacquard.service.app import serve as run_server
    from jacquard.service.settings import read_limits

    if executor is not None:
        _check_choice(executor, EXECUTORS, "--executor")
    upload = None if max_upload_mb is None else max(1, int(max_upload_mb * 1024 * 1024))
    limits = read_limits(limits_file, max_grasps_per_request=max_grasps, max_upload_bytes=upload,
                         max_request_bytes=None if upload is None else upload + 1024 * 1024,
                         rate_per_second=rate, rate_burst=burst)
    given = _given({"host": host, "port": port, "workers": workers, "db": db, "executor": executor})
    run_server(ServiceSettings(dataset=dataset, token_file=token_file, admin_token_file=admin_token_file,
                               hide_labels=hide_labels, scene_rect_results=scene_rect_results,
                               ray_address=ray_address, limits=limits, **given))


def main() -> None:
    """Entry point: user errors print in one line and exit 1, without a traceback."""
    try:
        app()
    except JacquardError as e:
        err_console.print(f"[bold red]error:[/] {e}", highlight=False, soft_wrap=True)
        sys.exit(1)


if __name__ == "__main__":
    main()
