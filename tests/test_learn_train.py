"""Training runs end to end on tiny data: run folder, bit-identical resume, bad input, predict → sgt."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("jacquard.learn.models")
pytest.importorskip("jacquard.learn.data")

from jacquard.errors import DataError, JacquardError  # noqa: E402
from jacquard.learn import train as training  # noqa: E402
from jacquard.learn.train import TrainConfig, TrainingError, load_run, train  # noqa: E402

from .test_generate_sgt import run_cli, small_config  # noqa: E402

TINY = {"input_size": 64, "batch": 2, "folds": 2, "augment": False, "log_every": 1}


def config(root: Path, **kw) -> TrainConfig:
    return TrainConfig(data=str(root), **{**TINY, "input_kind": "rgbd", "iterations": 4, **kw})


@pytest.fixture(scope="module")
def geometry(tmp_path_factory) -> Path:
    """Three built-in objects, one scene each, 128 px, no render (depth and scene files)."""
    from jacquard.generate import generate

    out = tmp_path_factory.mktemp("train") / "data"
    generate("builtin:3", out, small_config())
    return out


@pytest.mark.slow
def test_run_folder_and_resume_is_bit_identical(tiny_dataset, tmp_path):
    cfg = config(tiny_dataset, checkpoint_every=2, augment=True)
    train(cfg, tmp_path / "straight", device="cpu")
    run = tmp_path / "run"
    train(replace(cfg, iterations=2), run, device="cpu")
    for name in ("config.json", "split.json", "checkpoint.pt", "metrics.jsonl", "curves.png"):
        assert (run / name).is_file(), name
    train(cfg, run, resume=True, device="cpu", changes={"iterations": 4})
    a, b = load_run(tmp_path / "straight"), load_run(run)
    assert b.iteration == 4
    assert a.model.options == b.model.options  # the opening calibration included, if any
    for key, value in a.model.state_dict().items():
        assert torch.equal(value, b.model.state_dict()[key]), key
    def losses(folder: Path) -> list[float]:
        return [r["loss"] for r in training.read_metrics(folder / "metrics.jsonl") if "loss" in r]

    assert losses(run) == losses(tmp_path / "straight") and len(losses(run)) == 4


def test_nothing_is_overwritten_and_resume_keeps_the_runs_settings(tiny_dataset, tmp_path):
    run = tmp_path / "run"
    train(config(tiny_dataset, iterations=2), run, device="cpu")
    before = (run / "checkpoint.pt").read_bytes()
    with pytest.raises(JacquardError, match="not empty"):
        train(config(tiny_dataset, iterations=2), run, device="cpu")
    with pytest.raises(JacquardError, match="input_kind: 'rgbd' → 'depth'"):
        train(config(tiny_dataset), run, resume=True, device="cpu", changes={"input_kind": "depth"})
    assert (run / "checkpoint.pt").read_bytes() == before


def test_a_checkpoint_of_another_model_or_input_kind_is_refused(tiny_dataset, tmp_path):
    train(config(tiny_dataset, iterations=1), tmp_path / "rgbd", device="cpu")
    train(config(tiny_dataset, iterations=1, input_kind="depth"), tmp_path / "depth", device="cpu")
    shutil.copy(tmp_path / "depth" / "checkpoint.pt", tmp_path / "rgbd" / "checkpoint.pt")
    with pytest.raises(DataError, match="checkpoint of another model"):
        load_run(tmp_path / "rgbd")
    r = run_cli("evaluate", "--checkpoint", str(tmp_path / "rgbd"), "--data", str(tiny_dataset))
    assert r.returncode == 1 and "checkpoint of another model" in r.stderr and "Traceback" not in r.stderr


def test_nan_loss_stops_in_one_line_and_keeps_the_last_good_checkpoint(tiny_dataset, tmp_path, monkeypatch):
    # A learning rate that makes the weights overflow: the loss turns non-finite after a few steps.
    monkeypatch.setitem(training.OPTIMIZERS, "grconv", training.OptimizerPlan("sgd", 1e30))
    run = tmp_path / "run"
    with pytest.raises(TrainingError, match="the loss became") as info:
        train(config(tiny_dataset, iterations=50, checkpoint_every=1), run, device="cpu")
    assert "\n" not in str(info.value)
    kept = load_run(run)
    assert all(torch.isfinite(v).all() for v in kept.model.state_dict().values() if v.is_floating_point())


def test_an_empty_fold_or_empty_dataset_is_a_one_line_error(tiny_dataset, tmp_path):
    r = run_cli("train", "--data", str(tiny_dataset), "--folds", "5", "--out", str(tmp_path / "r"),
                "--iterations", "1", "--input-size", "64", "--device", "cpu")
    assert r.returncode == 1 and "folds" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "r" / "checkpoint.pt").exists()
    (tmp_path / "empty").mkdir()
    r = run_cli("train", "--data", str(tmp_path / "empty"), "--out", str(tmp_path / "r2"), "--device", "cpu")
    assert r.returncode == 1 and "Traceback" not in r.stderr


@pytest.mark.slow
def test_predict_then_jacquard_sgt_round_trip(geometry, tmp_path):
    run, preds = tmp_path / "run", tmp_path / "pred.txt"
    r = run_cli("train", "--data", str(geometry), "--input", "depth", "--input-size", "64", "--folds", "3",
                "--iterations", "3", "--batch", "2", "--no-augment", "--out", str(run), "--device", "cpu")
    assert r.returncode == 0, r.stderr
    r = run_cli("predict", "--checkpoint", str(run), "--data", str(geometry), "--out", str(preds),
                "--device", "cpu")
    assert r.returncode == 0, r.stderr
    heldout = json.loads((run / "split.json").read_text())["test"]
    assert preds.read_text().split("\n")[0::2][:-1] == heldout  # names in the peers' alternating lines
    r = run_cli("sgt", "--dataset", str(geometry), "--predictions", str(preds), "--resolution-of-predictions",
                "1024", "--json")
    assert r.returncode == 0, r.stderr
    sgt = json.loads(r.stdout)
    assert sgt["trials"] == len(heldout) and sgt["unjudged"] == 0
    # The run evaluated directly and its written predictions evaluated as a file agree.
    direct = run_cli("evaluate", "--checkpoint", str(run), "--data", str(geometry), "--json",
                     "--device", "cpu")
    from_file = run_cli("evaluate", "--predictions", str(preds), "--data", str(geometry), "--json",
                        "--resolution-of-predictions", "1024")
    a, b = json.loads(direct.stdout), json.loads(from_file.stdout)
    assert a["images"] == b["images"] == len(heldout)
    assert a["rect_correct"] == b["rect_correct"]
    assert a["sgt_accuracy"] == b["sgt_accuracy"] == sgt["success_rate"]
    assert a["baseline_sgt_accuracy"] is not None
    # The run writes the jaw its labels were tried with (the 2 cm first pass), not half the opening:
    # every prediction's jaw is the one the run learnt from its training labels.
    saved = load_run(run)
    jaw = saved.model.options["jaw"] * 128  # a fraction of the input: in the dataset's 128 px
    written = [float(line.split(";")[4]) for line in preds.read_text().split("\n")[1::2] if line]
    assert written and all(w == pytest.approx(jaw * 1024 / 128, abs=0.01) for w in written)
    from jacquard.formats.jacquard import JacquardDataset

    pads = [g.jaw for s in JacquardDataset(geometry) for g in [s.grasps[0]]]
    assert min(pads) * 0.8 < jaw < max(pads) * 1.2


def test_crossval_two_folds_reports_mean_and_std(tiny_dataset, tmp_path):
    out = tmp_path / "cv"
    r = run_cli("crossval", "--data", str(tiny_dataset), "--folds", "2", "--iterations", "2", "--batch", "2",
                "--input-size", "64", "--no-augment", "--metric", "rect", "--out", str(out), "--json",
                "--device", "cpu")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    assert [f["fold"] for f in result["folds"]] == [0, 1]
    assert sum(f["images"] for f in result["folds"]) == 3  # every image held out exactly once
    assert result["summary"]["rect_accuracy"]["folds"] == 2
    assert result["summary"]["baseline_rect_accuracy"]["mean"] is not None
    pooled = result["summary"]["rect_paired"]
    assert sum(pooled[k] for k in ("both", "only_predictions", "only_baseline", "neither")) == 3
    assert pooled["only_baseline"] == sum(f["rect_paired"]["only_baseline"] for f in result["folds"])
    assert (out / "fold-1" / "checkpoint.pt").is_file() and (out / "crossval.json").is_file()


def test_calibrate_opening_is_the_median_label_to_prediction_ratio(tiny_dataset, monkeypatch):
    """Predictions at half (and a third of) their labels' opening, each still matching its label:
    the scale is the median of label / prediction; none matches: no scale."""
    from jacquard.grasp import Grasp

    model = training.build_model("grconv", "rgbd", 64)
    dataset = training.dataset_of(training.list_images(tiny_dataset, "jacquard"), model, "perfect")
    samples = [dataset[i] for i in range(3)]

    def fake(factors):
        def predict(model, dataset, indices, batch, device):
            return [(s, replace(Grasp(*s.grasps[0]), opening=s.grasps[0][3] * f))
                    for s, f in zip(samples, factors, strict=False)]
        return predict

    monkeypatch.setattr(training, "predict_samples", fake([0.5, 0.5, 0.75]))
    assert training.calibrate_opening(model, dataset, 2, torch.device("cpu"), 3) == pytest.approx(2.0)
    monkeypatch.setattr(training, "predict_samples",
                        lambda *a: [(s, Grasp(*s.grasps[0]).translated(500.0, 500.0)) for s in samples])
    assert training.calibrate_opening(model, dataset, 2, torch.device("cpu"), 3) is None


def test_a_run_ends_calibrated_and_writes_scaled_openings(tiny_dataset, tmp_path, monkeypatch):
    """The scale found when training ends is in the config and the checkpoint; predictions' openings
    are the map's times the scale; a resumed run trains without it and ends calibrated again."""
    monkeypatch.setattr(training, "calibrate_opening", lambda *a: 1.7)
    run = tmp_path / "run"
    train(config(tiny_dataset, iterations=2), run, device="cpu")
    loaded = load_run(run)
    assert loaded.model.options["opening_scale"] == 1.7
    assert json.loads((run / "config.json").read_text())["model"]["options"]["opening_scale"] == 1.7
    images = torch.stack([training.dataset_of(training.list_images(tiny_dataset, "jacquard"), loaded.model,
                                              "perfect")[0].image])
    scaled = loaded.model.predict(images)[0]
    loaded.model.options.pop("opening_scale")
    raw = loaded.model.predict(images)[0]
    assert scaled.opening == pytest.approx(1.7 * raw.opening) and (scaled.x, scaled.y) == (raw.x, raw.y)
    monkeypatch.setattr(training, "calibrate_opening", lambda *a: 1.3)
    train(config(tiny_dataset, iterations=3), run, resume=True, device="cpu", changes={"iterations": 3})
    assert load_run(run).model.options["opening_scale"] == 1.3 and load_run(run).iteration == 3


def test_threads_option_sets_torchs_thread_count_and_a_bad_count_is_refused(tiny_dataset, tmp_path):
    """``--threads 1`` is what lets two runs share a machine without slowing each other several times
    over: the command runs torch on that many threads (in-process, so the count can be read back)."""
    from typer.testing import CliRunner

    from jacquard.cli import app
    from jacquard.learn.device import use_threads

    before = torch.get_num_threads()
    runner = CliRunner()
    try:
        torch.set_num_threads(2)
        r = runner.invoke(app, ["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "r"),
                                "--folds", "2", "--input-size", "64", "--batch", "2", "--iterations", "2",
                                "--no-augment", "--device", "cpu", "--threads", "1"])
        assert r.exit_code == 0, r.output
        assert torch.get_num_threads() == 1
        torch.set_num_threads(2)
        r = runner.invoke(app, ["evaluate", "--data", str(tiny_dataset), "--checkpoint", str(tmp_path / "r"),
                                "--metric", "rect", "--json", "--device", "cpu", "--threads", "1"])
        assert r.exit_code == 0, r.output
        assert torch.get_num_threads() == 1
        torch.set_num_threads(2)
        use_threads(0)  # 0 leaves torch's own setting alone
        assert torch.get_num_threads() == 2
        r = runner.invoke(app, ["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "r2"),
                                "--threads", "-1"])
        assert r.exit_code == 2 and not (tmp_path / "r2").exists()
        with pytest.raises(JacquardError, match="--threads -1"):
            use_threads(-1)
    finally:
        torch.set_num_threads(before)


def test_a_resumed_run_keeps_the_optimiser_plan_it_recorded(tiny_dataset, tmp_path):
    """A run started under another plan than today's :data:`OPTIMIZERS` (an older release's learning
    rates) goes on with its own when resumed, so that extending it does not switch schedules."""
    run = tmp_path / "run"
    train(config(tiny_dataset, iterations=2), run, device="cpu")
    recorded = json.loads((run / "config.json").read_text())
    assert recorded["optimizer"] == {**training.asdict(training.OPTIMIZERS["grconv"])}
    older = {"kind": "adam", "lr": 0.002, "momentum": 0.0, "weight_decay": 0.0, "late_lr": None,
             "late_from": 1.0}
    (run / "config.json").write_text(json.dumps({**recorded, "optimizer": older}))
    train(config(tiny_dataset, iterations=2), run, resume=True, device="cpu", changes={"iterations": 4})
    lrs = {r["iteration"]: r["lr"] for r in training.read_metrics(run / "metrics.jsonl") if "lr" in r}
    assert lrs[3] == lrs[4] == 0.002
    assert json.loads((run / "config.json").read_text())["optimizer"] == older
    # A fresh run of four follows today's plan.
    train(config(tiny_dataset, iterations=4), tmp_path / "fresh", device="cpu")
    plan = training.OPTIMIZERS["grconv"]
    fresh = {r["iteration"]: r["lr"] for r in training.read_metrics(tmp_path / "fresh" / "metrics.jsonl")
             if "lr" in r}
    assert [fresh[i] for i in (1, 2, 3, 4)] == [plan.lr_at(t, 4) for t in range(4)]
    assert fresh[4] == fresh[1] / 10  # grconv's last quarter runs at a tenth of the rate
