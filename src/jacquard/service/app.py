"""The SGT service's FastAPI app: ``create_app(settings)``.

Endpoints under ``/api/v1`` (the contract is docs/service.md): health, ``POST /trials`` (grasps on one
scene, answered synchronously by the trial workers), submissions (a prediction file in, its SGT
outcomes stored as the workers produce them, its rectangle accuracy at once), and the scene endpoints
and web page (:mod:`jacquard.service.scenes`, :mod:`jacquard.service.page`).

In front of the API sits :class:`~jacquard.service.guard.Guard` (host and origin, tokens, a rate limit
charged by cost, content types, body sizes); every answer carries the headers of
:class:`~jacquard.service.guard.SecurityHeaders`. A submission belongs to the caller who sent it: others
get 404 for it and never see it listed, an admin token sees all. Bad input of any kind is a 4xx whose
``detail`` says what is wrong in one sentence; a 500 means a bug.
"""

from __future__ import annotations

import asyncio
import logging
import re
import secrets
from contextlib import asynccontextmanager
from typing import Annotated

from fastapi import Depends, FastAPI, File, Form, Query, Request, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from jacquard.errors import DataError, UnknownSceneError
from jacquard.service.dataset import InvalidSceneName, ServiceDataset
from jacquard.service.db import UNFINISHED, BudgetSpent, SubmissionDB
from jacquard.service.fairqueue import QuotaExceeded
from jacquard.service.guard import (
    API,
    CALLER,
    LOOPBACK_NAMES,
    Caller,
    Guard,
    HeadAsGet,
    RateLimited,
    SecurityHeaders,
    TokenBuckets,
    check_exposure,
    retry_after,
)
from jacquard.service.intake import grasp_problem, read_upload
from jacquard.service.jobs import JobRunner, Overloaded, _is_worker_loss, make_executor
from jacquard.service.page import mount_page
from jacquard.service.pictures import PictureGate, Pictures, RenderBusy
from jacquard.service.scenes import scene_router
from jacquard.service.settings import MAX_QUERY_INT, ServiceSettings

log = logging.getLogger("jacquard.service")
SUBMISSION_ID = re.compile(r"[0-9a-f]{16}")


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


def _outcome(o: tuple[bool, str, float, bool, int | None]) -> dict:
    """One trial's answer; ``object`` (the id of the object lifted) only in a scene of several."""
    success, reason, lift, _, lifted = o
    return {"success": bool(success), "reason": reason, "lift": float(lift),
            **({} if lifted is None else {"object": int(lifted)})}


# --- the app --------------------------------------------------------------------------------------


def caller_of(request: Request) -> Caller:
    """Who sent the request, as the guard found it."""
    return request.scope[CALLER]


Who = Annotated[Caller, Depends(caller_of)]


def create_app(settings: ServiceSettings) -> FastAPI:
    """The service over ``settings.dataset``; its workers start with the app (lifespan) and stop with it.

    Raises DataError for a folder without scenes or a bad token file, JacquardError for an open
    server on a non-loopback host.
    """
    tokens = check_exposure(settings)
    data = ServiceDataset(settings.dataset, settings.hide_labels)
    limits = settings.limits
    buckets = TokenBuckets(limits.rate_per_second, limits.rate_burst)
    pictures = Pictures.from_limits(limits)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        store = SubmissionDB(settings.db)
        executor = make_executor(settings.executor, data.root, settings.workers, settings.ray_address)
        runner = JobRunner(store, data, executor, settings.workers, limits.max_queued_trials,
                           client_quota=limits.client_queue_quota,
                           fair_share_skips=limits.fair_share_skips).start()
        app.state.store, app.state.runner = store, runner
        try:
            yield
        finally:
            runner.stop()

    app = FastAPI(title="jacquard SGT service", version="1", lifespan=lifespan, redirect_slashes=False,
                  description="Simulated grasp trials on a Jacquard dataset generated by jacquard.")
    app.state.data, app.state.settings = data, settings
    hosts = frozenset({*LOOPBACK_NAMES, settings.host.lower(), *(h.lower() for h in settings.allowed_hosts)})
    app.add_middleware(PictureGate, limit=limits.concurrent_pictures)
    app.add_middleware(Guard, tokens=tokens, limits=limits, buckets=buckets, allowed_hosts=hosts)
    app.add_middleware(HeadAsGet)
    app.add_middleware(SecurityHeaders)
    _add_error_handlers(app, settings)

    def store() -> SubmissionDB:
        return app.state.store

    def owner_filter(caller: Caller) -> str | None:
        return None if caller.sees_all else caller.key

    @app.get(f"{API}/health")
    async def health() -> dict:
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
        if any(not judged for _, _, _, judged, _ in results):
            raise DataError("scene", f"scene {request.scene} cannot be simulated ({results[0][1]}): its "
                                     "scene record or object is missing or damaged")
        return {"scene": request.scene, "outcomes": [_outcome(r) for r in results]}

    @app.post(f"{API}/submissions", status_code=202)
    async def submit(caller: Who,
                     file: UploadFile = File(..., description="a prediction file: --jacquard-output, CSV "
                                                             "or JSON"),
                     format: str | None = Form(None, description="jacquard, csv or json (else detected)"),
                     resolution: int | None = Form(None, ge=1, le=100_000,
                                                   description="image size in px the predictions were "
                                                               "made at")) -> JSONResponse:
        """Queue a prediction file's predictions for SGT; its rectangle accuracy is computed at once.

        With hidden labels, each client (but an admin) has a budget of scored submissions a day; every
        client has a quota of waiting trials (both 429 with Retry-After)."""
        per_day = limits.scored_submissions_per_day if settings.hide_labels and not caller.admin else None
        if per_day is not None:  # refused before the work of reading the file
            await run_in_threadpool(store().check_budget, caller.key, per_day)
        content = await file.read(limits.max_upload_bytes + 1)
        if len(content) > limits.max_upload_bytes:
            return JSONResponse({"detail": f"the uploaded file is more than the {limits.max_upload_bytes} "
                                           "bytes this server takes"}, status_code=413)
        upload = await run_in_threadpool(read_upload, data, content, file.filename, format or None,
                                         resolution, limits.max_predictions_per_submission)
        n = len(upload.predictions)
        runner: JobRunner = app.state.runner
        runner.reserve(caller.key, n)
        sid = secrets.token_hex(8)
        try:
            await run_in_threadpool(
                store().add_submission, sid, upload.filename, upload.fmt, upload.resolution,
                [(p.scene, p.grasp.as_tuple()) for p in upload.predictions], upload.rect_correct,
                upload.rect_accuracy, upload.rect_images, caller.key, per_day)
        except BaseException:
            runner.release(caller.key, n)
            raise
        runner.enqueue(sid, caller.key, n)
        return JSONResponse({"id": sid, "status": "queued", "predictions": n}, status_code=202)

    @app.get(f"{API}/submissions")
    def submissions(caller: Who, limit: int = Query(100, ge=1, le=1000)) -> dict:
        """The caller's newest submissions first (an admin's: everyone's), without the per-scene list."""
        return {"submissions": [shown(s, caller)
                                for s in store().summaries(limit, owner=owner_filter(caller))]}

    def shown(summary: dict, caller: Caller) -> dict:
        """A summary as this caller may see it: its place in the queue while it waits; with hidden
        labels, no per-scene rectangle result unless the operator allows them (or an admin asks)."""
        if summary["status"] in UNFINISHED:
            summary["queue"] = app.state.runner.place(summary["id"])
        if settings.hide_labels and not settings.scene_rect_results and not caller.admin:
            for scene in summary.get("scenes", ()):
                scene["rect_correct"] = None
        return summary

    def summary_or_404(sid: str, caller: Caller) -> dict:
        found = store().summary(sid, owner=owner_filter(caller)) if SUBMISSION_ID.fullmatch(sid) else None
        if found is None:
            raise UnknownSubmission(sid)  # another's submission: as if it did not exist
        return shown(found, caller)

    @app.get(f"{API}/submissions/{{sid}}")
    def submission(sid: str, caller: Who) -> dict:
        """Status, progress, place in the queue, SGT success rate, rectangle accuracy, per-scene results."""
        return summary_or_404(sid, caller)

    @app.get(f"{API}/submissions/{{sid}}/outcomes")
    def outcomes(sid: str, caller: Who, offset: int = Query(0, ge=0, le=MAX_QUERY_INT),
                 limit: int | None = Query(None, ge=1, le=MAX_QUERY_INT),
                 scene: str | None = Query(None, max_length=256)) -> dict:
        """Per-grasp outcomes in prediction order, a page at a time (``reason`` "pending" until run)."""
        summary_or_404(sid, caller)
        limit = min(limit or limits.page_size, limits.page_size)
        total, page = store().outcomes(sid, offset, limit, scene)
        return {"total": total, "offset": offset, "limit": limit, "outcomes": page}

    app.include_router(scene_router(data, settings.limits, pictures, buckets))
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

    @app.exception_handler(RenderBusy)
    async def render_busy(_: Request, e: RenderBusy) -> JSONResponse:
        return error(503, f"the picture renderer is busy: {e}", {"Retry-After": "1"})

    @app.exception_handler(RateLimited)
    async def rate_limited(_: Request, e: RateLimited) -> JSONResponse:
        return error(429, e.detail, retry_after(e.wait))

    @app.exception_handler(QuotaExceeded)
    async def over_quota(_: Request, e: QuotaExceeded) -> JSONResponse:
        return error(429, f"too many trials waiting: {e}; retry when some have run", retry_after(e.wait))

    @app.exception_handler(BudgetSpent)
    async def budget_spent(_: Request, e: BudgetSpent) -> JSONResponse:
        per_day = settings.limits.scored_submissions_per_day
        return error(429, f"this server scores {per_day} submissions per client a day against its hidden "
                          f"labels, and this client has had them ({e}); retry in {e.wait / 3600:.1f} h",
                     retry_after(e.wait))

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
