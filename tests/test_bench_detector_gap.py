"""The detector-gap benchmark pools disjoint parts (the old and the new meshes) into the figures one
evaluation of all their scenes gives, so each scene is judged once."""

import sys
from pathlib import Path

import numpy as np
import pytest

from jacquard.learn.evaluate import proportion, rect_sgt_gap

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_detector_gap  # benchmarks/ is a script folder, not a package


def figures(rect: np.ndarray, sgt: np.ndarray, base_rect: np.ndarray, base_sgt: np.ndarray,
            beyond: np.ndarray) -> dict:
    """What Evaluation.to_dict() holds of these per-image verdicts (the keys the benchmark reads)."""
    bands = {}
    for key, mask in (("within_gripper", ~beyond), ("beyond_gripper", beyond)):
        bands[key] = {"images": int(mask.sum()), "rect_accuracy": float(rect[mask].mean()),
                      "sgt_accuracy": float(sgt[mask].mean()), "sgt_trials": int(mask.sum())}
    return {"images": len(rect), "rect_correct": int(rect.sum()), "rect_accuracy": float(rect.mean()),
            "sgt_accuracy": float(sgt.mean()), "baseline_images": len(rect),
            "baseline_rect_accuracy": float(base_rect.mean()),
            "baseline_sgt_accuracy": float(base_sgt.mean()),
            "rect_sgt_gap": rect_sgt_gap(rect, sgt),
            "baseline_rect_sgt_gap": rect_sgt_gap(base_rect, base_sgt),
            "rect_correct_sgt_failures": proportion(int((rect & ~sgt).sum()), int(rect.sum()),
                                                    {"not_lifted": int((rect & ~sgt).sum())}),
            "by_label_opening": bands}


def test_two_parts_pool_to_the_figures_of_their_union():
    rng = np.random.default_rng(3)
    n = 189
    verdicts = [rng.random(n) < p for p in (0.88, 0.79, 0.81, 0.65)]
    verdicts[1] &= verdicts[0] | (rng.random(n) < 0.1)  # SGT mostly agrees where rect is right
    beyond = rng.random(n) < 0.5
    split = 105  # old 27 then new 22
    old = figures(*(v[:split] for v in verdicts), beyond[:split])
    new = figures(*(v[split:] for v in verdicts), beyond[split:])
    whole = figures(*verdicts, beyond)
    pooled = bench_detector_gap.pool([old, new])
    for key in ("images", "rect_accuracy", "sgt_accuracy", "baseline_rect_accuracy", "baseline_sgt_accuracy"):
        assert pooled[key] == pytest.approx(whole[key]), key
    for key in ("rect_sgt_gap", "baseline_rect_sgt_gap"):
        assert pooled[key]["gap_points"] == pytest.approx(whole[key]["gap_points"])
        assert pooled[key]["ci95_points"] == pytest.approx(whole[key]["ci95_points"])
    assert pooled["rect_correct_sgt_failures"] == whole["rect_correct_sgt_failures"]
    for key in bench_detector_gap.OPENINGS:
        band, want = pooled["by_label_opening"][key], whole["by_label_opening"][key]
        for figure in ("images", "rect_accuracy", "sgt_accuracy"):
            assert band[figure] == pytest.approx(want[figure]), (key, figure)
