"""What the service tests share: a tiny generated dataset, prediction files, a real server process."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate
from jacquard.grasp import Grasp
from jacquard.sgt.predictions import Prediction

RES = 96
LOOPBACK = "http://127.0.0.1"  # a TestClient's base URL: an open server answers to loopback names only


def make_dataset(out: Path) -> Path:
    """Two built-in objects, one geometry-only scene each, at 96 px (a few seconds)."""
    config = GenerateConfig(resolution=RES, scenes_per_object=1, seed=0, render={"enabled": False},
                            annotation=AnnotationConfig(sampler=SamplerConfig(candidates=40)))
    summary = generate("builtin:2", out, config, workers=1)
    assert summary.ok == 2, [s.error for s in summary.scenes]
    return out


def mixed_predictions(root: Path, random_per_scene: int = 12, seed: int = 0) -> list[Prediction]:
    """Each scene's labels, random rectangles on it (mostly failures), one off the image (no_surface)
    and one on a scene the dataset does not have (unjudged)."""
    rng = np.random.default_rng(seed)
    out: list[Prediction] = []
    for s in JacquardDataset(root):
        for g in s.grasps:
            out.append(Prediction(s.name, g, len(out)))
        for _ in range(random_per_scene):
            g = Grasp(*rng.uniform([5, 5, -90, 4, 2], [RES - 5, RES - 5, 90, 25, 6]))
            out.append(Prediction(s.name, g, len(out)))
        out.append(Prediction(s.name, Grasp(RES * 4, 10, 0, 10, 3), len(out)))
    out.append(Prediction("0_nosuchobject", Grasp(10, 10, 0, 10, 3), len(out)))
    return out


def csv_text(predictions: list[Prediction]) -> str:
    rows = ["scene,x,y,theta,opening,jaw"]
    rows += [f"{p.scene},{','.join(repr(v) for v in p.grasp.as_tuple())}" for p in predictions]
    return "\n".join(rows) + "\n"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """``jacquard serve`` in its own process (and session) on a free loopback port."""

    def __init__(self, root: Path, db: Path, workers: int = 1, log: Path | None = None,
                 extra: tuple[str, ...] = ()) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = open(log or db.with_suffix(f".{self.port}.log"), "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "jacquard.cli", "serve", "--dataset", str(root), "--db", str(db),
             "--port", str(self.port), "--workers", str(workers), *extra],
            stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True, env={**os.environ})

    def wait_ready(self, timeout: float = 60.0) -> ServerProcess:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                log = Path(self.log.name).read_text()
                raise RuntimeError(f"server exited with {self.proc.returncode}: {log}")
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=2).status_code in (200, 401):  # 401: tokens
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise TimeoutError(f"server not ready after {timeout} s")

    def children(self) -> list[int]:
        """Process ids of the server's children (its trial workers)."""
        out = []
        for task in Path(f"/proc/{self.proc.pid}/task").glob("*"):
            try:
                out += [int(p) for p in (task / "children").read_text().split()]
            except OSError:
                continue
        return out

    def kill(self) -> None:
        """SIGKILL the server alone, as a crash would (its workers must notice by themselves)."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        """End the server and anything left of its session."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.log.close()


def wait_until_done(get, sid: str, timeout: float = 120.0) -> dict:
    """Poll a submission (``get(url) -> response``) until it is done or failed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        summary = get(f"/api/v1/submissions/{sid}").json()
        if summary["status"] in ("done", "failed"):
            return summary
        time.sleep(0.2)
    raise TimeoutError(f"submission {sid} not done after {timeout} s: {summary}")
