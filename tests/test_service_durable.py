"""A server killed mid-job resumes on restart: the submission completes, every grasp has one outcome."""

from __future__ import annotations

import os
import time
from pathlib import Path

import httpx
import pytest

from jacquard.formats.jacquard import JacquardDataset
from jacquard.service.db import SubmissionDB
from jacquard.sgt.predictions import Prediction
from jacquard.sgt.report import evaluate_sgt

from .service_helpers import ServerProcess, csv_text, make_dataset, wait_until_done


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split(") ")[-1][:1] != "Z"


@pytest.mark.slow
def test_sigkill_mid_job_then_restart_completes_with_exactly_one_outcome_each(tmp_path):
    root = make_dataset(tmp_path / "data")
    labels = [(s.name, g) for s in JacquardDataset(root) for g in s.grasps]
    preds = [Prediction(name, g, i) for i, (name, g) in enumerate(labels * 2)]  # successes run longest
    db = tmp_path / "jobs.sqlite"
    server = ServerProcess(root, db, workers=1).wait_ready()
    try:
        r = httpx.post(f"{server.url}/api/v1/submissions", files={"file": ("p.csv", csv_text(preds))})
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        deadline = time.monotonic() + 120
        while (done := httpx.get(f"{server.url}/api/v1/submissions/{sid}").json()["done"]) < 20:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert done < len(preds), "the job finished before it could be interrupted"
        workers = server.children()
        assert workers
        server.kill()
        deadline = time.monotonic() + 10
        while any(alive(w) for w in workers):  # orphaned workers notice and leave
            assert time.monotonic() < deadline, "trial workers outlived their server"
            time.sleep(0.1)
    finally:
        server.stop()
    store = SubmissionDB(db)
    before = store.summary(sid)
    assert before["status"] == "running" and 0 < before["done"] < len(preds)
    server = ServerProcess(root, db, workers=1).wait_ready()
    try:
        summary = wait_until_done(lambda url: httpx.get(server.url + url), sid, timeout=300)
    finally:
        server.stop()
    assert summary["status"] == "done" and summary["done"] == summary["predictions"] == len(preds)
    assert store.outcome_counts(sid) == (len(preds), len(preds))
    # The resumed outcomes are the ones jacquard sgt gives (the stored ones were kept, not rerun).
    report = evaluate_sgt(root, preds)
    total, page = store.outcomes(sid, 0, len(preds))
    assert total == len(preds)
    assert [(o["success"], o["reason"], o["lift"]) for o in page] == [
        (o.success, o.reason, o.lift) for o in report.outcomes]


@pytest.mark.slow
def test_a_killed_worker_is_replaced_and_its_unit_run_again(tmp_path):
    root = make_dataset(tmp_path / "data")
    labels = [(s.name, g) for s in JacquardDataset(root) for g in s.grasps]
    preds = [Prediction(name, g, i) for i, (name, g) in enumerate(labels)]
    db = tmp_path / "jobs.sqlite"
    server = ServerProcess(root, db, workers=1).wait_ready()
    try:
        r = httpx.post(f"{server.url}/api/v1/submissions", files={"file": ("p.csv", csv_text(preds))})
        sid = r.json()["id"]
        deadline = time.monotonic() + 120
        while httpx.get(f"{server.url}/api/v1/submissions/{sid}").json()["done"] < 16:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        workers = [p for p in server.children() if "spawn_main" in Path(f"/proc/{p}/cmdline").read_text()]
        assert len(workers) == 1  # the trial worker (not the resource tracker)
        os.kill(workers[0], 9)
        summary = wait_until_done(lambda url: httpx.get(server.url + url), sid, timeout=300)
        assert summary["status"] == "done" and summary["successes"] == len(preds)
        r = httpx.post(f"{server.url}/api/v1/trials", json={"scene": preds[0].scene,
                                                           "grasps": [list(preds[0].grasp.as_tuple())]})
        assert r.status_code == 200 and r.json()["outcomes"][0]["success"]
    finally:
        server.stop()
    assert SubmissionDB(db).outcome_counts(sid) == (len(preds), len(preds))
