"""Training a grasp detector into a run folder, resuming it, and loading it back.

A run folder (``RUN_DIR``) holds everything needed to continue or evaluate the run:

* ``config.json``: the training settings (:class:`TrainConfig`), the model's own config
  (``GraspModel.config()``, what ``model_from_config`` rebuilds it from) and the optimiser plan;
* ``split.json``: the train / held-out split (:class:`jacquard.learn.split.Split`);
* ``checkpoint.pt``: the model's ``state_dict``, the optimiser's state, the iteration, and the torch
  random state, written atomically every ``checkpoint_every`` iterations and at the end;
* ``metrics.jsonl``: one line per logged iteration (``loss``, ``lr``) and per held-out evaluation
  (``heldout_rect_accuracy`` beside ``baseline_rect_accuracy``, the mask baseline on the same images);
* ``curves.png``: loss and held-out accuracy against iterations (:mod:`jacquard.learn.plots`).

Optimisers (:data:`OPTIMIZERS`): AlexNet as in the Jacquard paper, SGD with momentum 0.9 and weight
decay 1e-3 at lr 5e-4, then 5e-5 after 75% of the iterations; the GR-ConvNet family with Adam at 1e-3
(GR-ConvNet's own choice).

Determinism: the model is initialised from ``seed``; the images of iteration ``t`` are fixed by
``seed`` and ``t`` alone (one seeded permutation per epoch, the dataset's augmentation seeded per
epoch and image), and a checkpoint holds the torch random state, so a run resumed from a checkpoint
continues as the uninterrupted run would have (bit for bit on the same machine and device).

A loss that is not finite stops the run with a one-line :class:`TrainingError`; the last good
checkpoint is kept. A non-empty ``RUN_DIR`` is never written into without ``resume``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from jacquard.config.learn import TrainConfig
from jacquard.errors import DataError, JacquardError
from jacquard.grasp import Grasp
from jacquard.io import atomic_path, read_text, write_text_atomic
from jacquard.learn.baseline import mask_baseline
from jacquard.learn.data import (
    CACHED_BYTES_PER_PIXEL,
    GraspDataset,
    ImageRef,
    Sample,
    collate,
    label_jaw,
    list_images,
)
from jacquard.learn.device import pick_device
from jacquard.learn.models import MODELS, GraspModel, build_model, model_from_config
from jacquard.learn.split import Split, make_split
from jacquard.metrics import is_correct, match
from jacquard.seeds import derive_seed
from jacquard.sgt.predictions import Prediction

CONFIG_FILE, SPLIT_FILE, CHECKPOINT_FILE = "config.json", "split.json", "checkpoint.pt"
METRICS_FILE, CURVES_FILE = "metrics.jsonl", "curves.png"
RUN_VERSION = 1


class TrainingError(JacquardError):
    """Training cannot go on (a non-finite loss); the run folder keeps its last good checkpoint."""


@dataclass(frozen=True)
class OptimizerPlan:
    """Which optimiser and learning rates a model trains with; ``late_lr`` from ``late_from`` of the run."""

    kind: str  # "sgd" | "adam"
    lr: float
    momentum: float = 0.0
    weight_decay: float = 0.0
    late_lr: float | None = None
    late_from: float = 1.0

    def lr_at(self, iteration: int, iterations: int) -> float:
        if self.late_lr is not None and iteration >= self.late_from * iterations:
            return self.late_lr
        return self.lr


OPTIMIZERS = {
    "alexnet": OptimizerPlan("sgd", 5e-4, momentum=0.9, weight_decay=1e-3, late_lr=5e-5, late_from=0.75),
    "grconv": OptimizerPlan("adam", 1e-3, late_lr=1e-4, late_from=0.75),
}


# Settings a resumed run may change: they do not change what the finished iterations did.
RESUMABLE = {"iterations", "eval_every", "checkpoint_every", "eval_images", "log_every"}


def resumed_config(saved: TrainConfig, changes: dict, path: str | Path) -> TrainConfig:
    """The saved config with ``changes`` (options given again on resume); other settings refused."""
    differ = {k: (getattr(saved, k), v) for k, v in changes.items()
              if v is not None and getattr(saved, k) != v and k not in RESUMABLE}
    if differ:
        what = ", ".join(f"{k}: {old!r} → {new!r}" for k, (old, new) in sorted(differ.items()))
        raise JacquardError(f"{path}: --resume continues the run with its own settings; these differ "
                            f"({what}): start a new run in another folder instead")
    return replace(saved, **{k: v for k, v in changes.items() if k in RESUMABLE and v is not None})


# --- data --------------------------------------------------------------------------------------


def make_augment(config: TrainConfig):
    """The training augmentation of a config, or None."""
    if not config.augment:
        return None
    from jacquard.learn.augment import Augment

    return Augment(background_source=config.textures)


CACHE_BYTES = 2 * 1024**3  # a dataset whose resized images fit in this is kept in memory


def dataset_of(refs: list[ImageRef], model: GraspModel, depth: str, augment=None,
               seed: int = 0) -> GraspDataset:
    """The images of ``refs`` as ``model`` sees them, cached in memory when they fit in
    :data:`CACHE_BYTES` (the cache changes no sample: it only spares re-reading 1024² files, 0.1–0.4 s
    each, every epoch)."""
    cache = len(refs) * model.input_size**2 * CACHED_BYTES_PER_PIXEL <= CACHE_BYTES
    return GraspDataset(refs, input_kind=model.input_kind, size=model.input_size, depth=depth,
                        augment=augment, seed=seed, cache=cache)


def batch_positions(iteration: int, batch: int, n: int, seed: int) -> list[tuple[int, int]]:
    """(epoch, image index) of each image of an iteration: one seeded permutation per epoch."""
    out = []
    for p in range(iteration * batch, (iteration + 1) * batch):
        epoch, j = divmod(p, n)
        order = np.random.default_rng(derive_seed(seed, "order", epoch)).permutation(n)
        out.append((epoch, int(order[j])))
    return out


def load_samples(dataset: GraspDataset, positions: list[tuple[int, int]]) -> list[Sample]:
    samples = []
    for epoch, i in positions:
        dataset.set_epoch(epoch)
        samples.append(dataset[i])
    return samples


# --- the run folder ------------------------------------------------------------------------------


@dataclass
class Run:
    """A run folder read back: its settings, split, model (weights loaded) and checkpoint."""

    folder: Path
    config: TrainConfig
    split: Split
    model: GraspModel
    checkpoint: dict

    @property
    def iteration(self) -> int:
        return int(self.checkpoint["iteration"])


@dataclass(frozen=True)
class RecordedConfig:
    """What a run's ``config.json`` holds: its settings, its model's config and the optimiser plan it
    started with (None in runs written before plans were recorded)."""

    train: TrainConfig
    model: dict
    plan: OptimizerPlan | None


def read_config(folder: Path) -> RecordedConfig:
    """A run's ``config.json``: a resumed run keeps the plan recorded there, whatever
    :data:`OPTIMIZERS` says today."""
    path = folder / CONFIG_FILE
    try:
        raw = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise DataError(path, f"invalid JSON ({e.msg})", e.lineno) from None
    if not isinstance(raw, dict) or raw.get("version") != RUN_VERSION or "model" not in raw:
        raise DataError(path, "not a training run's config (version or model missing)")
    plan = raw.get("optimizer")
    return RecordedConfig(TrainConfig.from_dict(raw["train"], path), raw["model"],
                          OptimizerPlan(**plan) if isinstance(plan, dict) else None)


def load_run(folder: str | Path, device: torch.device | None = None) -> Run:
    """A run folder's model with its last checkpoint's weights.

    The checkpoint must be of the model the config describes (the same model, input kind and size,
    weights of the same shapes): a checkpoint of another model is a one-line :class:`DataError`.
    """
    folder = Path(folder)
    if not (folder / CONFIG_FILE).is_file():
        raise DataError(folder, f"not a training run: no {CONFIG_FILE}")
    recorded = read_config(folder)
    config, model_config = recorded.train, recorded.model
    split = Split.load(folder / SPLIT_FILE)
    path = folder / CHECKPOINT_FILE
    if not path.is_file():
        raise DataError(path, "no checkpoint yet: the run stopped before its first one")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds on a damaged file
        why = f"{type(e).__name__}: {(str(e).splitlines() or [''])[0]}"
        raise DataError(path, f"unreadable checkpoint ({why})") from None
    theirs = checkpoint.get("model_config") or {}
    if uncalibrated(theirs) != uncalibrated(model_config):
        raise DataError(path, f"checkpoint of another model: {describe(theirs)}, the run's config says "
                              f"{describe(model_config)}")
    model = model_from_config(theirs)  # the calibration that goes with these weights
    load_weights(model, checkpoint["model"], path)
    if device is not None:
        model.to(device)
    return Run(folder, config, split, model, checkpoint)


def uncalibrated(model_config: dict) -> dict:
    """A model config without the opening calibration, which a resumed run drops from its config
    before its next checkpoint and sets again when it ends."""
    options = {k: v for k, v in (model_config.get("options") or {}).items() if k != "opening_scale"}
    return {**model_config, "options": options}


def describe(model_config: dict) -> str:
    return (f"{model_config.get('name', '?')} on {model_config.get('input_kind', '?')} at "
            f"{model_config.get('input_size', '?')} px")


def load_weights(model: GraspModel, state: dict, path: Path) -> None:
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        first = next((ln.strip() for ln in str(e).splitlines()[1:] if ln.strip()), str(e))
        raise DataError(path, f"weights do not fit a {describe(model.config())} model: {first}") from None


def save_checkpoint(folder: Path, model: GraspModel, optimizer: torch.optim.Optimizer,
                    iteration: int) -> None:
    state = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "iteration": iteration,
             "model_config": model.config(), "torch_rng": torch.get_rng_state(),
             "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []}
    with atomic_path(folder / CHECKPOINT_FILE) as tmp:
        torch.save(state, tmp)


def make_optimizer(model: GraspModel, plan: OptimizerPlan | None = None
                   ) -> tuple[torch.optim.Optimizer, OptimizerPlan]:
    plan = plan or OPTIMIZERS[model.name]
    if plan.kind == "sgd":
        opt = torch.optim.SGD(model.parameters(), lr=plan.lr, momentum=plan.momentum,
                              weight_decay=plan.weight_decay)
    else:
        opt = torch.optim.Adam(model.parameters(), lr=plan.lr, weight_decay=plan.weight_decay)
    return opt, plan


class MetricsLog:
    """``metrics.jsonl``, appended a line at a time; on resume, lines past the checkpoint dropped."""

    def __init__(self, path: Path, keep_until: int | None = None) -> None:
        self.path = path
        if keep_until is not None and path.exists():
            kept = [ln for ln in read_text(path).splitlines()
                    if ln.strip() and json.loads(ln).get("iteration", 0) <= keep_until]
            write_text_atomic(path, "".join(ln + "\n" for ln in kept))
        elif keep_until is None:
            write_text_atomic(path, "")

    def write(self, record: dict) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(record) + "\n")


def read_metrics(path: str | Path) -> list[dict]:
    text = read_text(path)
    return [json.loads(ln) for ln in text.splitlines() if ln.strip()]


# --- evaluation during training ----------------------------------------------------------------------


def predict_samples(model: GraspModel, dataset: GraspDataset, indices: list[int], batch: int,
                    device: torch.device) -> list[tuple[Sample, Grasp]]:
    """Top-1 grasps of the dataset's images, in input pixels, each with its sample."""
    out = []
    for a in range(0, len(indices), batch):
        samples = [dataset[i] for i in indices[a:a + batch]]
        images = torch.stack([s.image for s in samples]).to(device)
        out.extend(zip(samples, model.predict(images), strict=True))
    return out


def predict_refs(model: GraspModel, refs: list[ImageRef], depth: str, batch: int, device: torch.device,
                 progress: Callable[[int], None] | None = None) -> list[Prediction]:
    """Top-1 predictions of the images, in each image's original pixels (``Sample.to_original``)."""
    dataset = dataset_of(refs, model, depth)
    out = []
    for a in range(0, len(refs), batch):
        for sample, grasp in predict_samples(model, dataset, list(range(a, min(a + batch, len(refs)))),
                                             batch, device):
            out.append(Prediction(sample.ref.name, sample.to_original(grasp), len(out)))
        if progress:
            progress(min(batch, len(refs) - a))
    return out


def heldout_accuracy(model: GraspModel, dataset: GraspDataset, batch: int, device: torch.device,
                     limit: int) -> float:
    """Top-1 rectangle accuracy on the first ``limit`` held-out images, in input pixels."""
    indices = list(range(min(limit, len(dataset))))
    pairs = predict_samples(model, dataset, indices, batch, device)
    return sum(is_correct(g, [Grasp(*row) for row in s.grasps]) for s, g in pairs) / max(1, len(pairs))


def calibrate_opening(model: GraspModel, dataset: GraspDataset, batch: int, device: torch.device,
                      limit: int) -> float | None:
    """The ``opening_scale`` that makes the model's top-1 openings match, at the median, those of the
    labels they match (rectangle metric) on the first ``limit`` images; None when none matches.
    Measured on the map's own openings (the model without a scale), so it does not depend on an
    earlier calibration."""
    pairs = predict_samples(model, dataset, list(range(min(limit, len(dataset)))), batch, device)
    ratios = [found.truth.opening / g.opening for s, g in pairs
              if (found := match(g, [Grasp(*row) for row in s.grasps])) is not None and g.opening > 0]
    return float(np.median(ratios)) if ratios else None


def baseline_accuracy(dataset: GraspDataset, limit: int, jaw_px: float | None = None) -> float | None:
    """The mask baseline's rectangle accuracy on the same held-out images (None without masks), its
    jaw ``jaw_px`` (input pixels; None for half the opening)."""
    flags = []
    for i in range(min(limit, len(dataset))):
        s = dataset[i]
        g = mask_baseline(s.mask, jaw_px) if s.mask is not None else None
        if g is not None:
            flags.append(is_correct(g, [Grasp(*row) for row in s.grasps]))
    return sum(flags) / len(flags) if flags else None


# --- training ----------------------------------------------------------------------------------------


def label_options(config: TrainConfig, train_refs: list[ImageRef]) -> dict:
    """The options the model takes from its training labels (``GraspModel.label_options``): for
    grconv, the jaw it writes (:func:`jacquard.learn.data.label_jaw`)."""
    wanted = MODELS[config.model].label_options
    if "jaw" not in wanted:
        return {}
    jaw = label_jaw(GraspDataset(train_refs, config.input_kind, config.size, config.depth))
    return {"jaw": jaw} if jaw is not None else {}


def model_jaw_px(model: GraspModel) -> float | None:
    """The jaw a model writes, in its input pixels, when it writes one fixed jaw."""
    jaw = model.options.get("jaw")
    return jaw * model.input_size if jaw is not None else None


def prepare_folder(out: Path, resume: bool) -> bool:
    """Whether ``out`` holds a run to resume; refuses a non-empty folder without ``resume``."""
    has_run = (out / CONFIG_FILE).is_file()
    if resume:
        if not has_run:
            raise JacquardError(f"{out}: --resume needs a run folder, and there is no {CONFIG_FILE} here")
        return True
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise JacquardError(f"{out}: the folder is not empty; give another --out, or --resume to continue "
                            "the run in it")
    return False


@dataclass
class TrainResult:
    folder: Path
    iterations: int
    last_loss: float
    heldout_rect_accuracy: float | None
    baseline_rect_accuracy: float | None


def train(config: TrainConfig, out: str | Path, *, resume: bool = False, device: str = "auto",
          changes: dict | None = None,
          on_iteration: Callable[[int, int, float], None] | None = None) -> TrainResult:
    """Train (or, with ``resume``, continue) the run in ``out``; see the module docstring.

    ``changes``: on resume, the options given again (only :data:`RESUMABLE` ones may differ from the
    saved settings). ``on_iteration(done, total, loss)`` is called after every iteration.
    """
    out = Path(out)
    dev = pick_device(device)
    if prepare_folder(out, resume):
        recorded = read_config(out)
        config = resumed_config(recorded.train, changes or {}, out / CONFIG_FILE)
        run = load_run(out, dev)
        model, split, start = run.model, run.split, run.iteration
        refs = list_images(config.data, config.fmt)
        optimizer, plan = make_optimizer(model, recorded.plan)
        optimizer.load_state_dict(run.checkpoint["optimizer"])
        torch.set_rng_state(run.checkpoint["torch_rng"])
        if run.checkpoint["cuda_rng"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(run.checkpoint["cuda_rng"])
        log = MetricsLog(out / METRICS_FILE, keep_until=start)
    else:
        if config.model not in OPTIMIZERS:
            raise JacquardError(f"unknown model {config.model!r}; choose from {', '.join(OPTIMIZERS)}")
        refs = list_images(config.data, config.fmt)
        split = make_split(refs, config.split, config.folds, config.fold, config.seed)
        fitted = label_options(config, split.select(refs, "train"))
        torch.manual_seed(config.seed)
        model = build_model(config.model, config.input_kind, config.size, **fitted)
        if config.pretrained:
            if config.model != "alexnet":
                raise JacquardError("--pretrained loads torchvision AlexNet weights: use --model alexnet")
            from jacquard.learn.alexnet import load_pretrained_alexnet

            load_pretrained_alexnet(model, config.pretrained)
        model.to(dev)
        optimizer, plan = make_optimizer(model)
        start = 0
        out.mkdir(parents=True, exist_ok=True)
        split.save(out / SPLIT_FILE)
        log = MetricsLog(out / METRICS_FILE)
    # Training and its held-out figures use the width map's own openings; the calibrated scale is
    # set again when training ends (a resumed run ends as the same run trained straight would).
    model.options.pop("opening_scale", None)
    write_run_config(out, config, model, plan)  # on resume: the iterations may have grown

    train_set = dataset_of(split.select(refs, "train"), model, config.depth, make_augment(config),
                           config.seed)
    test_set = dataset_of(split.select(refs, "test"), model, config.depth)
    baseline = baseline_accuracy(test_set, config.eval_images, model_jaw_px(model))
    if start == 0:
        log.write({"iteration": 0, "baseline_rect_accuracy": baseline, "heldout_images":
                   min(config.eval_images, len(test_set)), "train_images": len(train_set)})
    loss_value, accuracy = math.nan, None
    model.train()
    for t in range(start, config.iterations):
        for group in optimizer.param_groups:
            group["lr"] = plan.lr_at(t, config.iterations)
        positions = batch_positions(t, config.batch, len(train_set), config.seed)
        batch = collate(load_samples(train_set, positions))
        batch.images = batch.images.to(dev)
        loss = model.loss(batch)
        loss_value = float(loss.detach())
        if not math.isfinite(loss_value):
            log.write({"iteration": t + 1, "loss": None, "error": f"non-finite loss {loss_value}"})
            raise TrainingError(f"{out}: the loss became {loss_value} at iteration {t + 1}; the run stopped "
                                f"and keeps its last good checkpoint (iteration {last_checkpoint(out)})")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        done = t + 1
        if done % config.log_every == 0 or done == config.iterations:
            log.write({"iteration": done, "loss": loss_value, "lr": optimizer.param_groups[0]["lr"]})
        if done % config.eval_interval == 0 or done == config.iterations:
            accuracy = heldout_accuracy(model, test_set, config.batch, dev, config.eval_images)
            log.write({"iteration": done, "heldout_rect_accuracy": accuracy,
                       "baseline_rect_accuracy": baseline})
        if done % config.checkpoint_interval == 0 or done == config.iterations:
            save_checkpoint(out, model, optimizer, done)
        if on_iteration:
            on_iteration(done, config.iterations, loss_value)
    if model.calibrates_opening:
        # The openings it writes, calibrated on the held-out images (the training ones if there are
        # none); config and checkpoint both carry the scale (load_run checks they agree).
        calibration = test_set if len(test_set) else train_set
        scale = calibrate_opening(model, calibration, config.batch, dev, config.eval_images)
        if scale is not None:
            model.options["opening_scale"] = scale
            accuracy = heldout_accuracy(model, test_set, config.batch, dev, config.eval_images)
            log.write({"iteration": config.iterations, "opening_scale": scale,
                       "heldout_rect_accuracy": accuracy, "baseline_rect_accuracy": baseline})
            write_run_config(out, config, model, plan)
            save_checkpoint(out, model, optimizer, config.iterations)
    from jacquard.learn.plots import plot_metrics

    plot_metrics(read_metrics(out / METRICS_FILE), out / CURVES_FILE, title=f"{model.name} on {config.data}")
    return TrainResult(out, config.iterations, loss_value, accuracy, baseline)


def write_run_config(out: Path, config: TrainConfig, model: GraspModel, plan: OptimizerPlan) -> None:
    write_text_atomic(out / CONFIG_FILE, json.dumps(
        {"version": RUN_VERSION, "train": config.to_dict(), "model": model.config(),
         "optimizer": asdict(plan)}, indent=1) + "\n")


def last_checkpoint(out: Path) -> int | str:
    path = out / CHECKPOINT_FILE
    if not path.is_file():
        return "none yet"
    return int(torch.load(path, map_location="cpu", weights_only=True)["iteration"])


# --- evaluating and predicting with a run ----------------------------------------------------------------


def evaluation_refs(run: Run, root: str | Path, fmt: str | None = None) -> tuple[list[ImageRef], bool]:
    """The images to evaluate a run on, and whether they are its held-out part: on the data it was
    trained on, only the split's test images; on other data, all of them."""
    fmt = fmt or run.config.fmt
    refs = list_images(root, fmt)
    same = fmt == run.config.fmt and Path(root).resolve() == Path(run.config.data).resolve()
    return (run.split.select(refs, "test"), True) if same else (refs, False)


def evaluate_run(run: Run, root: str | Path, fmt: str | None = None, metric: str = "both",
                 device: str = "auto", batch: int = 8, show_dir: str | Path | None = None,
                 progress: Callable[[str, int], None] | None = None):
    """:func:`jacquard.learn.evaluate.evaluate_predictions` of a run's top-1 predictions on ``root``
    (its held-out part when that is the data the run trained on); also returns whether it was."""
    from jacquard.learn.evaluate import EvalData, evaluate_predictions

    fmt = fmt or run.config.fmt
    refs, heldout = evaluation_refs(run, root, fmt)
    dev = pick_device(device)
    run.model.to(dev)
    step = (lambda n: progress("predict", n)) if progress else None
    predictions = predict_refs(run.model, refs, run.config.depth, batch, dev, step)
    return evaluate_predictions(EvalData(root, fmt), predictions, metric, show_dir, progress), heldout


def predict_file(run: Run, root: str | Path, out: str | Path, all_images: bool = False,
                 device: str = "auto", batch: int = 8,
                 progress: Callable[[int], None] | None = None) -> tuple[int, bool]:
    """Write a run's top-1 predictions on a Jacquard root in the peers' ``--jacquard-output`` format
    (at its 1024-px scale, which ``jacquard sgt`` reads); returns (images, whether held-out only)."""
    from jacquard.learn.evaluate import EvalData
    from jacquard.sgt.predictions import PEER_RESOLUTION, write_jacquard_output

    if all_images:
        refs, heldout = list_images(root, "jacquard"), False
    else:
        refs, heldout = evaluation_refs(run, root, "jacquard")
    dev = pick_device(device)
    run.model.to(dev)
    predictions = predict_refs(run.model, refs, run.config.depth, batch, dev, progress)
    data = EvalData(root, "jacquard")
    scaled = [Prediction(p.scene, p.grasp.resized(PEER_RESOLUTION / data.truth(p.scene).size[1]), p.index)
              for p in predictions]
    write_jacquard_output(scaled, out)
    return len(scaled), heldout
