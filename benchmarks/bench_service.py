"""Benchmark: the SGT service under load, on loopback; then a crash under load and the restart.

Run: ``python benchmarks/bench_service.py [--clients 4] [--seconds 10] [--workers 1 2] [--submissions 3]
[--phase all|load|crash|shared] [--big 200000] [--viewers 40] [--dataset ROOT]``

* **warm scene**: one grasp on a scene rebuilt from its files (record, object store, depth, Scene)
  against the same grasp on the scene kept in the worker's cache, in this process.
* **load**: for each worker count, a real ``jacquard serve`` on 127.0.0.1, ``--clients`` threads
  sending one-grasp ``POST /api/v1/trials`` for ``--seconds`` while ``--submissions`` prediction files
  run; trials/s, p50/p95 latency, 503s (a full queue) and any other status; then every submitted
  grasp must have exactly one stored outcome, and the same outcomes as ``jacquard sgt``.
* **crash**: the same load, the server SIGKILLed mid-load, restarted on the same store: every accepted
  submission completes, none is counted twice (outcome rows = distinct predictions = predictions).
* **shared** (issue #24): a token server with three clients. A 100-prediction submission of client B is
  timed on the idle server; then client A sends ``--big`` predictions (200,000: the largest a submission
  may hold), ``--viewers`` threads of client C fetch scene pictures with grasps drawn (from
  ``--pictures`` distinct queries, in a process of their own), and B's submission is timed again beside
  A's alone and beside A's and the viewers. Printed: ``/health`` latency (median, p99; target p99 ≤
  100 ms) idle and under that load, B's time busy / idle (target ≤ 2), the pictures fetched and their
  statuses, how far A's submission got; under the server's default rate limits (the viewers, one
  client, share its bucket and wait as ``Retry-After`` says), and with none (``--rates``).

Bounded: loopback only, each client stops after ``--seconds`` or ``--max-requests``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.service_helpers import ServerProcess, csv_text, make_dataset, mixed_predictions

from jacquard.formats.jacquard import JacquardDataset
from jacquard.service.db import SubmissionDB
from jacquard.sgt.judge import SceneCache, judge_grasps, load_scene
from jacquard.sgt.report import evaluate_sgt
from jacquard.sim import trial as sim_trial

OPEN_LIMITS = ("--rate", "1000000", "--burst", "1000000", "--max-grasps", "100")


def warm_scene(root: Path, repeats: int = 10) -> None:
    """One grasp: scene and MuJoCo model built for it, the model kept, both kept (the service's case)."""
    scene = next(iter(JacquardDataset(root)))
    grasp = scene.grasps[:1]

    def median_ms(run, before=lambda: None) -> float:
        times = []
        for _ in range(repeats):
            before()
            t = time.perf_counter()
            run()
            times.append(time.perf_counter() - t)
        return statistics.median(times) * 1e3

    def forget_models() -> None:
        while sim_trial._cache:  # run_trials' compiled models (a benchmark may look inside)
            sim_trial._cache.popitem()[1].close()

    cold = median_ms(lambda: judge_grasps(load_scene(root, scene), grasp), forget_models)
    model_warm = median_ms(lambda: judge_grasps(load_scene(root, scene), grasp))
    cache = SceneCache(root)
    cache.judge(scene.name, grasp)
    warm = median_ms(lambda: cache.judge(scene.name, grasp))
    print(f"one grasp (medians): scene and model rebuilt {cold:.1f} ms; model kept, scene rebuilt "
          f"{model_warm:.1f} ms; both kept (a service worker) {warm:.1f} ms")


def load(url: str, grasps: list[tuple[str, list[float]]], clients: int, seconds: float, max_requests: int,
         stop: threading.Event | None = None) -> dict:
    """``clients`` threads of one-grasp /trials requests; latencies of the answered ones."""
    latencies: list[float] = []
    statuses: dict[int, int] = {}
    lock = threading.Lock()
    end = time.monotonic() + seconds

    def client(seed: int) -> None:
        rng = np.random.default_rng(seed)
        with httpx.Client(base_url=url, timeout=30) as http:
            for _ in range(max_requests):
                if time.monotonic() > end or (stop is not None and stop.is_set()):
                    return
                scene, g = grasps[rng.integers(len(grasps))]
                t = time.perf_counter()
                try:
                    code = http.post("/api/v1/trials", json={"scene": scene, "grasps": [g]}).status_code
                except httpx.HTTPError:
                    code = -1  # the server is gone (the crash phase)
                dt = time.perf_counter() - t
                with lock:
                    statuses[code] = statuses.get(code, 0) + 1
                    if code == 200:
                        latencies.append(dt)

    start = time.monotonic()
    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - start
    lat = sorted(latencies)
    pick = (lambda q: lat[min(len(lat) - 1, int(q * len(lat)))] * 1e3) if lat else (lambda q: float("nan"))
    return {"ok": len(lat), "per_s": len(lat) / elapsed, "p50_ms": pick(0.5), "p95_ms": pick(0.95),
            "statuses": dict(sorted(statuses.items()))}


def submit(url: str, text: str, n: int) -> list[str]:
    ids = []
    for i in range(n):
        r = httpx.post(f"{url}/api/v1/submissions", files={"file": (f"bench{i}.csv", text)}, timeout=60)
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    return ids


def wait_done(url: str, ids: list[str], timeout: float) -> float:
    start = time.monotonic()
    for sid in ids:
        while (s := httpx.get(f"{url}/api/v1/submissions/{sid}", timeout=30).json())["status"] not in (
                "done", "failed"):
            if time.monotonic() - start > timeout:
                raise TimeoutError(f"{sid} not done after {timeout} s: {s['done']}/{s['predictions']}")
            time.sleep(0.2)
        assert s["status"] == "done", s
    return time.monotonic() - start


def check_store(db: Path, ids: list[str], expected: list[tuple]) -> str:
    """Every grasp of every submission has exactly one outcome, the same as jacquard sgt's."""
    store = SubmissionDB(db)
    for sid in ids:
        rows, distinct = store.outcome_counts(sid)
        assert rows == distinct == len(expected), (sid, rows, distinct, len(expected))
        _, page = store.outcomes(sid, 0, len(expected))
        assert [(o["success"], o["reason"], o["lift"]) for o in page] == expected, sid
    return (f"{len(ids)} submissions × {len(expected)} grasps: exactly one stored outcome each, "
            "as jacquard sgt")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float("nan")


def health_sampler(url: str, token: str, stop: threading.Event, every: float = 0.02) -> list[float]:
    """``GET /health`` latencies (s), one request every ``every`` s until ``stop``; filled in place."""
    out: list[float] = []

    def run() -> None:
        with httpx.Client(base_url=url, timeout=30, headers={"Authorization": f"Bearer {token}"}) as http:
            while not stop.is_set():
                t = time.perf_counter()
                assert http.get("/api/v1/health").status_code == 200
                out.append(time.perf_counter() - t)
                time.sleep(every)

    threading.Thread(target=run, daemon=True).start()
    return out


def timed_submission(url: str, token: str, text: str, timeout: float = 600) -> float:
    """Seconds from the upload of a prediction file to its submission's last outcome."""
    headers = {"Authorization": f"Bearer {token}"}
    t = time.perf_counter()
    r = httpx.post(f"{url}/api/v1/submissions", files={"file": ("small.csv", text)}, headers=headers,
                   timeout=120)
    assert r.status_code == 202, r.text
    while (s := httpx.get(f"{url}/api/v1/submissions/{r.json()['id']}", headers=headers, timeout=30).json()
           )["status"] not in ("done", "failed"):
        assert time.perf_counter() - t < timeout, s
        time.sleep(0.05)
    assert s["status"] == "done", s
    return time.perf_counter() - t


def picture_queries(root: Path, n: int, seed: int = 0) -> list[tuple[str, dict]]:
    """``n`` distinct picture requests: a scene and up to 8 of its labels, coloured as outcomes."""
    rng = np.random.default_rng(seed)
    scenes = list(JacquardDataset(root))
    out = []
    for i in range(n):
        scene = scenes[i % len(scenes)]
        grasps = scene.grasps
        picked = [grasps[j] for j in rng.choice(len(grasps), size=min(8, len(grasps)), replace=False)]
        drawn = ";".join(",".join(f"{v:.2f}" for v in g.as_tuple()) for g in picked)
        out.append((scene.name, {"grasps": drawn,
                                 "colours": ",".join(rng.choice(["ok", "fail"], size=len(picked)))}))
    return out


def viewers(url: str, token: str, queries: list[tuple[str, dict]], n: int, stop, results,
            niceness: int = 0) -> None:
    """``n`` threads fetching pictures until ``stop`` (an event); their statuses and latencies put on
    ``results``. Run in a process of its own, so that these threads do not slow this process's
    ``/health`` measurements (they would, through its GIL, and nothing on the server would show).
    ``niceness`` > 0 stands in for clients on other machines: on a small box, 40 client threads at full
    priority take CPU from the server's trial workers, which remote clients would not."""
    if niceness:
        os.nice(niceness)
    found: dict = {"statuses": {}, "latencies": []}
    lock = threading.Lock()

    def run(seed: int) -> None:
        rng = np.random.default_rng(seed)
        with httpx.Client(base_url=url, timeout=60, headers={"Authorization": f"Bearer {token}"}) as http:
            while not stop.is_set():
                name, params = queries[rng.integers(len(queries))]
                t = time.perf_counter()
                r = http.get(f"/api/v1/scenes/{name}/image", params=params)
                with lock:
                    found["statuses"][r.status_code] = found["statuses"].get(r.status_code, 0) + 1
                    found["latencies"].append(time.perf_counter() - t)
                if r.status_code in (429, 503):  # a well-behaved client waits as it is told
                    time.sleep(float(r.headers.get("retry-after", 1)))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    results.put(found)


def shared(root: Path, tmp: Path, workers: int, big: int, viewer_threads: int, pictures: int,
           settle: float, unlimited: bool, skips: int | None = None, viewer_nice: int = 0) -> None:
    """A big submission, picture viewers and a small submission of three clients at once (issue #24),
    under the server's default rate limits, or none (``unlimited``: the viewers as fast as answered)."""
    tokens = {c: f"bench-client-{c}-{'x' * 16}" for c in "ABCD"}  # D: the /health sampler
    (tmp / "tokens").write_text("\n".join(tokens.values()) + "\n")
    limits = () if skips is None else ("--limits", str(tmp / "limits.toml"))
    if skips is not None:
        (tmp / "limits.toml").write_text(f"fair_share_skips = {skips}\n")
    labelled = [p for p in mixed_predictions(root, random_per_scene=2) if p.scene != "0_nosuchobject"]
    def file_of(n: int) -> str:  # a detector's file: two decimals (200,000 predictions: about 7.6 MB)
        rows = [f"{p.scene},{','.join(f'{v:.2f}' for v in p.grasp.as_tuple())}"
                for p in (labelled * (n // len(labelled) + 1))[:n]]
        return "scene,x,y,theta,opening,jaw\n" + "\n".join(rows) + "\n"

    small, large = file_of(100), file_of(big)
    queries = picture_queries(root, pictures)
    db = tmp / f"shared-{'open' if unlimited else 'limited'}-{skips}-{viewer_nice}.sqlite"  # a fresh store
    server = ServerProcess(root, db, workers,
                           extra=(*(OPEN_LIMITS if unlimited else ()), "--max-upload-mb", "16",  # long names
                                  "--token-file", str(tmp / "tokens"), *limits)).wait_ready()
    try:
        timed_submission(server.url, tokens["B"], small)  # warm the workers' scenes
        idle_s = statistics.median(timed_submission(server.url, tokens["B"], small) for _ in range(2))
        stop = threading.Event()
        idle_health = health_sampler(server.url, tokens["D"], stop)
        time.sleep(2.0)
        stop.set()
        t = time.perf_counter()
        r = httpx.post(f"{server.url}/api/v1/submissions", files={"file": ("big.csv", large)}, timeout=300,
                       headers={"Authorization": f"Bearer {tokens['A']}"})
        assert r.status_code == 202, r.text
        upload_s, big_id = time.perf_counter() - t, r.json()["id"]
        beside_big_s = statistics.median(  # the fair share alone
            timed_submission(server.url, tokens["B"], small) for _ in range(3))
        context = multiprocessing.get_context("spawn")
        stop, results = context.Event(), context.Queue()
        viewing = context.Process(target=viewers, args=(server.url, tokens["C"], queries, viewer_threads,
                                                        stop, results, viewer_nice))
        viewing.start()
        time.sleep(settle)  # the viewers running, the big submission's trials under way
        busy_health = health_sampler(server.url, tokens["D"], stop)
        busy_s = statistics.median(timed_submission(server.url, tokens["B"], small) for _ in range(3))
        time.sleep(settle)
        stop.set()
        fetched = results.get(timeout=120)
        viewing.join(timeout=30)
        progress = httpx.get(f"{server.url}/api/v1/submissions/{big_id}", timeout=30,
                             headers={"Authorization": f"Bearer {tokens['A']}"}).json()
    finally:
        server.stop()
    size_mb = len(large.encode()) / 1e6
    rates = "no rate limit" if unlimited else "the default rate limits"
    schedule = "default fair share" if skips is None else f"fair_share_skips {skips}"
    print(f"\nshared server ({workers} worker(s), {rates}, {schedule}, viewers at niceness {viewer_nice}): "
          f"client A {big} predictions ({size_mb:.1f} MB, "
          f"accepted in {upload_s:.1f} s), {viewer_threads} picture viewers of client C ({pictures} distinct "
          "pictures), client B 100 predictions")
    for name, lat in (("idle", idle_health), ("under load", busy_health)):
        print(f"  /health {name:10s} median {percentile(lat, 0.5) * 1e3:6.1f} ms  p99 "
              f"{percentile(lat, 0.99) * 1e3:6.1f} ms  ({len(lat)} requests)")
    print(f"  B's 100 predictions: idle {idle_s:.2f} s; beside A's submission {beside_big_s:.2f} s "
          f"({beside_big_s / idle_s:.2f}×); beside it and the viewers {busy_s:.2f} s "
          f"({busy_s / idle_s:.2f}×, target ≤ 2)")
    pics = fetched["latencies"]
    print(f"  pictures: {len(pics)} fetched, statuses {dict(sorted(fetched['statuses'].items()))}, "
          f"median {percentile(pics, 0.5) * 1e3:.1f} ms, p99 {percentile(pics, 0.99) * 1e3:.1f} ms")
    print(f"  A's submission meanwhile: {progress['done']} of {progress['predictions']} done, "
          f"status {progress['status']}, queue {progress.get('queue')}")


def load_and_crash(root: Path, tmp: Path, args: argparse.Namespace) -> None:
    """The load phase (every worker count) and the crash phase, as ``--phase`` asks."""
    warm_scene(root)
    grasps = [(s.name, list(g.as_tuple())) for s in JacquardDataset(root) for g in s.grasps]
    preds = mixed_predictions(root)
    text = csv_text(preds)
    expected = [(o.success if o.judged else None, o.reason, o.lift if o.judged else None)
                for o in evaluate_sgt(root, preds).outcomes]
    print(f"dataset: {len(grasps)} labelled grasps on {len(set(n for n, _ in grasps))} scenes; "
          f"each submission {len(preds)} predictions; {args.clients} clients × {args.seconds:g} s")
    if args.phase != "crash":
        for workers in args.workers:
            db = tmp / f"w{workers}.sqlite"
            server = ServerProcess(root, db, workers, extra=OPEN_LIMITS).wait_ready()
            try:
                t = time.perf_counter()
                httpx.post(f"{server.url}/api/v1/trials", timeout=60,
                           json={"scene": grasps[0][0], "grasps": [grasps[0][1]]})
                first = time.perf_counter() - t
                alone = load(server.url, grasps, args.clients, args.seconds / 2, args.max_requests)
                ids = submit(server.url, text, args.submissions)
                busy = load(server.url, grasps, args.clients, args.seconds, args.max_requests)
                waited = wait_done(server.url, ids, timeout=600)
            finally:
                server.stop()
            print(f"\n{workers} worker(s): first request {first * 1e3:.0f} ms (cold worker and scene)")
            for name, r in (("trials only", alone), ("trials + submissions", busy)):
                print(f"  {name:22s} {r['per_s']:7.1f} trials/s  p50 {r['p50_ms']:6.1f} ms  "
                      f"p95 {r['p95_ms']:6.1f} ms  statuses {r['statuses']}")
            print(f"  submissions finished {waited:.1f} s after the load; {check_store(db, ids, expected)}")
    if args.phase == "load":
        return
    # The crash: SIGKILL under load, restart on the same store.
    workers = args.workers[-1]
    db = tmp / "crash.sqlite"
    server = ServerProcess(root, db, workers, extra=OPEN_LIMITS).wait_ready()
    stop = threading.Event()
    ids = submit(server.url, text, args.submissions)
    loader = threading.Thread(target=lambda: load(server.url, grasps, args.clients, args.seconds,
                                                  args.max_requests, stop))
    loader.start()
    total = len(ids) * len(preds)
    deadline = time.monotonic() + args.seconds
    while (done_before := sum(SubmissionDB(db).outcome_counts(s)[0] for s in ids)) < total // 4:
        if time.monotonic() > deadline:
            break
        time.sleep(0.1)
    server.kill()
    stop.set()
    loader.join()
    server.stop()
    print(f"\ncrash: SIGKILL under load with {done_before}/{total} outcomes stored")
    server = ServerProcess(root, db, workers, extra=OPEN_LIMITS).wait_ready()
    try:
        waited = wait_done(server.url, ids, timeout=600)
    finally:
        server.stop()
    print(f"  restarted: every accepted submission done {waited:.1f} s later; "
          f"{check_store(db, ids, expected)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--max-requests", type=int, default=5000, help="per client and phase")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--submissions", type=int, default=3)
    ap.add_argument("--dataset", type=Path, help="a generated dataset (default: 2 built-in objects, 96 px)")
    ap.add_argument("--phase", choices=("all", "load", "crash", "shared"), default="all")
    ap.add_argument("--big", type=int, default=200_000, help="the shared phase's big submission")
    ap.add_argument("--viewers", type=int, default=40, help="picture-fetching threads of the shared phase")
    ap.add_argument("--pictures", type=int, default=64, help="distinct pictures they fetch")
    ap.add_argument("--rates", choices=("default", "unlimited", "both"), default="both",
                    help="the shared phase's rate limits: the server's defaults, none, or one run of each")
    ap.add_argument("--skips", type=int, nargs="+", default=[None],
                    help="fair_share_skips of the shared phase's server (default: the server's default)")
    ap.add_argument("--viewer-nice", type=int, nargs="+", default=[0],
                    help="niceness of the viewers' process (e.g. 0 19: beside the server, or as if remote)")
    ap.add_argument("--settle", type=float, default=3.0, help="seconds of load around B's submission")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-service-") as tmp:
        tmp = Path(tmp)
        root = args.dataset or make_dataset(tmp / "data")
        if args.phase in ("all", "load", "crash"):
            load_and_crash(root, tmp, args)
        if args.phase in ("all", "shared"):
            for unlimited in {"default": [False], "unlimited": [True], "both": [False, True]}[args.rates]:
                for skips in args.skips:
                    for nice in args.viewer_nice:
                        shared(root, tmp, args.workers[-1], args.big, args.viewers, args.pictures,
                               args.settle, unlimited, skips, nice)


if __name__ == "__main__":
    main()
