"""Scene pictures with grasps drawn: drawn on a few threads of their own, once per distinct picture.

Drawing and encoding a 1024² PNG costs about 0.3 CPU-s, so pictures must never run on the threads that
answer the API's cheap requests, and must never run twice for the same query. :class:`Pictures` keeps
the encoded pictures (least recently used out first, bounded in bytes), runs a missing one on its own
bounded pool (at most ``max_waiting`` waiting: more is :class:`RenderBusy`, a 503), and gives the same
future to every request for a picture already being drawn; :class:`PictureGate` lets only a few
picture requests progress on the event loop at once, so that a cheap request arriving behind forty
of them waits for a few, not forty. A picture's ETag is a hash of what it shows
(the scene and the query) and of this server's run, so a client that has it gets a 304 without any work.
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import contextlib
import hashlib
import os
import re
import secrets
import sys
import threading
import weakref
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Hashable
from dataclasses import dataclass
from typing import Any

from jacquard.service.settings import Limits

PICTURE_PATH = re.compile(r"/api/v1/scenes/[^/]+/image")
NICENESS = 10  # the pictures' threads (Linux): below the API's threads and the trial workers


def _background() -> None:
    """Lower this thread's CPU priority (Linux keeps a niceness per thread): drawing pictures gets the
    CPU the API and the trials leave, never theirs."""
    if sys.platform == "linux":
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICENESS)


class RenderBusy(Exception):
    """Too many pictures are waiting to be drawn: refused (503), try again shortly."""


@dataclass(frozen=True)
class Picture:
    png: bytes
    etag: str


class Pictures:
    """Cached, bounded, single-flight drawing of pictures keyed by what they show."""

    def __init__(self, threads: int = 1, max_waiting: int = 32, cache_bytes: int = 64 * 1024 * 1024) -> None:
        self.max_waiting, self.cache_bytes = max_waiting, cache_bytes
        self._pool = cf.ThreadPoolExecutor(threads, thread_name_prefix="jacquard-pictures",
                                           initializer=_background)
        self._threads = threads
        self._salt = secrets.token_hex(8)  # a new server run: new tags (the dataset may have changed)
        self._lock = threading.Lock()
        self._cache: OrderedDict[Hashable, Picture] = OrderedDict()
        self._bytes = 0
        self._drawing: dict[Hashable, cf.Future] = {}
        self.renders = 0  # pictures drawn (each distinct one once while it stays cached)

    @classmethod
    def from_limits(cls, limits: Limits) -> Pictures:
        return cls(limits.render_threads, limits.max_waiting_renders, limits.picture_cache_bytes)

    def etag(self, key: Hashable) -> str:
        return '"' + hashlib.sha256(f"{self._salt}{key!r}".encode()).hexdigest()[:32] + '"'

    def cached(self, key: Hashable) -> Picture | None:
        with self._lock:
            found = self._cache.get(key)
            if found is not None:
                self._cache.move_to_end(key)
            return found

    def draw(self, key: Hashable, render: Callable[[], bytes]) -> cf.Future:
        """A future of the picture: cached, being drawn, or queued now (RenderBusy when too many wait)."""
        with self._lock:
            found = self._cache.get(key)
            if found is not None:
                done: cf.Future = cf.Future()
                done.set_result(found)
                return done
            if key in self._drawing:
                return self._drawing[key]
            if len(self._drawing) >= self._threads + self.max_waiting:
                raise RenderBusy(f"{len(self._drawing)} pictures are being drawn; try again shortly")
            future = self._pool.submit(self._render, key, render)
            self._drawing[key] = future
        return future

    def _render(self, key: Hashable, render: Callable[[], bytes]) -> Picture:
        try:
            picture = Picture(render(), self.etag(key))
            with self._lock:
                self.renders += 1
                self._keep(key, picture)
            return picture
        finally:
            with self._lock:
                self._drawing.pop(key, None)

    def _keep(self, key: Hashable, picture: Picture) -> None:
        size = len(picture.png)
        if size > self.cache_bytes:
            return
        self._cache[key] = picture
        self._bytes += size
        while self._bytes > self.cache_bytes:
            _, old = self._cache.popitem(last=False)
            self._bytes -= len(old.png)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class PictureGate:
    """ASGI middleware: at most ``limit`` picture requests progress at once (per event loop); the others
    wait, costing nothing, before any of their work."""

    def __init__(self, app: Callable[..., Awaitable[None]], limit: int) -> None:
        self.app, self.limit = app, limit
        self._gates: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, asyncio.Semaphore] = (
            weakref.WeakKeyDictionary())

    async def __call__(self, scope: dict[str, Any], receive: Callable, send: Callable) -> None:
        if scope["type"] != "http" or not PICTURE_PATH.fullmatch(scope["path"]):
            await self.app(scope, receive, send)
            return
        loop = asyncio.get_running_loop()
        gate = self._gates.get(loop)
        if gate is None:
            gate = self._gates[loop] = asyncio.Semaphore(self.limit)
        async with gate:
            await self.app(scope, receive, send)
