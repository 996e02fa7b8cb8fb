"""A server shared by several groups (issue #24): private submissions, fair queues and quotas, hidden
labels that cannot be probed cheaply, bounded picture work, and the small holes (integer bounds, other
origins and host names, wrong tokens, control characters, security headers, HEAD)."""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from jacquard.formats.jacquard import JacquardDataset
from jacquard.service.app import create_app
from jacquard.service.dataset import ServiceDataset
from jacquard.service.fairqueue import FairQueue, Job, QuotaExceeded
from jacquard.service.intake import display_name
from jacquard.service.pictures import Pictures, RenderBusy
from jacquard.service.scenes import scene_router
from jacquard.service.settings import Limits, ServiceSettings

from .service_helpers import LOOPBACK, csv_text, make_dataset, mixed_predictions, wait_until_done

TOKEN_A, TOKEN_B, ADMIN = "token-of-group-a-0001", "token-of-group-b-0002", "admin-token-000000003"
BIG = 2**63


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("shared") / "data")


@pytest.fixture(scope="module")
def scene(root) -> str:
    return next(iter(JacquardDataset(root))).name


def token_settings(root: Path, folder: Path, **kwargs) -> ServiceSettings:
    (folder / "tokens").write_text(f"{TOKEN_A}\n{TOKEN_B}\n")
    (folder / "admins").write_text(f"{ADMIN}\n")
    return ServiceSettings(dataset=root, db=folder / "jobs.sqlite", token_file=folder / "tokens",
                           admin_token_file=folder / "admins", **kwargs)


def as_(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def upload(client: TestClient, token: str, text: str, name: str = "p.csv"):
    return client.post("/api/v1/submissions", files={"file": (name, text)}, headers=as_(token))


def labels_text(root: Path, repeat: int = 1, first: int | None = None) -> str:
    """A CSV of the dataset's own labels (they succeed: the slowest trials), ``repeat`` times."""
    preds = [p for p in mixed_predictions(root, random_per_scene=0) if p.scene != "0_nosuchobject"]
    preds = (preds * repeat)[:first]
    return csv_text(preds)


@pytest.fixture(scope="module")
def shared(root, tmp_path_factory):
    """A token server with two groups and an admin; a small quota so that it can be passed."""
    folder = tmp_path_factory.mktemp("shared-db")
    limits = Limits(max_predictions_per_submission=400, client_queue_quota=500)
    with TestClient(create_app(token_settings(root, folder, limits=limits))) as c:
        yield c


# --- fair queues and quotas ---------------------------------------------------------------------------


def test_a_small_submission_finishes_while_a_large_one_of_another_client_runs(shared, root):
    big = upload(shared, TOKEN_A, labels_text(root, repeat=20, first=400))
    assert big.status_code == 202, big.text
    small = upload(shared, TOKEN_B, labels_text(root, first=5))
    assert small.status_code == 202, small.text
    queued = shared.get(f"/api/v1/submissions/{small.json()['id']}", headers=as_(TOKEN_B)).json()
    if queued["status"] != "done":  # its place: first of its client's, its own trials at least ahead
        assert queued["queue"]["position"] == 0
        assert queued["queue"]["trials_ahead"] >= queued["predictions"] - queued["done"]
    done = wait_until_done(lambda url: shared.get(url, headers=as_(TOKEN_B)), small.json()["id"], timeout=120)
    assert done["status"] == "done" and done["done"] == 5
    running = shared.get(f"/api/v1/submissions/{big.json()['id']}", headers=as_(TOKEN_A)).json()
    assert running["status"] == "running" and running["done"] < running["predictions"], running
    assert running["queue"]["position"] == 0 and running["queue"]["trials_ahead"] > 0
    assert "eta_s" in running["queue"]
    # The big client's next submission would pass its quota of waiting trials: 429, and when to retry.
    over = upload(shared, TOKEN_A, labels_text(root, repeat=20, first=400))
    assert over.status_code == 429, over.text
    assert "quota" in over.json()["detail"] and int(over.headers["retry-after"]) >= 1
    assert upload(shared, TOKEN_B, labels_text(root, first=5)).status_code == 202  # others are not held


def served_order(queue: FairQueue) -> list[str]:
    served = []
    while (job := queue.next_job()) is not None:
        job.units.pop()
        queue.ran(job, 1)
        served.append(job.sid)
    return served


def queue_of(jobs: list[Job], skips: int) -> FairQueue:
    queue = FairQueue(quota=100, max_skips=skips)
    for job in jobs:
        queue.reserve(job.client, job.remaining)
        queue.add(job)
    return queue


def test_fair_queue_serves_the_lightest_client_first_never_starves_one_and_counts_quotas():
    def jobs() -> list[Job]:
        return [Job("a1", "a", 60, units=list(range(6)), exhausted=True),
                Job("a2", "a", 10, units=[6], exhausted=True),
                Job("b1", "b", 3, units=[7, 8, 9], exhausted=True),
                Job("c1", "c", 2, units=[10, 11], exhausted=True)]

    # The lightest client first, but a waiting client is passed over at most twice in a row.
    assert served_order(queue_of(jobs(), skips=2)) == [
        "c1", "c1", "a1", "b1", "b1", "a1", "b1", "a1", "a1", "a1", "a1", "a2"]
    # No skips allowed: plain round robin across clients.
    assert served_order(queue_of(jobs(), skips=0)) == [
        "a1", "b1", "c1", "a1", "b1", "c1", "a1", "b1", "a1", "a1", "a1", "a2"]
    queue = queue_of(jobs(), skips=3)
    assert queue.place("c1") == {"position": 0, "trials_ahead": 2, "eta_s": None}  # it goes first
    assert queue.place("b1")["trials_ahead"] == 3 + 2 + 1  # the lighter c's, and a's floor share
    assert queue.place("a2") == {"position": 1, "trials_ahead": 70 + 3 + 2, "eta_s": None}
    with pytest.raises(QuotaExceeded) as refused:
        queue.reserve("a", 51)
    assert refused.value.wait > 0
    queue.reserve("b", 97)  # b has its own quota
    a1 = queue.get("a1")
    queue.ran(a1, 60)
    queue.remove(a1)
    queue.reserve("a", 51)  # a1's trials ran: room again


# --- private submissions ------------------------------------------------------------------------------


def test_another_tokens_submission_is_a_404_and_absent_from_the_listing(shared, root):
    mine = upload(shared, TOKEN_A, labels_text(root, first=2)).json()["id"]
    theirs = upload(shared, TOKEN_B, labels_text(root, first=2)).json()["id"]
    listed = {s["id"] for s in shared.get("/api/v1/submissions", headers=as_(TOKEN_B)).json()["submissions"]}
    assert theirs in listed and mine not in listed
    for url in (f"/api/v1/submissions/{mine}", f"/api/v1/submissions/{mine}/outcomes"):
        r = shared.get(url, headers=as_(TOKEN_B))
        assert r.status_code == 404 and r.json()["detail"] == f"no submission {mine!r}"  # as if unknown
        assert shared.get(url, headers=as_(TOKEN_A)).status_code == 200
    everyone = {s["id"] for s in shared.get("/api/v1/submissions", headers=as_(ADMIN)).json()["submissions"]}
    assert {mine, theirs} <= everyone
    assert shared.get(f"/api/v1/submissions/{theirs}/outcomes", headers=as_(ADMIN)).status_code == 200


# --- hidden labels --------------------------------------------------------------------------------------


def test_hidden_labels_send_aggregates_only_and_budget_scored_submissions(root, scene, tmp_path):
    limits = Limits(scored_submissions_per_day=2)
    settings = token_settings(root, tmp_path, hide_labels=True, limits=limits)
    with TestClient(create_app(settings)) as c:
        ids = [upload(c, TOKEN_A, labels_text(root, first=3)).json()["id"] for _ in range(2)]
        summary = c.get(f"/api/v1/submissions/{ids[0]}", headers=as_(TOKEN_A)).json()
        assert summary["rect_accuracy"] is not None and summary["scenes"]
        assert all(s["rect_correct"] is None for s in summary["scenes"])  # no bit per scene
        assert c.get(f"/api/v1/submissions/{ids[0]}/outcomes", headers=as_(TOKEN_A)).json()["total"] == 3
        admin = c.get(f"/api/v1/submissions/{ids[0]}", headers=as_(ADMIN)).json()
        assert [s["rect_correct"] for s in admin["scenes"]] == [True]  # the operator sees them
        third = upload(c, TOKEN_A, labels_text(root, first=3))
        assert third.status_code == 429 and "a day" in third.json()["detail"]
        assert 80_000 < int(third.headers["retry-after"]) <= 86_400
        assert upload(c, TOKEN_B, labels_text(root, first=3)).status_code == 202  # per client
        assert upload(c, ADMIN, labels_text(root, first=3)).status_code == 202  # no budget for admins
    (tmp_path / "published").mkdir()
    settings = token_settings(root, tmp_path / "published", hide_labels=True, scene_rect_results=True)
    with TestClient(create_app(settings)) as c:  # the operator may publish them
        sid = upload(c, TOKEN_A, labels_text(root, first=3)).json()["id"]
        shown = c.get(f"/api/v1/submissions/{sid}", headers=as_(TOKEN_A)).json()["scenes"]
        assert [s["rect_correct"] for s in shown] == [True]


# --- the small holes ------------------------------------------------------------------------------------


def test_every_integer_parameter_at_2_63_gets_a_4xx(shared, root, scene):
    sid = upload(shared, TOKEN_A, labels_text(root, first=1)).json()["id"]
    spec = shared.app.openapi()
    tried = []
    for path, methods in spec["paths"].items():
        url = path.replace("{sid}", sid).replace("{name}", scene)
        for method, op in methods.items():
            for p in op.get("parameters", []):
                schema = p["schema"]
                kinds = {schema.get("type")} | {s.get("type") for s in schema.get("anyOf", [])}
                if "integer" in kinds and p["in"] == "query":
                    r = shared.request(method, url, params={p["name"]: str(BIG)}, headers=as_(TOKEN_A))
                    assert 400 <= r.status_code < 500, (path, p["name"], r.status_code, r.text)
                    tried.append(f"{path}?{p['name']}")
            body = op.get("requestBody", {}).get("content", {}).get("multipart/form-data")
            if body:
                ref = body["schema"]["$ref"].rsplit("/", 1)[-1]
                for field, schema in spec["components"]["schemas"][ref]["properties"].items():
                    kinds = {schema.get("type")} | {s.get("type") for s in schema.get("anyOf", [])}
                    if "integer" in kinds:
                        r = shared.post(url, files={"file": ("p.txt", f"{scene}\n1;1;0;5;2\n")},
                                        data={field: str(BIG)}, headers=as_(TOKEN_A))
                        assert r.status_code == 422 and field in r.json()["detail"], (path, field, r.text)
                        tried.append(f"{path} {field}")
    assert {"/api/v1/submissions?limit", "/api/v1/submissions/{sid}/outcomes?offset",
            "/api/v1/submissions/{sid}/outcomes?limit", "/api/v1/submissions resolution"} <= set(tried)


@pytest.fixture(scope="module")
def open_app(root, tmp_path_factory) -> FastAPI:
    return create_app(ServiceSettings(dataset=root, db=tmp_path_factory.mktemp("open") / "j.sqlite"))


def test_an_open_server_refuses_other_origins_and_host_names(open_app, scene):
    good = {"scene": scene, "grasps": [[47.0, 47.0, 0.0, 15.0, 3.0]]}
    with TestClient(open_app, base_url=LOOPBACK) as c:
        for headers, word in (({"Origin": "https://evil.example"}, "cross-origin"),
                              ({"Origin": "null"}, "cross-origin"),
                              ({"Origin": "http://127.0.0.1:9999"}, "cross-origin"),  # another port
                              ({"Sec-Fetch-Site": "cross-site"}, "cross-site")):
            r = c.post("/api/v1/trials", json=good, headers=headers)
            assert r.status_code == 403 and word in r.json()["detail"], (headers, r.text)
            r = c.post("/api/v1/submissions", files={"file": ("p.txt", f"{scene}\n47;47;0;15;3\n")},
                       data={"resolution": "96"}, headers=headers)
            assert r.status_code == 403, (headers, r.text)
        assert c.post("/api/v1/trials", json=good, headers={"Origin": LOOPBACK}).status_code == 200
        assert c.post("/api/v1/trials", json=good).status_code == 200  # curl, scripts: no Origin
        forged = c.get("/api/v1/health", headers={"Host": "evil.example"})
        assert forged.status_code == 403 and "host name" in forged.json()["detail"]  # DNS rebinding
        slash = c.get("/api/v1/submissions/", headers={"Host": "evil.example"})
        assert slash.status_code == 403 and "location" not in slash.headers
        slash = c.get("/api/v1/submissions/")
        assert slash.status_code == 404 and "location" not in slash.headers  # no redirect echoing Host


def test_wrong_tokens_are_throttled_per_address(root, tmp_path):
    limits = Limits(auth_failure_burst=3, auth_failures_per_minute=6)
    c = TestClient(create_app(token_settings(root, tmp_path, limits=limits)))
    codes = [c.get("/api/v1/health", headers=as_(f"wrong-token-number-{i:04d}")).status_code
             for i in range(5)]
    assert codes == [401, 401, 401, 429, 429]
    r = c.get("/api/v1/health", headers=as_(TOKEN_A))  # even a right one waits: guesses learn nothing
    assert r.status_code == 429 and "wrong tokens" in r.json()["detail"]
    assert 1 <= int(r.headers["retry-after"]) <= 10
    assert c.get("/api/v1/health").status_code == 401  # no credentials: not a guess, not throttled
    other = TestClient(create_app(token_settings(root, tmp_path, limits=limits)), client=("10.0.0.9", 1))
    assert other.get("/api/v1/health", headers=as_(TOKEN_A)).status_code == 200


def test_the_rate_limit_charges_by_cost(root, scene, tmp_path):
    from jacquard.service.scenes import render_cost

    assert 20 < render_cost(Limits(), 1024, 1024) < 22 and render_cost(Limits(), 96, 96) == 1  # by area
    limits = Limits(rate_per_second=0.01, rate_burst=12, trial_cost=5)
    with TestClient(create_app(ServiceSettings(dataset=root, db=tmp_path / "j.sqlite", limits=limits)),
                    base_url=LOOPBACK) as c:
        good = {"scene": scene, "grasps": [[47.0, 47.0, 0.0, 15.0, 3.0]]}
        assert [c.post("/api/v1/trials", json=good).status_code for _ in range(3)] == [200, 200, 429]
        assert c.get("/api/v1/health").status_code == 200  # a status read still fits (1 of the 2 left)
        drawn = c.get(f"/api/v1/scenes/{scene}/image")  # 1 to ask, at least 1 more to draw: refused
        assert drawn.status_code == 429 and int(drawn.headers["retry-after"]) >= 1


def test_control_characters_in_names_are_escaped_or_refused(shared, root, scene):
    assert display_name("evil\x1b[31m\u202e.txt") == "evil\\u001b[31m\\u202e.txt"
    r = upload(shared, TOKEN_A, labels_text(root, first=1), name="run\x1b[2J.csv")
    assert r.status_code == 202, r.text
    summary = shared.get(f"/api/v1/submissions/{r.json()['id']}", headers=as_(TOKEN_A)).json()
    assert summary["filename"] == "run\\u001b[2J.csv"
    for bad in ("\x1b[31m", "\u200b", "\x7f"):
        r = upload(shared, TOKEN_A, f"scene,x,y,theta,opening,jaw\n{scene}{bad},1,1,0,5,2\n")
        assert r.status_code == 422 and "control or invisible" in r.json()["detail"], (bad, r.text)
        assert bad not in r.json()["detail"]


def test_page_and_api_carry_security_headers_and_answer_head(open_app, scene):
    with TestClient(open_app, base_url=LOOPBACK) as c:
        page = c.get("/")
        policy = page.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in policy and "script-src 'self'" in policy
        assert "default-src 'none'" in policy and "unsafe-inline" not in policy
        for r in (page, c.get("/static/app.js"), c.get("/api/v1/health"), c.get("/api/v1/nothing")):
            assert r.headers["x-content-type-options"] == "nosniff", r.url
            assert r.headers["x-frame-options"] == "DENY", r.url
        for url in ("/", "/static/app.js", "/api/v1/health", "/api/v1/scenes", f"/api/v1/scenes/{scene}",
                    f"/api/v1/scenes/{scene}/mask", f"/api/v1/scenes/{scene}/image?grasps=10,10,0,5,2",
                    "/api/v1/submissions"):
            get, head = c.get(url), c.head(url)
            assert head.status_code == get.status_code == 200, (url, head.status_code)
            assert head.content == b"" and head.headers["content-type"] == get.headers["content-type"], url


# --- bounded picture work -------------------------------------------------------------------------------


def test_pictures_are_drawn_once_cached_with_an_etag_and_on_their_own_threads(root, scene):
    pictures = Pictures(threads=1, max_waiting=8)
    app = FastAPI()
    app.include_router(scene_router(ServiceDataset(root), Limits(), pictures))
    c = TestClient(app)
    url = f"/api/v1/scenes/{scene}/image"
    query = {"grasps": "40,40,10,20,5;50,50,0,10,3", "colours": "ok,fail"}
    answers = []
    threads = [threading.Thread(target=lambda: answers.append(c.get(url, params=query))) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [r.status_code for r in answers] == [200] * 6 and len({r.content for r in answers}) == 1
    assert pictures.renders == 1  # six requests at once, one drawing
    first = answers[0]
    assert first.headers["etag"] and "max-age" in first.headers["cache-control"]
    again = c.get(url, params=query, headers={"If-None-Match": first.headers["etag"]})
    assert again.status_code == 304 and again.content == b"" and pictures.renders == 1
    other = c.get(url, params={"grasps": "40,40,10,20,5", "colours": "ok"})
    assert other.headers["etag"] != first.headers["etag"] and pictures.renders == 2
    # Drawing runs on the pictures' own bounded pool; past its waiting room: RenderBusy (a 503).
    gate, names, niceness = threading.Event(), [], []

    def slow() -> bytes:
        names.append(threading.current_thread().name)
        niceness.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
        gate.wait(10)
        return b"png"

    busy = Pictures(threads=1, max_waiting=1)
    running = [busy.draw(("k", i), slow) for i in range(2)]
    assert busy.draw(("k", 0), slow) is running[0]  # the same picture: the same drawing
    with pytest.raises(RenderBusy):
        busy.draw(("k", 2), slow)
    gate.set()
    assert [f.result(10).png for f in running] == [b"png", b"png"]
    assert names and all(n.startswith("jacquard-pictures") for n in names)
    if sys.platform == "linux":  # below the API's threads and the trial workers
        assert niceness and all(n >= os.getpriority(os.PRIO_PROCESS, 0) + 1 for n in niceness)
    busy.close()
    pictures.close()


def test_a_render_queue_overflow_is_a_503_and_health_stays_fast(open_app, scene):
    """Many distinct pictures at once: they wait on the pictures' pool, /health never does."""
    with TestClient(open_app, base_url=LOOPBACK) as c:
        answers: list[int] = []

        def fetch(i: int) -> None:
            answers.append(c.get(f"/api/v1/scenes/{scene}/image",
                                 params={"grasps": f"{10 + i % 70},20,{i},10,3"}).status_code)

        threads = [threading.Thread(target=fetch, args=(i,)) for i in range(40)]
        for t in threads:
            t.start()
        t0 = time.perf_counter()
        assert c.get("/api/v1/health").status_code == 200
        health_s = time.perf_counter() - t0
        for t in threads:
            t.join()
        assert set(answers) <= {200, 503} and answers.count(200) >= 1
        assert health_s < 2.0, health_s


# --- settings and the store ------------------------------------------------------------------------------


def test_limits_come_from_a_toml_file_with_the_options_on_top(tmp_path):
    from jacquard.errors import DataError
    from jacquard.service.settings import read_limits

    path = tmp_path / "limits.toml"
    path.write_text("client_queue_quota = 300000\nscored_submissions_per_day = 5\nrate_burst = 10\n")
    limits = read_limits(path, rate_burst=50, max_grasps_per_request=None)
    assert (limits.client_queue_quota, limits.scored_submissions_per_day) == (300_000, 5)
    assert limits.rate_burst == 50  # the option wins over the file
    assert limits.max_grasps_per_request == Limits().max_grasps_per_request
    for text, word in (("rate_brust = 3\n", "rate_brust"), ("client_queue_quota = 10\n", "at least"),
                       ("[oops\n", "cannot read")):
        path.write_text(text)
        with pytest.raises(DataError, match=word):
            read_limits(path)


def test_a_version_1_store_gains_owners_and_its_submissions_stay_for_admins(tmp_path):
    import sqlite3

    from jacquard.service.db import SCHEMA_VERSION, StoredOutcome, SubmissionDB

    path = tmp_path / "v1.sqlite"
    store = SubmissionDB(path)
    store.add_submission("b" * 16, "old.csv", "csv", None, [("0_x", (1.0, 2.0, 3.0, 4.0, 5.0))], {}, None, 0)
    store.close()
    conn = sqlite3.connect(path)  # as version 1 wrote it: no owner column
    conn.execute("DROP INDEX submissions_by_owner")
    conn.execute("ALTER TABLE submissions DROP COLUMN owner")
    conn.execute("ALTER TABLE outcomes DROP COLUMN object")  # added by version 3
    conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    conn.commit()
    conn.close()
    store = SubmissionDB(path)
    assert store._conn().execute("SELECT value FROM meta").fetchone()[0] == str(SCHEMA_VERSION)
    store.add_outcomes("b" * 16, [StoredOutcome(0, True, True, "success", 0.1, 2)])  # the new column
    assert store.outcomes("b" * 16, 0, 10)[1][0]["object"] == 2
    assert store.summary("b" * 16)["filename"] == "old.csv" and store.owner("b" * 16) is None
    assert store.summary("b" * 16, owner="token:someone") is None and store.summaries(owner="token:x") == []


def test_a_job_loaded_a_page_at_a_time_gets_every_outcome_as_jacquard_sgt(root, tmp_path):
    from jacquard.service.db import SubmissionDB
    from jacquard.service.jobs import JobRunner, make_executor
    from jacquard.sgt.report import evaluate_sgt

    preds = [p for p in mixed_predictions(root, random_per_scene=3) if p.scene != "0_nosuchobject"][:23]
    preds.append(mixed_predictions(root)[-1])  # an unknown scene, in the last page
    store = SubmissionDB(tmp_path / "paged.sqlite")
    store.add_submission("c" * 16, "p.csv", "csv", None, [(p.scene, p.grasp.as_tuple()) for p in preds],
                         {}, None, 0, owner="token:x")
    runner = JobRunner(store, ServiceDataset(root), make_executor("local", root, 1), 1, load_page=5)
    runner.start()  # resumes it, as a restarted server does
    try:
        deadline = time.monotonic() + 120
        while store.summary("c" * 16)["status"] != "done":
            assert time.monotonic() < deadline and store.summary("c" * 16)["status"] != "failed"
            time.sleep(0.1)
    finally:
        runner.stop()
    report = evaluate_sgt(root, preds)
    _, page = store.outcomes("c" * 16, 0, 100)
    assert [(o["success"], o["reason"], o["lift"]) for o in page] == [
        (o.success if o.judged else None, o.reason, o.lift if o.judged else None) for o in report.outcomes]
    assert runner.queue.get("c" * 16) is None and runner.queue.queued == {}  # out of the queue, quota back
    assert store.summary("c" * 16, owner="token:x")["done"] == len(preds)


def test_the_picture_gate_lets_few_picture_requests_progress_and_never_holds_others():
    import asyncio

    from jacquard.service.pictures import PictureGate

    active = {"picture": 0, "other": 0}
    peak = dict(active)

    async def app(scope, receive, send) -> None:
        kind = "picture" if scope["path"].endswith("/image") else "other"
        active[kind] += 1
        peak[kind] = max(peak[kind], active[kind])
        await asyncio.sleep(0.01)
        active[kind] -= 1

    gate = PictureGate(app, limit=3)

    async def many() -> None:
        pictures = [gate({"type": "http", "path": "/api/v1/scenes/0_a/image"}, None, None) for _ in range(20)]
        others = [gate({"type": "http", "path": "/api/v1/health"}, None, None) for _ in range(10)]
        await asyncio.gather(*pictures, *others)

    asyncio.run(many())
    assert peak == {"picture": 3, "other": 10}
