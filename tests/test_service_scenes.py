"""The scene endpoints: files as on disk, grasps drawn by outcome, hostile names and queries answered
with a 4xx, and in hidden-label mode no endpoint of the app sends a label, a scene record or an
object-store file."""

from __future__ import annotations

import io
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
import tifffile
from fastapi import FastAPI
from fastapi.testclient import TestClient
from PIL import Image

from jacquard.formats.jacquard import JacquardDataset, group_grasps
from jacquard.service.dataset import ServiceDataset
from jacquard.service.scenes import scene_router
from jacquard.service.settings import Limits
from jacquard.visualize import FAILURE_COLOUR, SUCCESS_COLOUR, UNKNOWN_COLOUR

from .service_helpers import LOOPBACK
from .test_generate_sgt import run_cli

RENDER_TOML = "[render.blender]\nsamples = 2\n"
GENERATE = ["--objects", "builtin:2", "--resolution", "64", "--candidates", "30", "--scenes-per-object", "1",
            "--seed", "0"]


def generated_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two rendered 64-px built-in scenes with records and object store, made once per session."""
    out = tmp_path_factory.getbasetemp() / "service-dataset" / "data"
    if not (out / "dataset.json").is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        toml = out.parent / "render.toml"
        toml.write_text(RENDER_TOML)
        r = run_cli("generate", *GENERATE, "--out", str(out), "--config", str(toml))
        assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return generated_dataset(tmp_path_factory)


def scene_app(root: Path, hide_labels: bool = False, limits: Limits | None = None) -> FastAPI:
    app = FastAPI()
    app.include_router(scene_router(ServiceDataset(root, hide_labels=hide_labels), limits))
    return app


@pytest.fixture(scope="module")
def client(dataset) -> TestClient:
    return TestClient(scene_app(dataset))


def scenes_of(root: Path):
    return list(JacquardDataset(root))


def test_listing_and_metadata_match_the_files(client, dataset):
    listing = client.get("/api/v1/scenes").json()["scenes"]
    scenes = scenes_of(dataset)
    assert [s["name"] for s in listing] == [s.name for s in scenes]
    for entry, scene in zip(listing, scenes, strict=True):
        assert (entry["height"], entry["width"]) == scene.rgb.shape[:2] == (64, 64)
        assert entry["files"] == ["rgb", "perfect_depth", "stereo_depth", "mask", "grasps", "scene"]
        meta = client.get(f"/api/v1/scenes/{scene.name}").json()
        assert meta["object"] == scene.obj_id
        assert meta["grasps"] == len(scene.grasps) > 0
        assert meta["positions"] == len(group_grasps(scene.grasps)) < meta["grasps"]


def test_files_are_sent_as_on_disk(client, dataset):
    scene = scenes_of(dataset)[0]
    base = f"/api/v1/scenes/{scene.name}"
    for url, kind, media in ((f"{base}/rgb", "rgb", "image/png"), (f"{base}/mask", "mask", "image/png"),
                             (f"{base}/depth", "perfect_depth", "image/tiff"),
                             (f"{base}/depth?kind=perfect", "perfect_depth", "image/tiff"),
                             (f"{base}/depth?kind=stereo", "stereo_depth", "image/tiff")):
        r = client.get(url)
        assert r.status_code == 200, url
        assert r.headers["content-type"] == media
        assert r.content == scene.path(kind).read_bytes(), url
    stereo = tifffile.imread(io.BytesIO(client.get(f"{base}/depth?kind=stereo").content))
    assert stereo.dtype == np.float32 and (stereo == -1.0).any()
    np.testing.assert_array_equal(stereo, scene.stereo_depth)


def colour_pixels(png: bytes, colour: tuple[int, int, int]) -> int:
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    return int((image == colour).all(axis=2).sum())


def test_image_draws_each_grasp_in_its_outcome_colour(client, dataset):
    scene = scenes_of(dataset)[0]
    url = f"/api/v1/scenes/{scene.name}/image"
    plain = client.get(url)
    assert plain.status_code == 200 and plain.headers["content-type"] == "image/png"
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(plain.content))), scene.rgb)
    g = scene.grasps[0]
    row = f"{g.x},{g.y},{g.theta},{g.opening},{g.jaw}"
    counts = {}
    for words, colour in (("ok", SUCCESS_COLOUR), ("fail", FAILURE_COLOUR), ("unjudged", UNKNOWN_COLOUR)):
        r = client.get(url, params={"grasps": row, "colours": words})
        assert r.status_code == 200
        counts[words] = {c: colour_pixels(r.content, c)
                         for c in (SUCCESS_COLOUR, FAILURE_COLOUR, UNKNOWN_COLOUR)}
        assert counts[words][colour] > 10, words
        assert sum(counts[words].values()) == counts[words][colour], words  # only that colour drawn
    no_words = client.get(url, params={"grasps": row})
    assert colour_pixels(no_words.content, UNKNOWN_COLOUR) == counts["unjudged"][UNKNOWN_COLOUR]
    two = client.get(url, params={"grasps": f"{row};20,20,0,10,4", "colours": "ok,fail"})
    assert colour_pixels(two.content, SUCCESS_COLOUR) > 10 and colour_pixels(two.content, FAILURE_COLOUR) > 10


@pytest.mark.parametrize(("name", "status"), [
    ("0_nosuchobject", 404), ("9_" + "a" * 32, 404), ("..", 404), ("abc", 400), ("0_", 400),
    ("0_.hidden", 400), ("%2E%2E%2Fdataset.json", 404), ("..%2F..%2Fetc%2Fpasswd", 404),
    ("0_builtin-0000-box%2F..%2F..%2Fdataset.json", 404), ("%00", 400), ("0_a%5C..%5Cb", 400),
    ("1234567_x", 400),
])
def test_bad_scene_names_get_a_4xx_with_a_reason(client, dataset, name, status):
    for suffix in ("", "/rgb", "/depth", "/mask", "/image", "/grasps"):
        r = client.get(f"/api/v1/scenes/{name}{suffix}")
        assert r.status_code == status, (name, suffix, r.text)
        assert isinstance(r.json()["detail"], str) and r.json()["detail"]
    if status == 400:
        assert "not a scene name" in r.json()["detail"]
    assert client.get("/api/v1/scenes").status_code == 200  # still answering


def test_absent_files_and_depth_kinds_are_4xx(client, dataset, tmp_path):
    scene = scenes_of(dataset)[0]
    r = client.get(f"/api/v1/scenes/{scene.name}/depth", params={"kind": "../../scene"})
    assert r.status_code == 422 and "perfect, stereo" in r.json()["detail"]
    # A scene with no stereo depth and no RGB: 404 naming the missing file; the image falls back
    # to the height shading drawn from the perfect depth.
    bare = tmp_path / "bare"
    (bare / scene.obj_id).mkdir(parents=True)
    for kind in ("perfect_depth", "mask", "grasps"):
        (bare / scene.obj_id / scene.path(kind).name).write_bytes(scene.path(kind).read_bytes())
    c = TestClient(scene_app(bare))
    assert c.get("/api/v1/scenes").json()["scenes"][0]["files"] == ["perfect_depth", "mask", "grasps"]
    for url, word in (("rgb", "RGB"), ("depth?kind=stereo", "stereo depth")):
        r = c.get(f"/api/v1/scenes/{scene.name}/{url}")
        assert r.status_code == 404 and word in r.json()["detail"]
    r = c.get(f"/api/v1/scenes/{scene.name}/image", params={"grasps": "32,32,0,20,5", "colours": "ok"})
    assert r.status_code == 200 and colour_pixels(r.content, SUCCESS_COLOUR) > 10


@pytest.mark.parametrize(("grasps", "colours", "reason"), [
    ("1,2,3,4", None, "4 values"),
    ("1,2,3,4,5,6", None, "6 values"),
    ("1,2,x,4,5", None, "not a number"),
    ("1,2,3,4,5;1,2,,4,5", None, "grasp 2"),
    ("nan,2,3,4,5", None, "not finite"),
    ("1,2,3,inf,5", None, "not finite"),
    ("1,2,3,4,-infinity", None, "not finite"),
    ("1e300,2,3,4,5", None, "outside"),
    ("10,10,3,-4,5", None, "opening or jaw"),
    ("10,10,3,4,1e9", None, "opening or jaw"),
    ("10,10,1e12,4,5", None, "angle"),
    (";".join(["10,10,0,5,2"] * 6), None, "too many grasps: 6"),
    ("10,10,0,5,2", "ok,fail", "2 colours given for 1 grasps"),
    ("10,10,0,5,2;10,10,0,5,2", "ok", "1 colours given for 2"),
    ("10,10,0,5,2", "<script>", "not a word"),
])
def test_bad_grasp_queries_get_422_with_a_reason(dataset, grasps, colours, reason):
    client = TestClient(scene_app(dataset, limits=Limits(max_grasps_per_request=5)))
    name = scenes_of(dataset)[0].name
    params = {"grasps": grasps, **({"colours": colours} if colours is not None else {})}
    r = client.get(f"/api/v1/scenes/{name}/image", params=params)
    assert r.status_code == 422, r.text
    assert reason in r.json()["detail"]
    ok = client.get(f"/api/v1/scenes/{name}/image", params={"grasps": ";".join(["10,10,0,5,2"] * 5)})
    assert ok.status_code == 200  # the limit itself is allowed, and the server still answers


def test_the_served_apps_grasp_limit_applies_to_drawn_images(dataset, tmp_path):
    """``jacquard serve --max-grasps`` bounds /image as it bounds /trials."""
    from jacquard.service.app import create_app
    from jacquard.service.settings import ServiceSettings

    app = create_app(ServiceSettings(dataset=dataset, db=tmp_path / "s.sqlite",
                                     limits=Limits(max_grasps_per_request=2)))
    name = scenes_of(dataset)[0].name
    with TestClient(app, base_url=LOOPBACK) as client:
        r = client.get(f"/api/v1/scenes/{name}/image", params={"grasps": ";".join(["10,10,0,5,2"] * 3)})
        assert r.status_code == 422 and "too many grasps: 3" in r.json()["detail"]
        assert client.get(f"/api/v1/scenes/{name}/image",
                          params={"grasps": "10,10,0,5,2;10,10,0,5,2"}).status_code == 200


def test_grasp_labels_are_sent_only_when_open(client, dataset):
    for scene in scenes_of(dataset):
        r = client.get(f"/api/v1/scenes/{scene.name}/grasps")
        assert r.status_code == 200
        assert r.json()["grasps"] == [list(g.as_tuple()) for g in scene.grasps]
    hidden = TestClient(scene_app(dataset, hide_labels=True))
    scene = scenes_of(dataset)[0]
    r = hidden.get(f"/api/v1/scenes/{scene.name}/grasps")
    assert r.status_code == 404 and "hidden" in r.json()["detail"]
    meta = hidden.get(f"/api/v1/scenes/{scene.name}").json()
    assert "grasps" not in meta and "positions" not in meta
    assert meta["files"] == ["rgb", "perfect_depth", "stereo_depth", "mask"]


# --- hidden labels: nothing the app serves holds a label, a scene record or an object-store file ---


class Secrets:
    """What must never leave a hidden-label server, and a check of one response body against it."""

    def __init__(self, root: Path):
        self.lines: list[str] = []
        self.grasps: set[tuple[float, ...]] = set()
        self.blobs: list[bytes] = []
        self.words: list[str] = ['"jacquard.scene"']
        for scene in JacquardDataset(root):
            text = scene.path("grasps").read_text()
            self.lines += [line for line in text.splitlines() if line.strip()]
            self.grasps |= {tuple(round(v, 3) for v in g.as_tuple()) for g in scene.grasps}
            record = scene.path("scene").read_text()
            self.blobs.append(record.encode())
            self.words += sorted(set(re.findall(r"[0-9a-f]{64}", record)))  # object-store hashes
        for path in sorted((root / "objects").rglob("*")):
            if path.is_file():
                self.blobs.append(path.read_bytes())
        self.blobs.append(b"\x93NUMPY")  # any .npy array of the store
        assert self.lines and self.grasps and len(self.words) > 1 and len(self.blobs) > 3

    def leaks(self, body: bytes) -> list[str]:
        text = body.decode("latin-1")
        found = [f"grasps.txt line {line!r}" for line in self.lines if line in text]
        found += [f"scene-record word {w}" for w in self.words if w in text]
        found += [f"store/record bytes ({len(b)} B)" for b in self.blobs if b in body]
        try:
            value = json.loads(body)
        except ValueError:
            return found
        found += [f"label grasp {row}" for row in number_rows(value)
                  if tuple(round(v, 3) for v in row) in self.grasps]
        return found


def number_rows(value) -> list[list[float]]:
    """Every list of 5 numbers anywhere in a JSON value."""
    rows = []
    if isinstance(value, dict):
        value = list(value.values())
    if isinstance(value, list):
        if len(value) == 5 and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            rows.append(value)
        for v in value:
            rows += number_rows(v)
    return rows


def flat_routes(routes) -> list:
    """``app.routes`` with included routers opened up (FastAPI ≥ 0.16x keeps them as one entry)."""
    out = []
    for route in routes:
        if hasattr(route, "effective_route_contexts"):
            out += list(route.effective_route_contexts())
        else:
            out.append(route)
    return out


def not_labels(dataset: Path) -> list[tuple[str, list[float]]]:
    """A few grasps per scene that no scene's labels hold."""
    return [(s.name, [20.25 + k, 21.5, 10.0 * k, 12.0, 4.0])
            for s in JacquardDataset(dataset) for k in range(3)]


def submit_and_finish(client: TestClient, dataset: Path) -> str:
    """A CSV submission of :func:`not_labels`, run to the end; its id."""
    rows = ["scene,x,y,theta,opening,jaw"] + [",".join([n, *map(str, g)]) for n, g in not_labels(dataset)]
    r = client.post("/api/v1/submissions", files={"file": ("p.csv", "\n".join(rows) + "\n", "text/csv")})
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    deadline = time.monotonic() + 120
    while client.get(f"/api/v1/submissions/{sid}").json()["status"] != "done":
        assert time.monotonic() < deadline, "the submission did not finish"
        time.sleep(0.2)
    return sid


def walk_app(client: TestClient, app: FastAPI, dataset: Path, sid: str) -> dict[str, bytes]:
    """Every route of the app with every scene (and the submission ``sid``), with the queries and
    bodies each takes; every static file. Request → body."""
    from starlette.routing import Mount

    names = [s.name for s in JacquardDataset(dataset)]
    bodies: dict[str, bytes] = {}
    drawn = "20,20,10,12,4;30,30,-20,14,6"  # not a label
    queries = {"/api/v1/scenes/{name}/depth": [{"kind": "perfect"}, {"kind": "stereo"}],
               "/api/v1/scenes/{name}/image": [{}, {"grasps": drawn, "colours": "ok,fail"}],
               "/api/v1/submissions/{sid}/outcomes": [{}, *({"scene": n} for n in names)]}
    posts = {"/api/v1/trials": [{"json": {"scene": n, "grasps": [g]}} for n, g in not_labels(dataset)[:2]],
             "/api/v1/submissions": [{"files": {"file": ("p.json", json.dumps(
                 {n: [g] for n, g in not_labels(dataset)}), "application/json")}}]}
    for route in flat_routes(app.routes):
        if isinstance(route, Mount):
            folder = Path(route.app.directory)  # StaticFiles
            files = sorted(p for p in folder.rglob("*") if p.is_file())
            assert files
            for path in files:
                url = f"{route.path}/{path.relative_to(folder).as_posix()}"
                bodies[url] = client.get(url).content
            continue
        assert isinstance(route.path, str) and route.methods, route
        params = set(re.findall(r"{(\w+)}", route.path))
        assert params <= {"name", "sid"}, f"the walk does not know how to fill {route.path}"
        paths = [route.path.replace("{name}", n).replace("{sid}", sid)
                 for n in (names if "name" in params else names[:1])]
        for method in sorted(route.methods - {"HEAD"}):
            requests = ([{"params": q} for q in queries.get(route.path, [{}])] if method == "GET"
                        else posts.get(route.path, [{}]))
            for path in paths:
                for request in requests:
                    r = client.request(method, path, **request)
                    assert r.status_code < 500, (method, path, r.text)
                    bodies[f"{method} {path} {request}"] = r.content
    return bodies


def test_hidden_labels_no_endpoint_sends_a_label_record_or_store_file(dataset, tmp_path):
    from jacquard.service.app import create_app
    from jacquard.service.settings import ServiceSettings

    secrets = Secrets(dataset)
    names = [s.name for s in JacquardDataset(dataset)]
    for hide in (True, False):
        app = create_app(ServiceSettings(dataset=dataset, hide_labels=hide, db=tmp_path / f"{hide}.sqlite"))
        with TestClient(app, base_url=LOOPBACK) as client:
            sid = submit_and_finish(client, dataset)
            bodies = walk_app(client, app, dataset, sid)
        assert any(k.startswith("GET /api/v1/submissions/") for k in bodies)
        assert any(k.startswith("POST /api/v1/trials") for k in bodies)
        assert "/static/app.js" in bodies and any(k.startswith("GET / ") for k in bodies)  # the page
        assert len(bodies) >= 8 * len(names)
        leaks = {url: found for url, body in bodies.items() if (found := secrets.leaks(body))}
        if hide:
            assert leaks == {}
        else:  # the check can fail: open labels are found in the grasps endpoint
            assert {url.split(" {")[0] for url in leaks} == {f"GET /api/v1/scenes/{n}/grasps" for n in names}
