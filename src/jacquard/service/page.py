"""The web page of the service: one HTML file, its script and style sheet, no build step.

The page is public (it holds no data); everything it shows it fetches from ``/api/v1`` with the
visitor's token, so the API's own checks guard every figure and picture.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC = Path(__file__).parent / "static"
NO_STORE = {"Cache-Control": "no-cache"}  # a new release's page is picked up at once


def mount_page(app: FastAPI) -> None:
    """Serve the page at ``/`` and its assets under ``/static/``."""

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html", headers=NO_STORE)

    app.mount("/static", StaticFiles(directory=STATIC), name="static")
