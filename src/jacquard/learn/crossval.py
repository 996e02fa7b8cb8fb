"""k-fold cross-validation: one training per fold, each evaluated on its held-out fold, then the mean
and standard deviation of every accuracy across folds (as the Jacquard paper's Table II reports).

Each fold is a run folder of its own, ``OUT/fold-<i>``, and ``OUT/crossval.json`` holds the per-fold
figures and the summary. With ``resume``, finished folds are evaluated again without training and
unfinished ones continue from their checkpoints.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from jacquard.errors import JacquardError
from jacquard.io import write_text_atomic
from jacquard.learn.evaluate import DISAGREEMENT_KEYS, pooled, pooled_gap, pooled_proportion
from jacquard.learn.train import CONFIG_FILE, TrainConfig, load_run, read_config, train

ACCURACIES = ("rect_accuracy", "baseline_rect_accuracy", "sgt_accuracy", "baseline_sgt_accuracy")
SUMMARY_FILE = "crossval.json"


@dataclass
class CrossvalResult:
    folds: list[dict]  # each fold's Evaluation.to_dict()
    summary: dict  # accuracy → {"mean", "std", "folds"} (None where no fold computed it)

    def to_dict(self) -> dict:
        return {"folds": self.folds, "summary": self.summary}


def summarise(per_fold: list[dict]) -> dict:
    """Mean and sample standard deviation (0 for one fold) of each accuracy over the folds having it,
    and the paired comparisons with the baseline, the two metrics' disagreements and their gap pooled
    over the folds (their images are disjoint)."""
    out: dict = {}
    for key in ACCURACIES:
        values = [f[key] for f in per_fold if f.get(key) is not None]
        out[key] = {"mean": statistics.fmean(values) if values else None,
                    "std": statistics.stdev(values) if len(values) > 1 else (0.0 if values else None),
                    "folds": len(values)}
    for key in ("rect_paired", "sgt_paired"):
        out[key] = pooled([f.get(key) for f in per_fold])
    for key in DISAGREEMENT_KEYS:
        out[key] = pooled_proportion([f.get(key) for f in per_fold])
    for key in ("rect_sgt_gap", "baseline_rect_sgt_gap"):
        out[key] = pooled_gap([f.get(key) for f in per_fold])
    return out


def fold_finished(folder: Path) -> bool:
    if not (folder / CONFIG_FILE).is_file():
        return False
    try:
        config = read_config(folder).train
        return load_run(folder).iteration >= config.iterations
    except JacquardError:
        return False


def crossval(config: TrainConfig, out: str | Path, *, resume: bool = False, device: str = "auto",
             metric: str = "both",
             on_fold: Callable[[int, int], None] | None = None,
             on_iteration: Callable[[int, int, float], None] | None = None) -> CrossvalResult:
    """Train and evaluate every fold of ``config.folds`` into ``out``; see the module docstring."""
    from jacquard.learn.train import evaluate_run

    out = Path(out)
    if not resume and out.exists() and any(out.iterdir()):
        raise JacquardError(f"{out}: the folder is not empty; give another --out, or --resume to continue")
    per_fold = []
    for fold in range(config.folds):
        if on_fold:
            on_fold(fold, config.folds)
        folder = out / f"fold-{fold}"
        fold_config = replace(config, fold=fold)
        if not fold_finished(folder):
            again = resume and (folder / CONFIG_FILE).is_file()
            train(fold_config, folder, resume=again, device=device, on_iteration=on_iteration,
                  changes={"iterations": config.iterations} if again else None)
        evaluation, _ = evaluate_run(load_run(folder), config.data, config.fmt, metric, device, config.batch)
        per_fold.append({"fold": fold, **evaluation.to_dict()})
        write_text_atomic(out / SUMMARY_FILE, json.dumps(
            CrossvalResult(per_fold, summarise(per_fold)).to_dict(), indent=1) + "\n")
    return CrossvalResult(per_fold, summarise(per_fold))
