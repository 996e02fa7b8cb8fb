"""SGT reports what it could not judge apart from grasp outcomes, and refuses predictions at another scale."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.errors import DataError, SceneRebuildError, UnknownSceneError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate
from jacquard.sgt.judge import load_scene
from jacquard.sgt.predictions import Prediction
from jacquard.sgt.report import evaluate_sgt

RES = 128


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "300"}
    return subprocess.run([sys.executable, "-m", "jacquard.cli", *args], capture_output=True, text=True,
                          env=env)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """Two built-in objects, one scene each, geometry only."""
    out = tmp_path_factory.mktemp("unjudged") / "data"
    config = GenerateConfig(resolution=RES, scenes_per_object=1, seed=0, render={"enabled": False},
                            annotation=AnnotationConfig(sampler=SamplerConfig(candidates=60)))
    summary = generate("builtin:2", out, config, workers=1)
    assert summary.ok == 2, [s.error for s in summary.scenes]
    return out


def labels(root: Path) -> list[Prediction]:
    out: list[Prediction] = []
    for s in JacquardDataset(root):
        out += [Prediction(s.name, g, len(out) + i) for i, g in enumerate(s.grasps)]
    return out


def write_csv(preds: list[Prediction], path: Path) -> Path:
    rows = ["scene,x,y,theta,opening,jaw"] + [f"{p.scene},{','.join(repr(v) for v in p.grasp.as_tuple())}"
                                               for p in preds]
    path.write_text("\n".join(rows) + "\n")
    return path


def store_entry(root: Path, scene: str) -> Path:
    return root / JacquardDataset(root).scene(scene).scene_info["object"]["store"]["path"]


def test_unjudged_scenes_are_reported_apart_never_in_the_success_rate_and_exit_2(dataset, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(dataset, root)
    first, second = (s.name for s in JacquardDataset(root))
    shutil.rmtree(store_entry(root, second))  # the dataset was copied without that object
    preds = labels(root)
    n_first = sum(p.scene == first for p in preds)
    n_second = len(preds) - n_first
    preds.append(Prediction("0_nosuchobject", preds[0].grasp, len(preds)))
    out = tmp_path / "outcomes.csv"
    r = run_cli("sgt", "--dataset", str(root), "--predictions", str(write_csv(preds, tmp_path / "p.csv")),
                "--json", "--out", str(out))
    assert r.returncode == 2, r.stdout + r.stderr
    report = json.loads(r.stdout)
    assert (report["trials"], report["successes"], report["success_rate"]) == (n_first, n_first, 1.0)
    assert report["unjudged"] == n_second + 1
    assert report["unjudged_reasons"] == {"scene_not_rebuilt": n_second, "unknown_scene": 1}
    assert sorted(report["unjudged_scenes"]) == sorted([second, "0_nosuchobject"])
    assert "object store entry is missing" in report["unjudged_scenes"][second]
    assert "warning:" in r.stderr
    assert f"{n_second + 1} predictions on 2 scenes could not be judged" in r.stderr
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert len(rows) == len(preds)
    unjudged = [row for row in rows if row["judged"] == "0"]
    assert len(unjudged) == n_second + 1 and all(row["success"] == "" for row in unjudged)
    assert all(row["judged"] == "1" and row["success"] == "1" for row in rows if row["scene"] == first)

    # Without the unjudged ones: the same rate, exit 0.
    r = run_cli("sgt", "--dataset", str(root), "--json", "--predictions",
                str(write_csv([p for p in preds if p.scene == first], tmp_path / "q.csv")))
    assert r.returncode == 0 and json.loads(r.stdout)["success_rate"] == 1.0


def test_error_types_not_messages_decide_why_a_scene_is_unjudged(dataset, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(dataset, root)
    first, second = (s.name for s in JacquardDataset(root))
    hulls = store_entry(root, second) / "hulls.npy"
    data = bytearray(hulls.read_bytes())
    data[-1] ^= 1  # one bit of one hull coordinate
    hulls.write_bytes(bytes(data))
    ds = JacquardDataset(root)
    with pytest.raises(UnknownSceneError):
        load_scene(root, ds.scene("0_missing"))  # the word "missing" in a message no longer decides anything
    with pytest.raises(SceneRebuildError, match="damaged"):
        load_scene(root, ds.scene(second))
    assert issubclass(UnknownSceneError, DataError) and issubclass(SceneRebuildError, DataError)
    loaded = load_scene(root, ds.scene(first))
    assert loaded.obj.name in first and loaded.depth.shape == (RES, RES)
    g = ds.scene(first).grasps[0]
    report = evaluate_sgt(root, [Prediction(first, g, 0), Prediction(second, g, 1)])
    assert (report.trials, report.unjudged, report.success_rate) == (1, 1, 1.0)
    assert report.outcomes[1].reason == "scene_not_rebuilt"


def test_predictions_at_another_resolution_are_refused_or_rescaled_when_told(dataset, tmp_path):
    preds = labels(dataset)
    peers = tmp_path / "peers.txt"  # the format of GG-CNN's --jacquard-output (1024-px), full precision
    lines = [f"{p.scene}\n{';'.join(repr(v) for v in p.grasp.resized(1024 / RES).as_tuple())}\n"
             for p in preds]
    peers.write_text("".join(lines))
    r = run_cli("sgt", "--dataset", str(dataset), "--predictions", str(peers), "--json")
    assert r.returncode == 1 and "--resolution-of-predictions" in r.stderr and str(peers) in r.stderr
    assert r.stdout == ""  # refused before any trial
    r = run_cli("sgt", "--dataset", str(dataset), "--predictions", str(peers), "--json",
                "--resolution-of-predictions", "1024")
    assert r.returncode == 0, r.stderr
    rescaled = json.loads(r.stdout)
    assert rescaled["trials"] == len(preds) and rescaled["unjudged"] == 0
    assert rescaled["success_rate"] == 1.0  # ×8 and back is exact: every label succeeds again

    # In the dataset's own pixels (CSV), no option is needed; told another size, they are rescaled.
    report = evaluate_sgt(dataset, preds)
    assert report.success_rate == 1.0
    doubled = [Prediction(p.scene, p.grasp.resized(2.0), p.index) for p in preds]
    again = evaluate_sgt(dataset, doubled, resolution=2 * RES)
    # (x + ½)·2 − ½ and back rounds in the last bit: the same outcomes, lifts equal to a micron.
    assert [(o.success, o.reason) for o in again.outcomes] == [(o.success, o.reason) for o in report.outcomes]
    assert [o.lift for o in again.outcomes] == pytest.approx([o.lift for o in report.outcomes], abs=1e-6)
    with pytest.raises(DataError, match="1024 px"):
        evaluate_sgt(dataset, preds, assumed_resolution=1024, source="preds.txt")
