"""The SGT service's FastAPI app: ``create_app(settings)``.

Endpoints under ``/api/v1`` (the contract is docs/service.md): health, ``POST /trials`` (grasps on one
scene, answered synchronously by the trial workers), submissions (a prediction file in, its SGT
outcomes stored as the workers produce them, its rectangle accuracy at once), and the scene endpoints
and web page (:mod:`jacquard.service.scenes`, :mod:`jacquard.service.page`).

In front of the API sits :class:`Guard`: bearer tokens (``--token-file``), a token bucket per client
(429), a size limit on every request body (413) and the content type each upload must have (415).
Bad input of any kind is a 4xx whose ``detail`` says what is wrong in one sentence; a 500 means a bug.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import re
import secrets
import threading
import time
from collections.abc import Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any

from fastapi import FastAPI, File, Form, Query, Request, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from jacquard.errors import DataError, JacquardError, UnknownSceneError
from jacquard.service.dataset import InvalidSceneName, ServiceDataset
from jacquard.service.db import Store
from jacquard.service.intake import grasp_problem, read_upload
from jacquard.service.jobs import JobRunner, Overloaded, _is_worker_loss, make_executor
from jacquard.service.page import mount_page
from jacquard.service.scenes import scene_router
from jacquard.service.settings import Limits, ServiceSettings

API = "/api/v1"
log = logging.getLogger("jacquard.service")
SUBMISSION_ID = re.compile(r"[0-9a-f]{16}")
BODY_TYPES = {(f"{API}/trials", "POST"): "application/json",
              (f"{API}/submissions", "POST"): "multipart/form-data"}

Scope = dict[str, Any]
ASGIApp = Callable[[Scope, Callable, Callable], Awaitable[None]]


# --- start-up checks ------------------------------------------------------------------------------


def read_tokens(path: str | Path) -> frozenset[str]:
    """The accepted bearer tokens: one a line (blank lines and ``#`` comments ignored)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(path, f"cannot read the token file ({e})") from e
    tokens = frozenset(t.strip() for t in lines if t.strip() and not t.strip().startswith("#"))
    if not tokens:
        raise DataError(path, "the token file holds no token")
    if any(len(t) < 16 or any(c.isspace() for c in t) for t in tokens):
        raise DataError(path, "every token must be at least 16 characters without spaces")
    return tokens


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_exposure(settings: ServiceSettings) -> frozenset[str] | None:
    """The tokens, or None on loopback without a token file; refuses an open non-loopback server."""
    if settings.token_file is not None:
        return read_tokens(settings.token_file)
    if not is_loopback(settings.host):
        raise JacquardError(f"refusing to serve on {settings.host} without --token-file: an open server "
                            "is allowed on loopback (127.0.0.1, ::1) only")
    return None


# --- the guard in front of the API -----------------------------------------------------------------


async def send_error(send: Callable, status: int, detail: str, headers: dict[str, str] | None = None) -> None:
    body = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


class TokenBuckets:
    """A token bucket per client: ``rate`` requests per second on average, ``burst`` at once."""

    def __init__(self, rate: float, burst: int, max_clients: int = 10_000) -> None:
        self.rate, self.burst, self.max_clients = rate, burst, max_clients
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def take(self, client: str) -> float:
        """0 when the request may go ahead, else the seconds until it could."""
        now = time.monotonic()
        with self._lock:
            level, then = self._buckets.get(client, (float(self.burst), now))
            level = min(float(self.burst), level + (now - then) * self.rate)
            if level < 1.0:
                self._buckets[client] = (level, now)
                return (1.0 - level) / self.rate
            if len(self._buckets) >= self.max_clients and client not in self._buckets:
                cutoff = now - self.burst / self.rate  # buckets full again by now: forget them
                self._buckets = {k: v for k, v in self._buckets.items() if v[1] > cutoff}
            self._buckets[client] = (level - 1.0, now)
            return 0.0


class Guard:
    """ASGI middleware for ``/api/``: token (401), rate (429), content type (415), body size (413)."""

    def __init__(self, app: ASGIApp, tokens: frozenset[str] | None, limits: Limits) -> None:
        self.app, self.tokens, self.limits = app, tokens, limits
        self.buckets = TokenBuckets(limits.rate_per_second, limits.rate_burst)

    def _token_ok(self, header: str) -> str | None:
        scheme, _, token = header.partition(" ")
        token = token.strip()
        if scheme.lower() != "bearer" or not token:
            return None
        ok = False
        for t in self.tokens or ():
            ok |= hmac.compare_digest(t.encode(), token.encode())
        return token if ok else None

    async def __call__(self, scope: Scope, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http" or not scope["path"].startswith("/api/"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        client = (scope.get("client") or ("unknown", 0))[0]
        if self.tokens is not None:
            token = self._token_ok(headers.get("authorization", ""))
            if token is None:
                await send_error(send, 401, "a valid bearer token is required (Authorization: Bearer "
                                            "<token>)", {"WWW-Authenticate": "Bearer"})
                return
            client = "token:" + token
        wait = self.buckets.take(client)
        if wait > 0:
            await send_error(send, 429, f"too many requests from this client; retry in {wait:.1f} s",
                             {"Retry-After": str(max(1, round(wait)))})
            return
        expected = BODY_TYPES.get((scope["path"].rstrip("/"), scope["method"]))
        if expected is not None:
            given = headers.get("content-type", "").split(";")[0].strip().lower()
            if given != expected:
                await send_error(send, 415, f"this endpoint takes {expected}, not "
                                            f"{given or 'no content type'}")
                return
        limit = self.limits.max_request_bytes
        length = headers.get("content-length")
        if length is not None:
            if not length.isdigit():
                await send_error(send, 400, "the Content-Length header is not a number")
                return
            if int(length) > limit:
                await send_error(send, 413, f"the request body is {int(length)} bytes, more than the "
                                            f"{limit} this server takes")
                return
        if scope["method"] in ("POST", "PUT", "PATCH"):
            chunks, size = [], 0
            while True:
                message = await receive()
                if message["type"] == "http.disconnect":
                    return
                chunk = message.get("body", b"")
                size += len(chunk)
                if size > limit:
                    await send_error(send, 413, f"the request body is more than the {limit} bytes this "
                                                "server takes")
                    return
                chunks.append(chunk)
                if not message.get("more_body", False):
                    break
            body = b"".join(chunks)
            sent = False

            async def replay() -> dict:
                nonlocal sent
                if not sent:
                    sent = True
                    return {"type": "http.request", "body": body, "more_body": False}
                return await receive()

            await self.app(scope, replay, send)
            return
        await self.app(scope, receive, send)


# --- request and answer models ---------------------------------------------------------------------

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class TrialsRequest(BaseModel):
    """Grasps ``[x, y, theta, opening, jaw]`` in the scene's own pixels and Jacquard's degrees."""

    model_config = ConfigDict(extra="forbid")
    scene: str = Field(max_length=256)
    grasps: list[list[FiniteFloat]]


def validation_detail(error: RequestValidationError) -> str:
    """One sentence from pydantic's list of errors: where the first is, and what it is."""
    errors = error.errors()
    if not errors:
        return "the request is not valid"
    first = errors[0]
    where = ".".join(str(p) for p in first.get("loc", ()) if p not in ("body",)) or "body"
    more = f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})" if len(errors) > 1 else ""
    return f"{where}: {first.get('msg', 'invalid')}{more}"


def _outcome(o: tuple[bool, str, float, bool]) -> dict:
    success, reason, lift, _ = o
    return {"success": bool(success), "reason": reason, "lift": float(lift)}


# --- the app --------------------------------------------------------------------------------------


def create_app(settings: ServiceSettings) -> FastAPI:
    """The service over ``settings.dataset``; its workers start with the app (lifespan) and stop with it.

    Raises DataError for a folder without scenes or a bad token file, JacquardError for an open
    server on a non-loopback host.
    """
    tokens = check_exposure(settings)
    data = ServiceDataset(settings.dataset, settings.hide_labels)
    limits = settings.limits

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        store = Store(settings.db)
        executor = make_executor(settings.executor, data.root, settings.workers, settings.ray_address)
        runner = JobRunner(store, data, executor, settings.workers, limits.max_queued_trials).start()
        app.state.store, app.state.runner = store, runner
        try:
            yield
        finally:
            runner.stop()

    app = FastAPI(title="jacquard SGT service", version="1", lifespan=lifespan,
                  description="Simulated grasp trials on a Jacquard dataset generated by jacquard.")
    app.state.data, app.state.settings = data, settings
    app.add_middleware(Guard, tokens=tokens, limits=limits)
    _add_error_handlers(app, settings)

    def store() -> Store:
        return app.state.store

    @app.get(f"{API}/health")
    def health() -> dict:
        return {"status": "ok", "scenes": len(data.scenes), "hide_labels": settings.hide_labels,
                "workers": settings.workers}

    @app.post(f"{API}/trials")
    async def trials(request: TrialsRequest) -> dict:
        """The outcome of each grasp on the scene (run now by the trial workers)."""
        data.get(request.scene)
        n = len(request.grasps)
        if n == 0:
            raise DataError("grasps", "no grasps to try")
        if n > limits.max_grasps_per_request:
            raise DataError("grasps", f"{n} grasps, more than the {limits.max_grasps_per_request} one "
                                      "request may hold")
        for i, g in enumerate(request.grasps):
            problem = grasp_problem(g)
            if problem:
                raise DataError(f"grasps.{i}", problem)
        results = await asyncio.wrap_future(app.state.runner.trials(request.scene, request.grasps))
        if any(not judged for *_, judged in results):
            raise DataError("scene", f"scene {request.scene} cannot be simulated ({results[0][1]}): its "
                                     "scene record or object is missing or damaged")
        return {"scene": request.scene, "outcomes": [_outcome(r) for r in results]}

    @app.post(f"{API}/submissions", status_code=202)
    async def submit(file: UploadFile = File(..., description="a prediction file: --jacquard-output, CSV "
                                                             "or JSON"),
                     format: str | None = Form(None, description="jacquard, csv or json (else detected)"),
                     resolution: int | None = Form(None, ge=1, le=100_000,
                                                   description="image size in px the predictions were "
                                                               "made at")) -> JSONResponse:
        """Queue a prediction file's predictions for SGT; its rectangle accuracy is computed at once."""
        content = await file.read(limits.max_upload_bytes + 1)
        if len(content) > limits.max_upload_bytes:
            return JSONResponse({"detail": f"the uploaded file is more than the {limits.max_upload_bytes} "
                                           "bytes this server takes"}, status_code=413)
        upload = await run_in_threadpool(read_upload, data, content, file.filename, format or None,
                                         resolution, limits.max_predictions_per_submission)
        sid = secrets.token_hex(8)
        await run_in_threadpool(
            store().add_submission, sid, upload.filename, upload.fmt, upload.resolution,
            [(p.scene, p.grasp.as_tuple()) for p in upload.predictions], upload.rect_correct,
            upload.rect_accuracy, upload.rect_images)
        app.state.runner.enqueue(sid)
        return JSONResponse({"id": sid, "status": "queued", "predictions": len(upload.predictions)},
                            status_code=202)

    @app.get(f"{API}/submissions")
    def submissions(limit: int = Query(100, ge=1, le=1000)) -> dict:
        """The newest submissions first (summaries without the per-scene list)."""
        return {"submissions": store().summaries(limit)}

    def summary_or_404(sid: str) -> dict:
        found = store().summary(sid) if SUBMISSION_ID.fullmatch(sid) else None
        if found is None:
            raise UnknownSubmission(sid)
        return found

    @app.get(f"{API}/submissions/{{sid}}")
    def submission(sid: str) -> dict:
        """Status, progress, SGT success rate, rectangle accuracy and per-scene results."""
        return summary_or_404(sid)

    @app.get(f"{API}/submissions/{{sid}}/outcomes")
    def outcomes(sid: str, offset: int = Query(0, ge=0), limit: int | None = Query(None, ge=1),
                 scene: str | None = Query(None, max_length=256)) -> dict:
        """Per-grasp outcomes in prediction order, a page at a time (``reason`` "pending" until run)."""
        summary_or_404(sid)
        limit = min(limit or limits.page_size, limits.page_size)
        total, page = store().outcomes(sid, offset, limit, scene)
        return {"total": total, "offset": offset, "limit": limit, "outcomes": page}

    app.include_router(scene_router(data, settings.limits))
    mount_page(app)
    return app


class UnknownSubmission(LookupError):
    pass


def _add_error_handlers(app: FastAPI, settings: ServiceSettings) -> None:
    def error(status: int, detail: str, headers: dict[str, str] | None = None) -> JSONResponse:
        return JSONResponse({"detail": detail}, status_code=status, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def invalid(_: Request, e: RequestValidationError) -> JSONResponse:
        return error(422, validation_detail(e))

    @app.exception_handler(InvalidSceneName)
    async def bad_name(_: Request, e: InvalidSceneName) -> JSONResponse:
        return error(400, str(e))

    @app.exception_handler(UnknownSceneError)
    async def unknown_scene(_: Request, e: UnknownSceneError) -> JSONResponse:
        return error(404, e.reason)  # the reason only: the path would show the server's folders

    @app.exception_handler(UnknownSubmission)
    async def unknown_submission(_: Request, e: UnknownSubmission) -> JSONResponse:
        return error(404, f"no submission {e.args[0]!r}")

    @app.exception_handler(DataError)
    async def bad_data(_: Request, e: DataError) -> JSONResponse:
        return error(422, str(e))

    @app.exception_handler(Overloaded)
    async def overloaded(_: Request, e: Overloaded) -> JSONResponse:
        return error(503, f"the trial workers are busy: {e}", {"Retry-After": "1"})

    @app.exception_handler(Exception)
    async def bug(_: Request, e: Exception) -> JSONResponse:
        if _is_worker_loss(e):
            return error(503, "a trial worker stopped while running this request; try again",
                         {"Retry-After": "1"})
        log.exception("internal error")
        return error(500, f"internal error ({type(e).__name__}); this is a bug, please report it")


def serve(settings: ServiceSettings) -> None:
    """Run the app on uvicorn at ``settings.host``:``settings.port`` until stopped."""
    import uvicorn

    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info",
                timeout_graceful_shutdown=5)
