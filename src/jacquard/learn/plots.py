"""Training curves: loss and held-out rectangle accuracy against iterations, beside the mask baseline."""

from __future__ import annotations

from pathlib import Path

from jacquard.io import atomic_path


def plot_metrics(records: list[dict], out: str | Path, title: str = "") -> Path:
    """Write a PNG of a run's ``metrics.jsonl`` records (matplotlib's Agg backend: no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    losses = [(r["iteration"], r["loss"]) for r in records if r.get("loss") is not None]
    accuracy = [(r["iteration"], r["heldout_rect_accuracy"]) for r in records
                if r.get("heldout_rect_accuracy") is not None]
    baseline = next((r["baseline_rect_accuracy"] for r in records if r.get("baseline_rect_accuracy")
                     is not None), None)
    fig, left = plt.subplots(figsize=(7, 4), dpi=100)
    if losses:
        left.plot(*zip(*losses, strict=True), color="tab:blue", label="training loss")
        if min(v for _, v in losses) > 0:
            left.set_yscale("log")
    left.set_xlabel("iteration")
    left.set_ylabel("loss", color="tab:blue")
    right = left.twinx()
    right.set_ylim(0, 1)
    right.set_ylabel("held-out rectangle accuracy", color="tab:green")
    if accuracy:
        right.plot(*zip(*accuracy, strict=True), "o-", color="tab:green", label="held-out accuracy")
    if baseline is not None:
        right.axhline(baseline, color="tab:gray", linestyle="--", label=f"mask baseline {baseline:.0%}")
    handles = [h for ax in (left, right) for h in ax.get_legend_handles_labels()[0]]
    if handles:
        right.legend(handles=handles, loc="lower right", fontsize=8)
    left.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out
