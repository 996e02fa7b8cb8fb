"""Everything ``jacquard serve`` can be told, in one validated model (the CLI only fills it in).

The defaults are for a lab's server shared by a few groups; docs/service.md lists them with the threat
model they serve.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from jacquard.config.generate import EXECUTORS
from jacquard.errors import DataError
from jacquard.service.fairqueue import DEFAULT_SKIPS

MAX_QUERY_INT = 2**31 - 1  # the largest integer any query parameter takes (offsets, limits)


class Limits(BaseModel):
    """Bounds on what one client may ask: the server stays responsive whatever it is sent."""

    model_config = ConfigDict(extra="forbid")  # a misspelt limit in a file is an error, not a default

    max_grasps_per_request: int = Field(100, ge=1, description="grasps per POST /api/v1/trials request, "
                                        "and grasps drawn on one picture")
    max_upload_bytes: int = Field(8 * 1024 * 1024, ge=1, description="size of an uploaded prediction file")
    max_request_bytes: int = Field(9 * 1024 * 1024, ge=1)  # any request body
    max_predictions_per_submission: int = Field(200_000, ge=1)
    # The rate limit, per client (token, or address when open): a token bucket charged by cost.
    rate_per_second: float = Field(50.0, gt=0, description="cost units refilled per second, per client")
    rate_burst: int = Field(200, ge=1, description="cost units a client may spend at once")
    trial_cost: float = Field(5.0, ge=1)  # POST /trials and POST /submissions (a status read costs 1)
    # Added to a picture's request when it must be drawn, per megapixel (at least 1): a 1024² picture
    # costs about 0.3 CPU-s to draw and encode, some 300 status reads.
    render_cost: float = Field(20.0, ge=0)
    # Wrong tokens, per address: after this many, every token from that address waits (429).
    auth_failure_burst: int = Field(10, ge=1)
    auth_failures_per_minute: float = Field(6.0, gt=0)
    page_size: int = Field(500, ge=1)  # per-grasp outcomes per page, at most
    max_queued_trials: int = Field(64, ge=1)  # /trials requests waiting for a worker; more: 503
    # Trials a client may have waiting (its unfinished submissions' predictions without an outcome);
    # a submission that would go past it is refused with 429 and Retry-After.
    client_queue_quota: int = Field(400_000, ge=1)
    # The fair share: the client with the fewest waiting trials goes first, but none with work is passed
    # over more than this many units in a row (0: plain round robin across clients).
    fair_share_skips: int = Field(DEFAULT_SKIPS, ge=0)
    # Submissions judged against hidden labels, per client and rolling day (--hide-labels only).
    scored_submissions_per_day: int = Field(20, ge=1)
    # Pictures with grasps drawn: threads of their own, renders waiting (more: 503), cache size.
    render_threads: int = Field(1, ge=1)
    concurrent_pictures: int = Field(4, ge=1)  # picture requests in progress at once; the others wait
    max_waiting_renders: int = Field(32, ge=0)
    picture_cache_bytes: int = Field(64 * 1024 * 1024, ge=0)

    @model_validator(mode="after")
    def _quota_takes_a_submission(self) -> Limits:
        if self.client_queue_quota < self.max_predictions_per_submission:
            raise ValueError("client_queue_quota must be at least max_predictions_per_submission, or a "
                             "largest submission could never be queued")
        return self


def read_limits(path: Path | None = None, **given: float | int | None) -> Limits:
    """The limits of a TOML file (any field of :class:`Limits`), with the ``given`` ones (not None) on
    top; DataError naming the file when it is unreadable or a value is not allowed."""
    values: dict = {}
    if path is not None:
        try:
            values = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
            raise DataError(path, f"cannot read the limits file ({e})") from e
    values.update({k: v for k, v in given.items() if v is not None})
    try:
        return Limits.model_validate(values)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "limits"
        raise DataError(path or "limits", f"{where}: {first['msg']}") from None


class ServiceSettings(BaseModel):
    dataset: Path
    host: str = Field("127.0.0.1", description="address to bind (a non-loopback one needs a token file)")
    port: int = Field(8000, ge=0, le=65535, description="TCP port")
    workers: int = Field(1, ge=1, description="trial worker processes (or Ray actors)")
    db: Path = Field(Path("jacquard-service.sqlite"), description="SQLite job store (WAL)")
    token_file: Path | None = None  # one token per line; without it the server is open, loopback only
    admin_token_file: Path | None = None  # tokens that see every submission (and have no daily budget)
    hide_labels: bool = False
    # With hidden labels, send each scene's top-1 rectangle result of a submission (one bit of the hidden
    # labels per scene and submission); off by default, only the aggregate rectangle accuracy is sent.
    scene_rect_results: bool = False
    # Host names an open (loopback) server answers besides 127.0.0.1, localhost and ::1.
    allowed_hosts: tuple[str, ...] = ()
    executor: Literal[EXECUTORS] = Field("local", description="where trials run: worker processes here, "
                                         "or Ray actors")
    ray_address: str | None = None
    limits: Limits = Limits()
