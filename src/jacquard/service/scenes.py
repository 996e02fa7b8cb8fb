"""The scene endpoints: what a client may see of each scene, and its pictures with grasps drawn.

A scene is only ever found through :meth:`ServiceDataset.get` (a request's name is a key, never a
path) and a file only through the scene's own kinds, so nothing outside the dataset, and with hidden
labels nothing but the detector's inputs (RGB, depth, stereo depth, mask), is ever sent. A picture with
grasps drawn is drawn once per distinct query, on the pictures' own threads, and kept with its ETag
(:mod:`jacquard.service.pictures`); drawing it costs the caller more of its rate than a read.
"""

from __future__ import annotations

import asyncio
import math
import re
from dataclasses import dataclass
from pathlib import Path

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import FileResponse, Response

from jacquard.errors import DataError, UnknownSceneError
from jacquard.formats.jacquard import group_grasps
from jacquard.grasp import Grasp
from jacquard.service.dataset import InvalidSceneName, PublishedScene, ServiceDataset
from jacquard.service.guard import CALLER, TokenBuckets
from jacquard.service.pictures import Pictures
from jacquard.service.settings import Limits

MEDIA_TYPES = {"rgb": "image/png", "mask": "image/png", "perfect_depth": "image/tiff",
               "stereo_depth": "image/tiff"}
DEPTH_KINDS = {"perfect": "perfect_depth", "stereo": "stereo_depth"}
CACHE = {"Cache-Control": "private, max-age=300"}  # a served dataset does not change while it runs
PICTURE_CACHE = {"Cache-Control": "private, max-age=3600"}  # a picture shows only what its query says
_OUTCOME_WORD = re.compile(r"[A-Za-z_]{1,16}")


@dataclass(frozen=True)
class DrawRequest:
    """The grasps of an ``image?grasps=...&colours=...`` query, checked against the scene's size."""

    grasps: list[Grasp]
    colours: list[str]


def _bad_query(message: str) -> HTTPException:
    return HTTPException(status_code=422, detail=message)


def parse_draw_query(grasps: str | None, colours: str | None, width: int, height: int,
                     max_grasps: int) -> DrawRequest:
    """``x,y,theta,opening,jaw;...`` and ``ok,fail,...``; HTTP 422 naming what is wrong."""
    rows = [r for r in (grasps or "").split(";") if r.strip()]
    if len(rows) > max_grasps:
        raise _bad_query(f"too many grasps: {len(rows)} given, at most {max_grasps} per request")
    size = max(width, height)
    parsed = []
    for i, row in enumerate(rows, start=1):
        parts = row.split(",")
        if len(parts) != 5:
            raise _bad_query(f"grasp {i} has {len(parts)} values, expected 5: x,y,theta,opening,jaw")
        try:
            x, y, theta, opening, jaw = (float(p) for p in parts)
        except ValueError:
            raise _bad_query(f"grasp {i} has a value that is not a number: {row.strip()[:80]!r}") from None
        if not all(math.isfinite(v) for v in (x, y, theta, opening, jaw)):
            raise _bad_query(f"grasp {i} has a value that is not finite: {row.strip()[:80]!r}")
        if not (-width <= x <= 2 * width and -height <= y <= 2 * height):
            raise _bad_query(f"grasp {i} has its centre ({x:g}, {y:g}) far outside the "
                             f"{width}×{height} image")
        if abs(theta) > 3600:
            raise _bad_query(f"grasp {i} has an angle of {theta:g}°, expected degrees within ±3600")
        if not (0 <= opening <= 2 * size and 0 <= jaw <= 2 * size):
            raise _bad_query(f"grasp {i} has an opening or jaw outside 0–{2 * size} px")
        parsed.append(Grasp(x, y, theta, opening, jaw))
    words = [w.strip() for w in colours.split(",")] if colours and colours.strip() else []
    if words and len(words) != len(parsed):
        raise _bad_query(f"{len(words)} colours given for {len(parsed)} grasps; give one per grasp")
    for w in words:
        if not _OUTCOME_WORD.fullmatch(w):
            raise _bad_query(f"colour {w[:20]!r} is not a word such as ok, fail or unjudged")
    return DrawRequest(parsed, words or ["unknown"] * len(parsed))


def image_size(scene: PublishedScene) -> tuple[int, int]:
    """(width, height) from the first image file's header (no pixels decoded); DataError if none."""
    try:
        return _header_size(scene)
    except DataError:
        raise
    except Exception as e:  # Pillow and tifffile raise many types for damaged files
        raise DataError(scene.scene.prefix, f"cannot read an image header ({type(e).__name__})") from None


def _header_size(scene: PublishedScene) -> tuple[int, int]:
    s = scene.scene
    if s.has("rgb") or s.has("mask"):
        from PIL import Image

        with Image.open(s.path("rgb" if s.has("rgb") else "mask")) as im:
            return im.size
    for kind in ("perfect_depth", "stereo_depth"):
        if s.has(kind):
            import tifffile

            with tifffile.TiffFile(s.path(kind)) as tif:
                h, w = tif.pages[0].shape[:2]
                return int(w), int(h)
    raise DataError(s.prefix, "the scene has no image")


def render_cost(limits: Limits, width: int, height: int) -> float:
    """What drawing a picture adds to its request's cost: ``render_cost`` per megapixel, at least 1."""
    return max(1.0, limits.render_cost * width * height / 1e6)


def draw_picture(scene: PublishedScene, asked: DrawRequest) -> bytes:
    """The scene's picture (RGB, else its shaded height) with the grasps drawn, as PNG bytes."""
    from jacquard.visualize import OUTLINE_COLOUR, base_image, draw_grasps, outcome_colour, png_bytes

    try:
        base, _ = base_image(scene.scene)
    except DataError as e:
        raise HTTPException(500, f"scene {scene.name}'s image cannot be read") from e
    if base is None:
        raise HTTPException(404, f"scene {scene.name} has no image to draw on")
    return png_bytes(draw_grasps(base, asked.grasps, colours=[outcome_colour(w) for w in asked.colours],
                                 outline=OUTLINE_COLOUR))


def scene_router(data: ServiceDataset, limits: Limits | None = None, pictures: Pictures | None = None,
                 buckets: TokenBuckets | None = None) -> APIRouter:
    """``/api/v1/scenes...``: listing, metadata, RGB, depth, mask, drawn grasps and (open labels
    only) the grasp labels. ``limits`` bounds the grasps of one drawing (default: ``Limits()``);
    ``pictures`` draws and keeps the pictures (default: its own, from ``limits``); ``buckets``, the
    rate limit, is charged :func:`render_cost` for a picture that must be drawn."""
    limits = limits or Limits()
    drawn = pictures or Pictures.from_limits(limits)
    router = APIRouter(prefix="/api/v1/scenes", tags=["scenes"])
    sizes: dict[str, tuple[int, int]] = {}

    def lookup(name: str) -> PublishedScene:
        try:
            return data.get(name)
        except InvalidSceneName:
            raise HTTPException(400, f"{name[:80]!r} is not a scene name; names look like "
                                     "<k>_<object id>, as listed by /api/v1/scenes") from None
        except UnknownSceneError:
            raise HTTPException(404, f"this dataset has no scene {name!r}") from None

    def size_of(scene: PublishedScene) -> tuple[int, int]:
        if scene.name not in sizes:
            try:
                sizes[scene.name] = image_size(scene)
            except DataError as e:
                raise HTTPException(500, f"scene {scene.name}'s image files cannot be read") from e
        return sizes[scene.name]

    def published_file(scene: PublishedScene, kind: str, what: str) -> Path:
        """The file of one of the scene's published kinds, checked to lie inside the dataset."""
        if kind not in scene.files(data.hide_labels):
            raise HTTPException(404, f"scene {scene.name} has no {what}")
        path = scene.scene.path(kind)
        if not path.resolve().is_relative_to(data.root):
            raise HTTPException(404, f"scene {scene.name} has no {what} inside the dataset")
        return path

    def summary(scene: PublishedScene) -> dict:
        width, height = size_of(scene)
        return {"name": scene.name, "width": width, "height": height,
                "files": scene.files(data.hide_labels)}

    @router.get("", summary="Every scene of the dataset, with its size and published files")
    def list_scenes() -> dict:
        return {"scenes": [summary(s) for s in data.scenes.values()]}

    @router.get("/{name}", summary="A scene's metadata (label counts only when labels are open)")
    def scene_metadata(name: str) -> dict:
        scene = lookup(name)
        out = {"name": scene.name, "object": scene.scene.obj_id, **summary(scene)}
        if not data.hide_labels:
            grasps = read_labels(scene)
            out["grasps"] = len(grasps)
            out["positions"] = len(group_grasps(grasps))
        return out

    @router.get("/{name}/rgb", response_class=FileResponse, summary="The RGB image (PNG, as on disk)")
    def scene_rgb(name: str) -> FileResponse:
        scene = lookup(name)
        return FileResponse(published_file(scene, "rgb", "RGB image"), media_type="image/png", headers=CACHE)

    @router.get("/{name}/depth", response_class=FileResponse,
                summary="Perfect or stereo depth (float32 TIFF in metres, as on disk; stereo invalid = -1)")
    def scene_depth(name: str, kind: str = Query("perfect", description="perfect or stereo")) -> FileResponse:
        scene = lookup(name)
        if kind not in DEPTH_KINDS:
            raise _bad_query(f"depth kind {kind[:20]!r} is not one of: perfect, stereo")
        path = published_file(scene, DEPTH_KINDS[kind], f"{kind} depth")
        return FileResponse(path, media_type="image/tiff", headers=CACHE)

    @router.get("/{name}/mask", response_class=FileResponse, summary="The object mask (PNG, 0 or 255)")
    def scene_mask(name: str) -> FileResponse:
        scene = lookup(name)
        return FileResponse(published_file(scene, "mask", "mask"), media_type="image/png", headers=CACHE)

    @router.get("/{name}/image", response_class=Response,
                summary="The RGB image with the given grasps drawn (green ok, red fail, else yellow)")
    async def scene_image(
        request: Request,
        name: str,
        grasps: str | None = Query(None, description="x,y,theta,opening,jaw;... in the scene's pixels"),
        colours: str | None = Query(None, description="one word per grasp: ok, fail, anything else"),
    ) -> Response:
        scene = lookup(name)
        width, height = size_of(scene)
        asked = parse_draw_query(grasps, colours, width, height, limits.max_grasps_per_request)
        key = (scene.name, tuple(g.as_tuple() for g in asked.grasps), tuple(asked.colours))
        etag = drawn.etag(key)
        headers = {**PICTURE_CACHE, "ETag": etag}
        if etag in request.headers.get("if-none-match", ""):
            return Response(status_code=304, headers=headers)
        picture = drawn.cached(key)
        if picture is None:
            caller = request.scope.get(CALLER)
            if buckets is not None and caller is not None:
                buckets.charge(caller.key, render_cost(limits, width, height))
            picture = await asyncio.wrap_future(drawn.draw(key, lambda: draw_picture(scene, asked)))
        return Response(picture.png, media_type="image/png", headers=headers)

    def read_labels(scene: PublishedScene) -> list[Grasp]:
        try:
            return scene.scene.grasps
        except DataError as e:
            raise HTTPException(500, f"scene {scene.name}'s grasp file cannot be read") from e

    @router.get("/{name}/grasps", summary="The grasp labels (grasps.txt rows); 404 with hidden labels")
    def scene_grasps(name: str) -> dict:
        scene = lookup(name)
        if data.hide_labels:
            raise HTTPException(404, "grasp labels are hidden on this server (benchmark mode)")
        return {"scene": scene.name, "grasps": [list(g.as_tuple()) for g in read_labels(scene)]}

    return router
