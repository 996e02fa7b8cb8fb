"""Everything ``jacquard serve`` can be told, in one validated model (the CLI only fills it in)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field


class Limits(BaseModel):
    """Bounds on what one client may ask: the server stays responsive whatever it is sent."""

    max_grasps_per_request: int = Field(100, ge=1)  # POST /api/v1/trials
    max_upload_bytes: int = Field(8 * 1024 * 1024, ge=1)  # POST /api/v1/submissions, the file
    max_request_bytes: int = Field(9 * 1024 * 1024, ge=1)  # any request body
    max_predictions_per_submission: int = Field(200_000, ge=1)
    rate_per_second: float = Field(50.0, gt=0)  # per client (token, or address when open)
    rate_burst: int = Field(200, ge=1)
    page_size: int = Field(500, ge=1)  # per-grasp outcomes per page, at most
    max_queued_trials: int = Field(64, ge=1)  # /trials requests waiting for a worker; more: 503


class ServiceSettings(BaseModel):
    dataset: Path
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    workers: int = Field(1, ge=1)
    db: Path = Path("jacquard-service.sqlite")
    token_file: Path | None = None  # one token per line; without it the server is open, loopback only
    hide_labels: bool = False
    executor: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    limits: Limits = Limits()
