"""Evaluation of top-1 predictions (rectangle metric, SGT) beside the mask baseline; no torch needed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from jacquard.errors import DataError
from jacquard.grasp import Grasp, angle_difference
from jacquard.learn.baseline import mask_baseline
from jacquard.learn.evaluate import EvalData, evaluate_predictions, paired
from jacquard.predictions import PEER_RESOLUTION, Prediction, write_jacquard_output

from .test_generate_sgt import run_cli, small_config


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    """Two built-in objects, two scenes each, 128 px, geometry only (scene files: SGT can run)."""
    from jacquard.generate import generate

    out = tmp_path_factory.mktemp("eval") / "data"
    generate("builtin:2", out, small_config(scenes_per_object=2))
    return out


def peer_file(data: EvalData, path: Path, shift: float = 0.0) -> Path:
    """A GG-CNN --jacquard-output file (1024-px scale) of each scene's first ground-truth rectangle."""
    preds = []
    for i, name in enumerate(data.names()):
        truth = data.truth(name)
        g = truth.grasps[0].translated(shift, shift).resized(PEER_RESOLUTION / truth.size[1])
        preds.append(Prediction(name, g, i))
    write_jacquard_output(preds, path)
    return path


def rotated_box(size: int, centre: tuple[float, float], length: float, width: float,
                deg: float) -> np.ndarray:
    ys, xs = np.mgrid[0:size, 0:size].astype(float)
    t = math.radians(deg)
    dx, dy = xs - centre[0], ys - centre[1]
    along = dx * math.cos(t) + dy * math.sin(t)
    across = -dx * math.sin(t) + dy * math.cos(t)
    return (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)


def test_paired_counts_and_the_exact_sign_test():
    ours = [True] * 10 + [False] * 2 + [True] * 5 + [False] * 3
    base = [False] * 10 + [True] * 2 + [True] * 5 + [False] * 3
    p = paired(ours, base)
    assert (p["both"], p["only_predictions"], p["only_baseline"], p["neither"]) == (5, 10, 2, 3)
    # 2 or fewer of 12 discordant pairs (either side) under a fair coin: 2 * 79 / 4096.
    assert p["p_value"] == pytest.approx(2 * (1 + 12 + 66) / 4096)
    assert paired(base, ours)["p_value"] == pytest.approx(p["p_value"])
    assert paired([True, False], [True, False])["p_value"] == 1.0
    assert paired([True] * 3, [False] * 3)["p_value"] == pytest.approx(0.25)
    with pytest.raises(ValueError):
        paired([True], [True, False])


def test_mask_baseline_closes_across_the_minor_axis_at_the_centroid():
    mask = rotated_box(128, (60.0, 70.0), 60.0, 20.0, 30.0)
    g = mask_baseline(mask)
    assert g is not None
    assert abs(g.x - 60.0) < 0.5 and abs(g.y - 70.0) < 0.5
    assert angle_difference(g.theta, 30.0 + 90.0) < 2.0  # across the long axis
    assert g.opening == pytest.approx(1.2 * 20.0, abs=1.5)
    assert g.jaw == pytest.approx(g.opening / 2)
    assert mask_baseline(np.zeros((8, 8), bool)) is None


def test_mask_baseline_spans_a_gap_between_two_parts():
    # Two bars side by side: the centroid is between them, the grasp spans both.
    mask = np.zeros((64, 64), bool)
    mask[10:54, 20:26] = True
    mask[10:54, 38:44] = True
    g = mask_baseline(mask)
    assert angle_difference(g.theta, 0.0) < 1.0
    assert g.opening == pytest.approx(1.2 * 24.0, abs=1.5)


def test_evaluation_of_a_gg_cnn_format_file(generated, tmp_path):
    data = EvalData(generated)
    truth_file = peer_file(data, tmp_path / "truth.txt")
    r = run_cli("evaluate", "--predictions", str(truth_file), "--data", str(generated), "--json",
                "--resolution-of-predictions", "1024", "--show", str(tmp_path / "show"))
    assert r.returncode == 0, r.stderr
    figures = json.loads(r.stdout)
    assert figures["images"] == 4
    assert figures["rect_accuracy"] == 1.0
    assert figures["sgt_trials"] == 4 and figures["sgt_accuracy"] is not None
    assert figures["baseline_rect_accuracy"] is not None and figures["baseline_sgt_accuracy"] is not None
    # The paired counts add up to the images and agree with both accuracies.
    rp = figures["rect_paired"]
    assert rp["both"] + rp["only_predictions"] + rp["only_baseline"] + rp["neither"] == 4
    assert rp["only_baseline"] == rp["neither"] == 0
    assert rp["both"] == round(4 * figures["baseline_rect_accuracy"])
    sp = figures["sgt_paired"]
    assert sum(sp[k] for k in ("both", "only_predictions", "only_baseline", "neither")) == 4
    assert sp["both"] + sp["only_predictions"] == round(4 * figures["sgt_accuracy"])
    assert sorted(p.name for p in (tmp_path / "show").iterdir()) == sorted(f"{n}.png" for n in data.names())

    shifted = peer_file(data, tmp_path / "shifted.txt", shift=40.0)
    r = run_cli("evaluate", "--predictions", str(shifted), "--data", str(generated), "--json",
                "--metric", "rect", "--resolution-of-predictions", "1024")
    assert r.returncode == 0, r.stderr
    figures = json.loads(r.stdout)
    assert figures["rect_accuracy"] == 0.0 and figures["sgt_accuracy"] is None
    # The baseline does not depend on the predictions.
    assert figures["baseline_rect_accuracy"] is not None

    # At 1024-px scale on a 128-px dataset without saying so: refused in one line, as jacquard sgt does.
    r = run_cli("evaluate", "--predictions", str(truth_file), "--data", str(generated))
    assert r.returncode == 1
    assert "--resolution-of-predictions" in r.stderr and "Traceback" not in r.stderr


def test_rescaled_predictions_equal_predictions_in_image_pixels(generated, tmp_path):
    """The file path (1024 px, 2 decimals) and in-memory predictions at 128 px agree image by image."""
    from jacquard.learn.evaluate import predictions_in_image_pixels
    from jacquard.predictions import read_prediction_file

    data = EvalData(generated)
    found = read_prediction_file(peer_file(data, tmp_path / "p.txt", shift=3.0))
    scaled = predictions_in_image_pixels(found, data, 1024)
    direct = [Prediction(n, data.truth(n).grasps[0].translated(3.0, 3.0), i)
              for i, n in enumerate(data.names())]
    for a, b in zip(scaled, direct, strict=True):
        assert a.scene == b.scene
        assert np.allclose(a.grasp.as_tuple(), b.grasp.as_tuple(), atol=0.01)
    a = evaluate_predictions(data, scaled, "rect").to_dict()
    b = evaluate_predictions(data, direct, "rect").to_dict()
    assert a["rect_correct"] == b["rect_correct"]


def test_unknown_scenes_are_left_out_and_listed(generated):
    data = EvalData(generated)
    name = data.names()[0]
    preds = [Prediction(name, data.truth(name).grasps[0], 0),
             Prediction("7_nosuchobject", Grasp(1, 1, 0, 5, 2), 1),
             Prediction(name, Grasp(0, 0, 0, 1, 1), 2)]  # a later prediction of a scene is not top-1
    e = evaluate_predictions(data, preds, "rect").to_dict()
    assert e["images"] == 1 and e["rect_accuracy"] == 1.0
    assert e["unknown_scenes"] == ["7_nosuchobject"]


def test_empty_or_missing_dataset_is_a_one_line_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no jacquard images"):
        EvalData(tmp_path / "empty")
    with pytest.raises(DataError, match="does not exist"):
        EvalData(tmp_path / "absent")


def test_real_samples_rect_only_with_the_baseline(samples_root, tmp_path):
    data = EvalData(samples_root)
    assert not data.has_scene_files
    preds = [Prediction(n, data.truth(n).grasps[0], i) for i, n in enumerate(data.names())]
    e = evaluate_predictions(data, preds, "both").to_dict()
    assert e["images"] == 48 and e["rect_accuracy"] == 1.0
    assert e["sgt_accuracy"] is None and e["baseline_sgt_accuracy"] is None
    # GG-CNN's metric gives the baseline about 80% on these images; the exact-polygon metric agrees.
    assert 0.7 <= e["baseline_rect_accuracy"] <= 0.9
    with pytest.raises(DataError, match="SGT needs a dataset generated by jacquard"):
        evaluate_predictions(data, preds[:1], "sgt")


def test_the_cli_and_file_evaluation_load_no_torch():
    import subprocess
    import sys

    code = "import sys, jacquard.cli, jacquard.learn.evaluate; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
