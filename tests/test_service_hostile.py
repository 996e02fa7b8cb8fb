"""Hostile input: every kind gets its 4xx and a one-sentence reason, and the server keeps answering."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from jacquard.errors import JacquardError
from jacquard.formats.jacquard import JacquardDataset
from jacquard.service.app import create_app
from jacquard.service.settings import Limits, ServiceSettings

from .service_helpers import LOOPBACK, make_dataset

TOKEN = "t0ken-for-the-hostile-tests"
LIMITS = Limits(max_grasps_per_request=5, max_upload_bytes=4000, max_request_bytes=6000,
                max_predictions_per_submission=50, rate_per_second=1000.0, rate_burst=1000)


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("hostile") / "data")


@pytest.fixture(scope="module")
def scene(root) -> str:
    return next(iter(JacquardDataset(root))).name


@pytest.fixture(scope="module")
def client(root, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hostile-db")
    (tmp / "tokens").write_text(f"# lab tokens\n{TOKEN}\n")
    settings = ServiceSettings(dataset=root, db=tmp / "jobs.sqlite", token_file=tmp / "tokens",
                               hide_labels=True, limits=LIMITS)
    with TestClient(create_app(settings), headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        yield c


GOOD = [47.0, 47.0, 0.0, 15.0, 3.0]


def hostile_requests(scene: str) -> list[tuple[str, dict, int, str]]:
    """(what, request arguments, expected status, a word the reason must contain)."""
    trials = "/api/v1/trials"
    subs = "/api/v1/submissions"

    def body(text: str) -> dict:
        return {"method": "POST", "url": trials, "content": text,
                "headers": {"content-type": "application/json"}}

    def grasps(*rows) -> dict:
        return body(json.dumps({"scene": scene, "grasps": list(rows)}))

    def upload(content: bytes | str, name: str = "p.txt", **form) -> dict:
        return {"method": "POST", "url": subs, "files": {"file": (name, content)}, "data": form}

    line = f"{scene}\n47;47;0;15;3\n"
    return [
        ("no token", {"method": "GET", "url": "/api/v1/health", "headers": {"Authorization": ""}}, 401,
         "token"),
        ("bad token", {"method": "GET", "url": "/api/v1/health",
                       "headers": {"Authorization": "Bearer wrong-token-of-some-length"}}, 401, "token"),
        ("not bearer", {"method": "GET", "url": "/api/v1/health",
                        "headers": {"Authorization": f"Basic {TOKEN}"}}, 401, "token"),
        ("unknown scene", body(json.dumps({"scene": "0_nosuchobject", "grasps": [GOOD]})), 404, "no scene"),
        ("path-like scene", body(json.dumps({"scene": "../x", "grasps": [GOOD]})), 400, "scene name"),
        ("encoded path scene", body(json.dumps({"scene": "..%2F..%2Fetc", "grasps": [GOOD]})), 400,
         "scene name"),
        ("path inside a name", body(json.dumps({"scene": "0_../../etc/passwd", "grasps": [GOOD]})), 400,
         "scene name"),
        ("absolute path", body(json.dumps({"scene": "/etc/passwd", "grasps": [GOOD]})), 400, "scene name"),
        ("scene not a string", body(json.dumps({"scene": 3, "grasps": [GOOD]})), 422, "scene"),
        ("NaN", body(f'{{"scene": "{scene}", "grasps": [[NaN, 1, 0, 10, 3]]}}'), 422, "finite"),
        ("infinity", body(f'{{"scene": "{scene}", "grasps": [[1, Infinity, 0, 10, 3]]}}'), 422, "finite"),
        ("overflowing number", body(f'{{"scene": "{scene}", "grasps": [[1e400, 1, 0, 10, 3]]}}'), 422,
         "finite"),
        ("coordinate out of range", grasps([1e9, 1, 0, 10, 3]), 422,
         "within"),
        ("negative opening", grasps([4, 1, 0, -10, 3]), 422, "opening"),
        ("angle out of range", grasps([4, 1, 1e5, 10, 3]), 422, "theta"),
        ("four numbers", grasps([4, 1, 0, 10]), 422, "5 numbers"),
        ("a string for a number", grasps(["a", 1, 0, 10, 3]), 422,
         "number"),
        ("too many grasps", body(json.dumps({"scene": scene, "grasps": [GOOD] * 6})), 422, "more than"),
        ("no grasps", grasps(), 422, "no grasps"),
        ("unknown field", body(json.dumps({"scene": scene, "grasps": [GOOD], "x": 1})), 422, "extra"),
        ("malformed JSON", body('{"scene": '), 422, "json"),
        ("JSON not an object", body("[1, 2]"), 422, "object"),
        ("wrong content type", {"method": "POST", "url": trials, "content": "scene=x",
                                "headers": {"content-type": "text/plain"}}, 415, "application/json"),
        ("no content type", {"method": "POST", "url": trials, "content": b"{}"}, 415, "no content type"),
        ("request too large", body(" " * 7000), 413, "bytes"),
        ("submission as JSON", {"method": "POST", "url": subs, "json": {"file": "x"}}, 415, "multipart"),
        ("bad multipart", {"method": "POST", "url": subs, "content": b"--x\r\nnonsense",
                           "headers": {"content-type": "multipart/form-data; boundary=x"}}, 422, "file"),
        ("multipart without boundary", {"method": "POST", "url": subs, "content": b"abc",
                                        "headers": {"content-type": "multipart/form-data"}}, 400, "boundary"),
        ("no file field", {"method": "POST", "url": subs, "files": {"other": ("a", "b")}}, 422, "file"),
        ("empty upload", upload(b""), 422, "empty"),
        ("blank upload", upload(b" \n\n "), 422, "empty"),
        ("oversized upload", upload(b"x" * 4500), 413, "bytes"),
        ("not UTF-8", upload(b"\xff\xfe\x00bad" * 10), 422, "UTF-8"),
        ("odd number of lines", upload(f"{scene}\n47;47;0;15;3\n{scene}\n"), 422, "odd number"),
        ("malformed grasp line", upload(f"{scene}\n47;abc;0;15;3\n"), 422, "not a number"),
        ("short grasp line", upload(f"{scene}\n47;47;0\n"), 422, "5 values"),
        ("NaN in a file", upload(f"{scene}\nnan;47;0;15;3\n"), 422, "non-finite"),
        ("out of range in a file", upload(f"{scene}\n47;47;0;1e12;3\n", resolution="96"), 422, "opening"),
        ("not a scene name in a file", upload("../../etc/passwd\n47;47;0;15;3\n"), 422, "scene name"),
        ("CSV without columns", upload("a,b\n1,2\n", name="p.csv"), 422, "column"),
        ("CSV with a NUL", upload("scene,x,y,theta,opening,jaw\n\x00,1\n", name="p.csv"), 422, "scene"),
        ("invalid JSON file", upload("{nope", name="p.json"), 422, "JSON"),
        ("deeply nested JSON", upload("[" * 1500 + "]" * 1500, name="p.json"), 422, "json"),
        ("JSON of the wrong shape", upload('{"0_a": 3}', name="p.json"), 422, "list"),
        ("unknown scenes only", upload("0_nosuchobject\n47;47;0;15;3\n", resolution="96"), 422,
         "none of the 1"),
        ("too many predictions", upload(line * 51, resolution="96"), 422, "more than"),
        ("wrong scale", upload(line), 422, "resolution"),
        ("unknown format", upload(line, format="xml"), 422, "format"),
        ("bad resolution", upload(line, resolution="abc"), 422, "resolution"),
        ("zero resolution", upload(line, resolution="0"), 422, "resolution"),
        ("unknown submission", {"method": "GET", "url": f"{subs}/0123456789abcdef"}, 404, "no submission"),
        ("path-like submission", {"method": "GET", "url": f"{subs}/..%2F..%2Fetc"}, 404, "not found"),
        ("dotted submission id", {"method": "GET", "url": f"{subs}/..etc"}, 404, "no submission"),
        ("path-like outcomes", {"method": "GET", "url": f"{subs}/../../etc/outcomes"}, 404, ""),
        ("negative offset", {"method": "GET", "url": f"{subs}/0123456789abcdef/outcomes",
                             "params": {"offset": -1}}, 422, "offset"),
        ("unknown route", {"method": "GET", "url": "/api/v1/nothing"}, 404, "not found"),
        ("wrong method", {"method": "DELETE", "url": trials}, 405, "not allowed"),
    ]


def test_every_hostile_input_gets_a_4xx_with_a_reason_and_the_server_goes_on(client, root, scene):
    seen = []
    for what, request, status, word in hostile_requests(scene):
        r = client.request(**request)
        assert r.status_code == status, f"{what}: {r.status_code} {r.text}"
        detail = r.json()["detail"]
        assert isinstance(detail, str) and detail, what
        assert word.lower() in detail.lower(), f"{what}: {detail!r} lacks {word!r}"
        assert str(root) not in r.text, f"{what}: the answer shows the server's folder"
        seen.append(what)
        assert client.get("/api/v1/health").status_code == 200, f"after {what}"
    assert len(seen) >= 50
    r = client.post("/api/v1/trials", json={"scene": scene, "grasps": [GOOD]})
    assert r.status_code == 200 and len(r.json()["outcomes"]) == 1


def test_rate_limit_answers_429_then_lets_the_client_back(root, tmp_path):
    limits = Limits(rate_per_second=2.0, rate_burst=3)
    with TestClient(create_app(ServiceSettings(dataset=root, db=tmp_path / "j.sqlite", limits=limits)),
                    base_url=LOOPBACK) as c:
        codes = [c.get("/api/v1/health").status_code for _ in range(5)]
        assert codes[:3] == [200] * 3 and codes[3:] == [429, 429]
        r = c.get("/api/v1/health")
        assert "too many requests" in r.json()["detail"] and int(r.headers["retry-after"]) >= 1
        import time

        time.sleep(0.6)
        assert c.get("/api/v1/health").status_code == 200


def test_open_server_only_on_loopback_and_tokens_checked_at_start(root, tmp_path):
    for host in ("0.0.0.0", "192.168.1.5", "example.org"):
        with pytest.raises(JacquardError, match="without --token-file"):
            create_app(ServiceSettings(dataset=root, host=host, db=tmp_path / "j.sqlite"))
    for host in ("127.0.0.1", "::1", "localhost"):
        create_app(ServiceSettings(dataset=root, host=host, db=tmp_path / "j.sqlite"))
    (tmp_path / "short").write_text("abc\n")
    (tmp_path / "empty").write_text("# nothing\n\n")
    for name, message in (("short", "16 characters"), ("empty", "no token"), ("absent", "cannot read")):
        with pytest.raises(JacquardError, match=message):
            create_app(ServiceSettings(dataset=root, host="0.0.0.0", db=tmp_path / "j.sqlite",
                                       token_file=tmp_path / name))


def test_a_full_trial_queue_is_a_503_with_a_reason_never_a_500(root, scene, tmp_path):
    import threading

    limits = Limits(max_queued_trials=1)
    with TestClient(create_app(ServiceSettings(dataset=root, db=tmp_path / "j.sqlite", limits=limits)),
                    base_url=LOOPBACK) as c:
        codes, details = [], []

        def ask() -> None:
            r = c.post("/api/v1/trials", json={"scene": scene, "grasps": [GOOD] * 20})
            codes.append(r.status_code)
            details.append(r.json().get("detail", ""))

        threads = [threading.Thread(target=ask) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert sorted(set(codes)) == [200, 503], codes  # the first is run, the others refused at once
        assert all("busy" in d for code, d in zip(codes, details, strict=True) if code == 503)
        r = c.post("/api/v1/trials", json={"scene": scene, "grasps": [GOOD]})
        assert r.status_code == 200  # and the queue drains


def test_a_damaged_label_file_refuses_an_upload_without_showing_the_servers_paths(root, scene, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(root, data)
    damaged = JacquardDataset(data).scene(scene)
    damaged.path("grasps").write_text("1;2;not a number;4;5\n")  # its labels, private on this server
    (tmp_path / "tokens").write_text(f"{TOKEN}\n")
    settings = ServiceSettings(dataset=data, db=tmp_path / "jobs.sqlite", token_file=tmp_path / "tokens",
                               hide_labels=True, limits=LIMITS)
    with TestClient(create_app(settings), headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        r = c.post("/api/v1/submissions", files={"file": ("p.txt", f"{scene}\n47;47;0;15;3\n")},
                   data={"resolution": "96"})
        assert r.status_code == 422
        detail = r.json()["detail"]
        assert scene in detail and "cannot be read" in detail
        assert str(tmp_path) not in detail and "grasps.txt" not in detail
        assert c.get("/api/v1/health").status_code == 200
