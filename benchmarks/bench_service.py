"""Benchmark: the SGT service under load, on loopback; then a crash under load and the restart.

Run: ``python benchmarks/bench_service.py [--clients 4] [--seconds 10] [--workers 1 2] [--submissions 3]``

* **warm scene**: one grasp on a scene rebuilt from its files (record, object store, depth, Scene)
  against the same grasp on the scene kept in the worker's cache, in this process.
* **load**: for each worker count, a real ``jacquard serve`` on 127.0.0.1, ``--clients`` threads
  sending one-grasp ``POST /api/v1/trials`` for ``--seconds`` while ``--submissions`` prediction files
  run; trials/s, p50/p95 latency, 503s (a full queue) and any other status; then every submitted
  grasp must have exactly one stored outcome, and the same outcomes as ``jacquard sgt``.
* **crash**: the same load, the server SIGKILLed mid-load, restarted on the same store: every accepted
  submission completes, none is counted twice (outcome rows = distinct predictions = predictions).

Bounded: loopback only, each client stops after ``--seconds`` or ``--max-requests``.
"""

from __future__ import annotations

import argparse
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
from jacquard.service.db import Store
from jacquard.service.trials import SceneCache, judge_grasps, load_scene
from jacquard.sgt import evaluate_sgt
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
    store = Store(db)
    for sid in ids:
        rows, distinct = store.outcome_counts(sid)
        assert rows == distinct == len(expected), (sid, rows, distinct, len(expected))
        _, page = store.outcomes(sid, 0, len(expected))
        assert [(o["success"], o["reason"], o["lift"]) for o in page] == expected, sid
    return (f"{len(ids)} submissions × {len(expected)} grasps: exactly one stored outcome each, "
            "as jacquard sgt")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--max-requests", type=int, default=5000, help="per client and phase")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--submissions", type=int, default=3)
    ap.add_argument("--dataset", type=Path, help="a generated dataset (default: 2 built-in objects, 96 px)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-service-") as tmp:
        tmp = Path(tmp)
        root = args.dataset or make_dataset(tmp / "data")
        warm_scene(root)
        grasps = [(s.name, list(g.as_tuple())) for s in JacquardDataset(root) for g in s.grasps]
        preds = mixed_predictions(root)
        text = csv_text(preds)
        expected = [(o.success if o.judged else None, o.reason, o.lift if o.judged else None)
                    for o in evaluate_sgt(root, preds).outcomes]
        print(f"dataset: {len(grasps)} labelled grasps on {len(set(n for n, _ in grasps))} scenes; "
              f"each submission {len(preds)} predictions; {args.clients} clients × {args.seconds:g} s")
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
        while (done_before := sum(Store(db).outcome_counts(s)[0] for s in ids)) < total // 4:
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


if __name__ == "__main__":
    main()
