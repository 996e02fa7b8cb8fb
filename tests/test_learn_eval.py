"""Evaluation of top-1 predictions (rectangle metric, SGT) beside the mask baseline; no torch needed."""

from __future__ import annotations

import io
import json
import math
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jacquard.errors import DataError
from jacquard.grasp import Grasp, angle_difference
from jacquard.learn.baseline import mask_baseline
from jacquard.learn.evaluate import (
    DISAGREEMENT_KEYS,
    EvalData,
    disagreement,
    evaluate_predictions,
    paired,
    paired_difference,
    pooled_proportion,
    rect_sgt_gap,
    wilson_interval,
)
from jacquard.sgt.predictions import PEER_RESOLUTION, Prediction, write_jacquard_output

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


def test_paired_counts_of_numpy_flags_are_python_ints_and_the_sign_test_holds_past_63_pairs():
    """Flags from numpy arrays (a benchmark's or a notebook's) once gave numpy counts: ``2**n`` of a
    numpy int overflows to 0 past 63 discordant pairs, which made every p 1.0, and JSON refused them."""
    ours = np.array([True] * 50 + [False] * 20 + [True] * 30)
    base = np.array([False] * 50 + [True] * 20 + [True] * 30)
    p = paired(ours, base)
    assert all(type(p[k]) is int for k in ("both", "only_predictions", "only_baseline", "neither"))
    assert p == paired(ours.tolist(), base.tolist())
    assert p["p_value"] == pytest.approx(2 * sum(math.comb(70, i) for i in range(21)) / 2**70)
    assert p["p_value"] < 1e-3
    json.dumps(p)


def test_mask_baseline_closes_across_the_minor_axis_at_the_centroid():
    mask = rotated_box(128, (60.0, 70.0), 60.0, 20.0, 30.0)
    g = mask_baseline(mask)
    assert g is not None
    assert abs(g.x - 60.0) < 0.5 and abs(g.y - 70.0) < 0.5
    assert angle_difference(g.theta, 30.0 + 90.0) < 2.0  # across the long axis
    assert g.opening == pytest.approx(1.2 * 20.0, abs=1.5)
    assert g.jaw == pytest.approx(g.opening / 2)  # no pad given: GG-CNN's half the opening
    assert mask_baseline(mask, 7.5).jaw == 7.5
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
    # Every prediction is rect-correct: each SGT failure is a rect-correct one, no SGT success rect-wrong.
    fails = figures["rect_correct_sgt_failures"]
    assert fails["of"] == 4 and fails["count"] == 4 - sp["both"] - sp["only_predictions"]
    assert sum(fails["reasons"].values()) == fails["count"]
    assert figures["sgt_successes_rect_wrong"]["count"] == 0
    assert figures["baseline_rect_correct_sgt_failures"]["of"] == rp["both"]

    shifted = peer_file(data, tmp_path / "shifted.txt", shift=40.0)
    r = run_cli("evaluate", "--predictions", str(shifted), "--data", str(generated), "--json",
                "--metric", "rect", "--resolution-of-predictions", "1024")
    assert r.returncode == 0, r.stderr
    figures = json.loads(r.stdout)
    assert figures["rect_accuracy"] == 0.0 and figures["sgt_accuracy"] is None
    assert all(figures[k] is None for k in DISAGREEMENT_KEYS)  # no SGT: no disagreement either
    # The baseline does not depend on the predictions.
    assert figures["baseline_rect_accuracy"] is not None

    # At 1024-px scale on a 128-px dataset without saying so: refused in one line, as jacquard sgt does.
    r = run_cli("evaluate", "--predictions", str(truth_file), "--data", str(generated))
    assert r.returncode == 1
    assert "--resolution-of-predictions" in r.stderr and "Traceback" not in r.stderr


def test_the_baseline_asks_for_the_pad_the_labels_were_tried_with(generated):
    """On a Jacquard dataset the baseline's jaw is the first-pass 2 cm pad at its centre's depth, as a
    label position's first row writes it (not half its opening, a 5-7 cm pad on wide grasps)."""
    from jacquard.formats.jacquard import JacquardDataset, dataset_camera

    data = EvalData(generated)
    preds = [Prediction(n, data.truth(n).grasps[0], i) for i, n in enumerate(data.names())]
    evaluation = evaluate_predictions(data, preds, metric="rect")
    for r in evaluation.results:
        scene = JacquardDataset(generated).scene(r.name)
        z = float(scene.perfect_depth[round(r.baseline.y), round(r.baseline.x)])
        fx = dataset_camera(generated, 128).intrinsics.fx
        assert r.baseline.jaw == pytest.approx(0.02 * fx / z)
        assert r.baseline.jaw != pytest.approx(r.baseline.opening / 2)
        # and the labels' own first rows are that pad at their centres
        first = scene.grasps[0]
        z_label = float(scene.perfect_depth[round(first.y), round(first.x)])
        assert first.jaw == pytest.approx(0.02 * fx / z_label, rel=0.02)


def test_rescaled_predictions_equal_predictions_in_image_pixels(generated, tmp_path):
    """The file path (1024 px, 2 decimals) and in-memory predictions at 128 px agree image by image."""
    from jacquard.learn.evaluate import predictions_in_image_pixels
    from jacquard.sgt.predictions import read_prediction_file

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


def outcome(scene: str, success: bool, reason: str, judged: bool = True):
    """A report row: a prediction on ``scene`` and its outcome."""
    from jacquard.sgt.judge import GraspOutcome

    return Prediction(scene, Grasp(1, 1, 0, 5, 2), 0), GraspOutcome(success, reason, 0.0, judged)


def test_disagreement_counts_judged_trials_by_reason():
    rect = {"a": True, "b": True, "c": True, "d": True, "e": False, "f": False, "g": True, "h": False}
    outcomes = [outcome("a", False, "rejected_collision"), outcome("b", False, "dropped"),
                outcome("c", False, "rejected_collision"), outcome("d", True, "success"),
                outcome("e", True, "success"), outcome("f", False, "not_lifted"),
                outcome("g", False, "scene_not_rebuilt", judged=False),  # not a trial: in neither
                outcome("h", False, "unknown_scene", judged=False)]
    d = disagreement(rect, outcomes)
    assert d["rect_correct_sgt_failures"] == {"count": 3, "of": 4, "share": 0.75,
                                              "reasons": {"dropped": 1, "rejected_collision": 2}}
    assert d["sgt_successes_rect_wrong"] == {"count": 1, "of": 2, "share": 0.5}
    assert disagreement(rect, outcomes[6:]) == dict.fromkeys(d)  # nothing judged: not computed
    # Pooled over disjoint parts (folds): counts and reasons add up, the share is of the sums.
    other = disagreement({"x": True, "y": True},
                         [outcome("x", False, "dropped"), outcome("y", True, "success")])
    both = pooled_proportion([d["rect_correct_sgt_failures"], None, other["rect_correct_sgt_failures"]])
    assert both == {"count": 4, "of": 6, "share": 4 / 6, "reasons": {"dropped": 2, "rejected_collision": 2}}
    assert pooled_proportion([d["sgt_successes_rect_wrong"], other["sgt_successes_rect_wrong"]]) == {
        "count": 1, "of": 3, "share": 1 / 3}
    assert pooled_proportion([None, None]) is None


def test_rect_correct_predictions_that_fail_sgt_by_reason(generated):
    """Known cases on real trials: a rectangle narrowed to 0.4 of a label's opening is rect-correct
    (IoU 0.4) but the trial rejects it (the fingers open inside the object; which rejection is the
    trial's business); one with a tenth of the jaw is rect-wrong but the same trial as the label's;
    one 40 px off the object is wrong by both."""
    from rich.console import Console

    from jacquard.progress import print_evaluation

    data = EvalData(generated)
    names = data.names()
    first = {n: data.truth(n).grasps[0] for n in names}
    made = [replace(first[names[0]], opening=0.4 * first[names[0]].opening),
            replace(first[names[1]], opening=0.4 * first[names[1]].opening),
            replace(first[names[2]], jaw=0.1 * first[names[2]].jaw),
            first[names[3]].translated(40.0, 40.0)]
    preds = [Prediction(n, g, i) for i, (n, g) in enumerate(zip(names, made, strict=True))]
    e = evaluate_predictions(data, preds, "both")
    assert [r.correct for r in e.results] == [True, True, False, False]
    trial = {p.scene: o for p, o in e.sgt.rows()}
    rejected = [trial[n].reason for n in names[:2]]
    assert all(r.startswith("rejected_") for r in rejected), rejected
    assert not trial[names[3]].success
    figures = e.to_dict()
    assert figures["rect_correct_sgt_failures"] == {"count": 2, "of": 2, "share": 1.0,
                                                    "reasons": dict(sorted(Counter(rejected).items()))}
    converse = int(trial[names[2]].success)  # the label's own trial at the smallest jaw
    assert figures["sgt_successes_rect_wrong"] == {"count": converse, "of": converse,
                                                   "share": 1.0 if converse else None}
    # The baseline's, on its own rectangles: scene by scene from its results and trials.
    base_trial = {p.scene: o for p, o in e.baseline_sgt.rows()}
    right = [r.name for r in e.results if r.baseline_correct]
    failed = [base_trial[n].reason for n in right if not base_trial[n].success]
    base = figures["baseline_rect_correct_sgt_failures"]
    assert (base["count"], base["of"]) == (len(failed), len(right))
    assert base["reasons"] == {r: failed.count(r) for r in set(failed)}

    def table(figures: dict) -> dict[str, list[str]]:
        """The printed table's rows: first cell → the predictions' and the baseline's cells."""
        console = Console(record=True, width=250, file=io.StringIO())
        print_evaluation(console, Console(file=io.StringIO()), "t", figures)
        return {line.split("│")[1].strip(): [c.strip() for c in line.split("│")[2:4]]
                for line in console.export_text().splitlines() if line.count("│") > 3}

    rows = table(figures)
    # The gap on the same four images: two rect-correct SGT failures, ``converse`` the other way.
    gap = figures["rect_sgt_gap"]
    assert (gap["images"], gap["rect_only"], gap["sgt_only"]) == (4, 2, converse)
    assert gap["gap_points"] == pytest.approx(100 * (figures["rect_accuracy"] - figures["sgt_accuracy"]))
    low, high = gap["ci95_points"]
    assert low < gap["gap_points"] < high
    printed = f"{gap['gap_points']:.1f} ({low:.1f} to {high:.1f})"
    assert rows["rect − SGT, points (95% interval)"][0] == printed
    share = f"{base['share']:.2%}" if base["of"] else "n/a"
    assert rows["rect-correct, SGT fails"] == ["2 / 2 (100.00%)", f"{base['count']} / {base['of']} ({share})"]
    assert rows[rejected[0]][0] == f"{rejected.count(rejected[0])} ({rejected.count(rejected[0]) / 2:.2%})"
    assert "SGT succeeds, rect-wrong" in rows
    # Without SGT the figures are null and no row is printed.
    rect_only = evaluate_predictions(data, [Prediction(names[0], made[0], 0)], "rect").to_dict()
    assert all(rect_only[k] is None for k in DISAGREEMENT_KEYS)
    assert rect_only["rect_sgt_gap"] is None and rect_only["baseline_rect_sgt_gap"] is None
    assert not any("SGT fails" in k or "rect-wrong" in k for k in table(rect_only))


def test_crossval_pools_the_disagreements_over_folds():
    from jacquard.learn.crossval import summarise

    fold = {"rect_correct_sgt_failures": {"count": 1, "of": 4, "share": 0.25, "reasons": {"dropped": 1}},
            "sgt_successes_rect_wrong": {"count": 2, "of": 3, "share": 2 / 3},
            "baseline_rect_correct_sgt_failures": None, "baseline_sgt_successes_rect_wrong": None}
    s = summarise([fold, {**fold, "rect_correct_sgt_failures": {"count": 3, "of": 4, "share": 0.75,
                                                                 "reasons": {"dropped": 1, "slipped": 2}}}])
    assert s["rect_correct_sgt_failures"] == {"count": 4, "of": 8, "share": 0.5,
                                              "reasons": {"dropped": 2, "slipped": 2}}
    assert s["sgt_successes_rect_wrong"] == {"count": 4, "of": 6, "share": 4 / 6}
    assert s["baseline_rect_correct_sgt_failures"] is None
    # The gap's counts add over folds and its interval is that of the pooled table.
    gaps = [rect_sgt_gap([True, True, True, False], [True, False, True, False]),
            rect_sgt_gap([True, False, True], [False, True, True]), None]
    both = summarise([{**fold, "rect_sgt_gap": g} for g in gaps])["rect_sgt_gap"]
    assert both == rect_sgt_gap([True, True, True, False, True, False, True],
                                [True, False, True, False, False, True, True])
    assert (both["rect_only"], both["sgt_only"], both["images"]) == (2, 1, 7)
    assert summarise([fold])["rect_sgt_gap"] is None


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
    assert all(e[k] is None for k in DISAGREEMENT_KEYS)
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


def test_accuracies_by_the_judged_labels_opening():
    """Images split by whether the label each prediction is judged against opens beyond the gripper:
    rect and SGT per band, judged trials only; none unless both metrics ran."""
    from jacquard.learn.evaluate import Evaluation, ImageResult
    from jacquard.sgt.report import SGTReport

    g = Grasp(1, 1, 0, 5, 2)
    bands = {"a": False, "b": False, "c": False, "d": True, "e": True, "f": None}
    rect = {"a": True, "b": True, "c": False, "d": True, "e": True, "f": True}
    rows = [outcome("a", True, "success"), outcome("b", False, "dropped"), outcome("c", False, "not_lifted"),
            outcome("d", False, "rejected_empty"), outcome("e", True, "scene_not_rebuilt", judged=False),
            outcome("f", True, "success")]
    results = [ImageResult(n, g, rect[n], None, None, bands[n]) for n in bands]
    sgt = SGTReport([p for p, _ in rows], [o for _, o in rows])
    by = Evaluation(results, "both", sgt=sgt).to_dict()["by_label_opening"]
    assert by["within_gripper"] == {"images": 3, "rect_accuracy": 2 / 3, "sgt_accuracy": 1 / 3,
                                    "sgt_trials": 3}
    assert by["beyond_gripper"] == {"images": 2, "rect_accuracy": 1.0, "sgt_accuracy": 0.0, "sgt_trials": 1}
    assert Evaluation(results, "rect").to_dict()["by_label_opening"] is None
    unbanded = [ImageResult("f", g, True, None, None, None)]
    assert Evaluation(unbanded, "both", sgt=SGTReport([rows[5][0]], [rows[5][1]])).by_label_opening() is None


def test_the_judged_label_and_its_band_on_a_generated_dataset(generated):
    """Each scene predicted by its widest label: it is judged against that label (its own match), and
    its band is that label's written opening (scene.json) against the gripper's largest; the table
    prints the bands."""
    from rich.console import Console

    from jacquard.learn.evaluate import judged_label
    from jacquard.metrics import TruthSet
    from jacquard.progress import print_evaluation

    data = EvalData(generated)
    preds, expected = [], {}
    for i, name in enumerate(data.names()):
        openings, largest = data.label_openings_m(name)
        widest = int(np.argmax(openings))
        label = data.truth(name).grasps[widest]
        preds.append(Prediction(name, label, i))
        assert openings[judged_label(label, TruthSet(data.truth(name).grasps))] == openings[widest]
        expected[name] = openings[widest] > largest
    e = evaluate_predictions(data, preds, "both")
    assert {r.name: r.beyond_gripper for r in e.results} == expected
    figures = e.to_dict()
    by = figures["by_label_opening"]
    assert by["within_gripper"]["images"] + by["beyond_gripper"]["images"] == 4
    assert by["within_gripper"]["images"] == sum(not v for v in expected.values())
    # judged against the nearest label's centre when the prediction matches none
    truths = data.truth(data.names()[0]).grasps
    far = truths[0].translated(500.0, 0.0)
    nearest = min(range(len(truths)), key=lambda i: math.hypot(truths[i].x - far.x, truths[i].y - far.y))
    assert judged_label(far, TruthSet(truths)) == nearest
    assert judged_label(far, TruthSet([])) is None
    console = Console(record=True, width=250, file=io.StringIO())
    print_evaluation(console, Console(file=io.StringIO()), "t", figures)
    text = console.export_text()
    for key, label in (("within_gripper", "within"), ("beyond_gripper", "beyond")):
        assert (f"label opening {label} the gripper's" in text) == (by[key]["images"] > 0)
    assert EvalData(generated).label_openings_m(data.names()[0])[1] == pytest.approx(0.10)


def test_the_gap_interval_covers_the_true_gap_95_times_in_100():
    """Newcombe's paired interval on tables drawn like one evaluation (94 images, a detector 86% right
    by the rectangle metric and 76% by SGT, mostly on the same images) holds the true gap about as
    often as it says (95.3% of these 4,000 tables); it stays inside [−1, 1], matches the normal
    interval on many images, and keeps a width where every image agrees (the normal one: none)."""
    rng = np.random.default_rng(7)
    cells = np.array([0.73, 0.13, 0.03, 0.11])  # both, rect only, SGT only, neither
    truth = cells[1] - cells[2]
    tables = rng.multinomial(94, cells, size=4000)
    covered = 0
    for both, rect_only, sgt_only, neither in tables:
        gap, low, high = paired_difference(int(both), int(rect_only), int(sgt_only), int(neither))
        assert -1.0 <= low <= gap <= high <= 1.0
        assert gap == pytest.approx((rect_only - sgt_only) / 94)
        covered += low <= truth <= high
    assert 0.935 <= covered / len(tables) <= 0.965
    # Many images: Newcombe's interval and the normal one agree.
    gap, low, high = paired_difference(7300, 1300, 300, 1100)
    half = 1.96 * math.sqrt((1300 + 300) / 10000 - gap**2) / math.sqrt(10000)
    assert (low, high) == pytest.approx((gap - half, gap + half), abs=2e-4)
    # No items, and every item agreeing.
    assert paired_difference(0, 0, 0, 0) == (0.0, -1.0, 1.0)
    gap, low, high = paired_difference(90, 0, 0, 4)
    assert gap == 0.0 and -0.06 < low < 0.0 < high < 0.06
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    g = rect_sgt_gap([True] * 5 + [False], [True, False, True, True, True, False])
    assert (g["rect_only"], g["sgt_only"], g["images"]) == (1, 0, 6)
    assert g["gap_points"] == pytest.approx(100 / 6) and g["p_value"] == 1.0
