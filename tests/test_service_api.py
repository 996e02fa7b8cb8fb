"""The service gives the same outcomes as ``jacquard sgt``; its endpoints answer in the contract's shapes."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from jacquard.errors import DataError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.learn.evaluate import EvalData, evaluate_predictions, predictions_in_image_pixels
from jacquard.service.app import create_app
from jacquard.service.db import SCHEMA_VERSION, StoredOutcome, SubmissionDB
from jacquard.service.settings import ServiceSettings
from jacquard.sgt.judge import SceneCache, judge_grasps, load_scene
from jacquard.sgt.predictions import read_prediction_file
from jacquard.sgt.report import sgt_file

from .service_helpers import LOOPBACK, csv_text, make_dataset, mixed_predictions, wait_until_done

SUMMARY_KEYS = {"id", "filename", "created", "status", "error", "predictions", "done", "trials", "successes",
                "success_rate", "rect_accuracy", "rect_images", "unjudged", "scenes"}


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("svc") / "data")


@pytest.fixture(scope="module")
def client(root, tmp_path_factory):
    db = tmp_path_factory.mktemp("db") / "jobs.sqlite"
    with TestClient(create_app(ServiceSettings(dataset=root, db=db, workers=1)), base_url=LOOPBACK) as c:
        yield c


def all_outcomes(client, sid: str, page: int) -> list[dict]:
    out, offset = [], 0
    while True:
        r = client.get(f"/api/v1/submissions/{sid}/outcomes", params={"offset": offset, "limit": page})
        assert r.status_code == 200, r.text
        body = r.json()
        out += body["outcomes"]
        offset += page
        if offset >= body["total"]:
            return out


def test_submission_gives_the_same_outcomes_as_jacquard_sgt(client, root, tmp_path):
    preds = mixed_predictions(root)
    path = tmp_path / "preds.csv"
    path.write_text(csv_text(preds))
    report = sgt_file(root, path)
    assert 0 < report.successes < report.trials and report.unjudged == 1  # both kinds of outcome
    r = client.post("/api/v1/submissions", files={"file": ("preds.csv", path.read_bytes(), "text/csv")})
    assert r.status_code == 202, r.text
    assert r.json()["status"] == "queued" and r.json()["predictions"] == len(preds)
    summary = wait_until_done(client.get, r.json()["id"])
    assert summary["status"] == "done", summary
    assert (summary["trials"], summary["successes"], summary["unjudged"]) == (
        report.trials, report.successes, report.unjudged)
    assert summary["success_rate"] == report.success_rate
    served = all_outcomes(client, summary["id"], page=7)  # several pages
    assert [o["index"] for o in served] == list(range(len(preds)))
    for o, (prediction, expected) in zip(served, report.rows(), strict=True):
        assert o["scene"] == prediction.scene
        assert o["grasp"] == list(prediction.grasp.as_tuple())
        assert (o["judged"], o["reason"]) == (expected.judged, expected.reason)
        if expected.judged:
            assert (o["success"], o["lift"]) == (expected.success, expected.lift)  # bit for bit
        else:
            assert (o["success"], o["lift"]) == (None, None)
    # The rectangle accuracy is jacquard evaluate's, top-1 per scene.
    data = EvalData(root)
    found = read_prediction_file(path)
    known = [p for p in predictions_in_image_pixels(found, data) if p.scene in data]
    ev = evaluate_predictions(data, known, metric="rect")
    assert summary["rect_accuracy"] == ev.rect_accuracy and summary["rect_images"] == ev.images == 2
    by_scene = {s["scene"]: s for s in summary["scenes"]}
    assert {r.name: r.correct for r in ev.results} == {n: by_scene[n]["rect_correct"] for n in data.names()}
    assert by_scene["0_nosuchobject"]["rect_correct"] is None
    for name, s in by_scene.items():
        mine = [(p, o) for p, o in report.rows() if p.scene == name]
        assert (s["predictions"], s["done"], s["successes"]) == (len(mine), len(mine),
                                                                 sum(o.success for _, o in mine))


def test_trials_endpoint_matches_sgt_and_reuses_the_warm_scene(client, root, tmp_path):
    preds = [p for p in mixed_predictions(root, seed=1) if p.scene != "0_nosuchobject"]
    path = tmp_path / "p.csv"
    path.write_text(csv_text(preds))
    report = sgt_file(root, path)
    for name in {p.scene for p in preds}:
        mine = [(p, o) for p, o in report.rows() if p.scene == name]
        for start in range(0, len(mine), 50):
            chunk = mine[start:start + 50]
            r = client.post("/api/v1/trials", json={"scene": name, "grasps": [
                list(p.grasp.as_tuple()) for p, _ in chunk]})
            assert r.status_code == 200, r.text
            assert r.json()["scene"] == name
            assert r.json()["outcomes"] == [{"success": o.success, "reason": o.reason, "lift": o.lift}
                                            for _, o in chunk]


def test_scene_cache_keeps_scenes_and_gives_the_same_outcomes(root):
    ds = JacquardDataset(root)
    scene = next(iter(ds))
    cache = SceneCache(root, size=1)
    grasps = scene.grasps[:3]
    first = cache.judge(scene.name, grasps)
    again = cache.judge(scene.name, grasps)
    assert (cache.misses, cache.hits) == (1, 1)
    assert first == again == judge_grasps(load_scene(root, scene), grasps)
    assert all(o.success for o in first)
    other = next(s for s in ds if s.name != scene.name)
    cache.judge(other.name, grasps[:1])
    cache.judge(scene.name, grasps[:1])  # evicted (size 1): rebuilt
    assert cache.misses == 3
    unknown = cache.judge("0_nosuchobject", grasps[:2])
    assert [(o.judged, o.reason) for o in unknown] == [(False, "unknown_scene")] * 2


def test_endpoint_shapes_listing_and_paging(client, root):
    health = client.get("/api/v1/health").json()
    assert health == {"status": "ok", "scenes": 2, "hide_labels": False, "workers": 1}
    scene = next(iter(JacquardDataset(root)))
    text = "".join(f"{scene.name}\n{';'.join(repr(v) for v in g.as_tuple())}\n" for g in scene.grasps[:3])
    ids = []
    for i in range(2):
        r = client.post("/api/v1/submissions", files={"file": (f"out{i}.txt", text)},
                        data={"resolution": str(1024), "format": "jacquard"})
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    listed = client.get("/api/v1/submissions").json()["submissions"]
    assert [s["id"] for s in listed[:2]] == ids[::-1]  # newest first
    summary = wait_until_done(client.get, ids[1])
    assert set(summary) >= SUMMARY_KEYS and summary["filename"] == "out1.txt"
    assert summary["resolution"] == 1024 and summary["predictions"] == 3 and summary["done"] == 3
    # rescaled from 1024 px to the dataset's 96: the labels are no longer where they were
    assert summary["rect_accuracy"] == 0.0
    page = client.get(f"/api/v1/submissions/{ids[1]}/outcomes",
                      params={"offset": 1, "limit": 1, "scene": scene.name}).json()
    assert (page["total"], page["offset"], page["limit"], len(page["outcomes"])) == (3, 1, 1, 1)
    assert page["outcomes"][0]["index"] == 1
    big = client.get(f"/api/v1/submissions/{ids[1]}/outcomes", params={"limit": 10**6}).json()
    assert big["limit"] == 500 and len(big["outcomes"]) == 3  # clamped to the page size
    assert client.get("/api/v1/submissions/0123456789abcdef").status_code == 404


def test_store_keeps_one_outcome_per_prediction_and_refuses_a_newer_schema(tmp_path):
    store = SubmissionDB(tmp_path / "s.sqlite")
    assert store.journal_mode == "wal"
    store.add_submission("a" * 16, "f", "csv", None, [("0_x", (1.0, 2.0, 3.0, 4.0, 5.0))] * 3,
                         {"0_x": True}, 1.0, 1)
    assert store.unfinished() == ["a" * 16] and len(store.pending("a" * 16)) == 3
    first = [StoredOutcome(0, True, True, "success", 0.2), StoredOutcome(1, True, False, "slipped", 0.0)]
    assert store.add_outcomes("a" * 16, first) == 2
    again = [StoredOutcome(0, True, False, "other", 0.0),
             StoredOutcome(2, False, None, "unknown_scene", None)]
    assert store.add_outcomes("a" * 16, again) == 1  # index 0 kept its first outcome
    assert store.outcome_counts("a" * 16) == (3, 3)
    assert store.summary("a" * 16)["successes"] == 1 and store.finish_if_complete("a" * 16)
    assert store.unfinished() == []
    conn = sqlite3.connect(tmp_path / "s.sqlite")
    with pytest.raises(sqlite3.IntegrityError):  # the key itself forbids a second outcome
        conn.execute("INSERT INTO outcomes VALUES (?, 0, 1, 1, 'success', 0.1, NULL)", ("a" * 16,))
    conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    conn.commit()
    conn.close()
    with pytest.raises(DataError, match="newer"):
        SubmissionDB(tmp_path / "s.sqlite")


@pytest.mark.slow
def test_ray_executor_gives_the_same_outcomes(root, tmp_path):
    pytest.importorskip("ray")
    preds = mixed_predictions(root, random_per_scene=4, seed=2)
    path = tmp_path / "p.csv"
    path.write_text(csv_text(preds))
    report = sgt_file(root, path)
    settings = ServiceSettings(dataset=root, db=tmp_path / "ray.sqlite", workers=1, executor="ray")
    with TestClient(create_app(settings), base_url=LOOPBACK) as c:
        r = c.post("/api/v1/submissions", files={"file": ("p.csv", path.read_bytes())})
        summary = wait_until_done(c.get, r.json()["id"], timeout=300)
        assert summary["status"] == "done" and summary["successes"] == report.successes
        served = all_outcomes(c, summary["id"], page=500)
        assert [(o["reason"], o["lift"]) for o in served] == [
            (o.reason, o.lift if o.judged else None) for o in report.outcomes]
        first, one = next(report.rows())
        r = c.post("/api/v1/trials", json={"scene": first.scene,
                                           "grasps": [list(first.grasp.as_tuple())]})
        assert r.json()["outcomes"] == [{"success": one.success, "reason": one.reason, "lift": one.lift}]
