"""Active-stereo depth as a real sensor makes it: SGM on the IR pair, then registration to the RGB view.

1. **Match.** OpenCV ``StereoSGBM`` (Hirschmüller's semi-global matching, as in the Jacquard paper)
   on the rectified IR pair, over the disparity range of the scene's depths. Both images are padded
   on the left by the largest disparity searched, so SGBM's invalid band (the columns left of the
   largest disparity) falls in the padding; pixels no right-camera pixel can match are then caught
   by the left-right and uniqueness checks like any other occlusion.
2. **Depth** in the left IR frame: ``z = f · b / d``, with SGBM's 1/16-pixel sub-pixel disparity
   (real Jacquard's stereo depth is quantised in exactly such steps of ``1/z``).
3. **Register** into the RGB camera's pixel grid: each valid left-IR pixel is back-projected and
   forward-projected into the RGB camera as ``k × k`` sub-pixel samples (the IR view is wider, so
   its pixels are larger than the RGB camera's), nearest surface winning (z-buffer). Holes of up to
   ``fill_holes_px`` pixels are filled only where the pixels on both sides agree in depth, so
   occlusions and shadows stay invalid. Invalid pixels are exactly -1.0, as in Jacquard.

The IR cameras see a wider field than the RGB camera (``StereoConfig.ir_focal_scale`` < 1), so the
registered image has no invalid band at any edge.

Settings: :class:`~jacquard.render.rig.SGMConfig`, held by ``StereoConfig.sgm`` so that one
:class:`~jacquard.render.rig.StereoConfig` describes the sensor.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

from jacquard.camera import Camera
from jacquard.config.render import SGMConfig, StereoConfig
from jacquard.formats.jacquard import STEREO_INVALID
from jacquard.objects.types import PreparedObject, as_objects
from jacquard.raycast import MeshRaycaster, pose_matrix, world_mesh
from jacquard.render.ir_raycast import render_ir_pair
from jacquard.render.rig import ir_cameras
from jacquard.seeds import recorded_seed

if TYPE_CHECKING:
    from jacquard.scene import SceneRecord

__all__ = [
    "IRPairRenderer",
    "SGMConfig",
    "disparity_range",
    "match",
    "register_depth",
    "render_stereo_depth",
    "scene_depth_range",
    "stereo_depth",
    "textureless",
]

# Renders the IR pair (left, right; float in [0, 1]) of a scene; e.g. a wrapper of the Blender renderer.
IRPairRenderer = Callable[["SceneRecord", "PreparedObject", StereoConfig], tuple[np.ndarray, np.ndarray]]

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
}


def focal_baseline(config: StereoConfig, rgb_camera: Camera) -> float:
    """``f · b`` of the IR pair in pixel·metres: disparity = f·b / depth."""
    left, _ = ir_cameras(rgb_camera, config)
    return left.intrinsics.fx * config.baseline_m


def disparity_range(fb: float, depth_range: tuple[float, float], margin_px: int = 2) -> tuple[int, int]:
    """SGBM's ``(minDisparity, numDisparities)`` covering depths ``depth_range`` (near, far) in metres."""
    near, far = depth_range
    if not 0 < near <= far:
        raise ValueError(f"depth range must satisfy 0 < near <= far, got {depth_range}")
    lo = math.floor(fb / far) - margin_px
    hi = math.ceil(fb / near) + margin_px
    return lo, 16 * max(1, math.ceil((hi - lo) / 16))


def _matcher(sgm: SGMConfig, min_disparity: int, num_disparities: int, width: int) -> cv2.StereoSGBM:
    bs = sgm.block_size
    speckle = round(sgm.speckle_window_px * (width / 1024) ** 2)
    return cv2.StereoSGBM_create(
        minDisparity=min_disparity,
        numDisparities=num_disparities,
        blockSize=bs,
        P1=round(sgm.p1 * bs * bs),
        P2=round(max(sgm.p2, sgm.p1 + 1) * bs * bs),
        disp12MaxDiff=sgm.disp12_max_diff,
        preFilterCap=sgm.pre_filter_cap,
        uniquenessRatio=sgm.uniqueness_ratio,
        speckleWindowSize=speckle,
        speckleRange=sgm.speckle_range_px,
        mode=_MODES[sgm.mode],
    )


def _to_u8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype == np.uint8:
        return image
    return np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)


def match(left: np.ndarray, right: np.ndarray, sgm: SGMConfig, min_disparity: int,
          num_disparities: int) -> np.ndarray:
    """Sub-pixel disparity (H, W) float32 of the left image, NaN where SGBM finds none.

    ``left``/``right``: rectified IR images, float in [0, 1] or uint8.
    """
    a, b = _to_u8(left), _to_u8(right)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"need two grey images of one size, got {a.shape} and {b.shape}")
    pad = max(min_disparity + num_disparities, 0)
    a, b = _pad_left(a, pad), _pad_left(b, pad)
    matcher = _matcher(sgm, min_disparity, num_disparities, left.shape[1])
    disparity = _disparity(matcher.compute(a, b)[:, pad:], min_disparity)
    if sgm.lr_check_px >= 0:
        # The right image's own disparity (matched right-to-left on mirrored images): a left pixel
        # keeps its disparity only where the right pixel it matched agrees (occlusions do not).
        a2, b2 = _pad_left(cv2.flip(_to_u8(right), 1), pad), _pad_left(cv2.flip(_to_u8(left), 1), pad)
        right_disparity = cv2.flip(_disparity(matcher.compute(a2, b2)[:, pad:], min_disparity), 1)
        disparity = _lr_consistent(disparity, right_disparity, sgm.lr_check_px)
    disparity[textureless(left, sgm)] = np.nan
    return disparity


def textureless(image: np.ndarray, sgm: SGMConfig) -> np.ndarray:
    """Pixels (H, W bool) whose matching block holds no dots: the sensor's texture filter.

    A block is textureless where its intensity s.d. is below ``sgm.texture_threshold``, a small
    multiple of the sensor noise: a projector shadow (ambient light and noise only) is, dots lit at
    grazing incidence, dim but above the noise, are not. ``image``: float in [0, 1] or uint8.
    """
    if sgm.texture_threshold <= 0:
        return np.zeros(np.shape(image), bool)
    return _local_sd(_to_u8(image), sgm.block_size) < sgm.texture_threshold * 255.0


def _local_sd(image: np.ndarray, size: int) -> np.ndarray:
    """Standard deviation of ``image`` over each ``size × size`` block."""
    x = image.astype(np.float32)
    mean = cv2.boxFilter(x, -1, (size, size), borderType=cv2.BORDER_REFLECT)
    sq = cv2.boxFilter(x * x, -1, (size, size), borderType=cv2.BORDER_REFLECT)
    return np.sqrt(np.maximum(sq - mean * mean, 0.0))


def _pad_left(image: np.ndarray, pad: int) -> np.ndarray:
    return cv2.copyMakeBorder(image, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)


def _disparity(raw: np.ndarray, min_disparity: int) -> np.ndarray:
    """SGBM's fixed-point output → float disparity, NaN where invalid."""
    disparity = raw.astype(np.float32) / 16.0
    disparity[(raw < min_disparity * 16) | (raw <= 0)] = np.nan
    return disparity


def _lr_consistent(left: np.ndarray, right: np.ndarray, max_diff: float) -> np.ndarray:
    """``left`` where ``|left(x) - right(x - left(x))| <= max_diff``, NaN elsewhere."""
    h, w = left.shape
    x = np.arange(w, dtype=np.float32)[None, :] - left
    ok = np.isfinite(x) & (x > -0.5) & (x < w - 0.5)
    xr = np.where(ok, np.rint(x), 0).astype(np.intp)
    other = right[np.arange(h)[:, None], xr]
    with np.errstate(invalid="ignore"):
        ok &= np.abs(left - other) <= max_diff
    return np.where(ok, left, np.float32(np.nan))


def register_depth(depth: np.ndarray, source: Camera, target: Camera, sgm: SGMConfig | None = None
                   ) -> np.ndarray:
    """Planar depth seen by ``source`` (NaN/≤0 invalid) → planar depth in ``target``'s pixel grid.

    Forward warping with a z-buffer, ``k × k`` samples per source pixel (each at the pixel's depth)
    so that samples land closer together than the target's pixels, then :func:`fill_holes`.
    Returns float32 with NaN where invalid.
    """
    sgm = sgm or SGMConfig()
    ok = np.isfinite(depth) & (depth > 0)
    v, u = np.nonzero(ok)
    z = depth[ok].astype(np.float32)
    ks, kt = source.intrinsics, target.intrinsics
    magnification = max(kt.fx / ks.fx, kt.fy / ks.fy)
    k = max(2, math.ceil(1.5 * magnification))
    r = (target.rotation.T @ source.rotation).astype(np.float32)  # source frame → target frame
    t = (target.rotation.T @ (source.position - target.position)).astype(np.float32)
    x0 = (u.astype(np.float32) - np.float32(ks.cx)) / np.float32(ks.fx) * z
    y0 = (v.astype(np.float32) - np.float32(ks.cy)) / np.float32(ks.fy) * z
    # Target coordinates are linear in the sample's offset within the source pixel: start + offset · step.
    start = [r[i, 0] * x0 + r[i, 1] * y0 + r[i, 2] * z + t[i] for i in range(3)]
    step_u = [r[i, 0] * z / np.float32(ks.fx) for i in range(3)]
    step_v = [r[i, 1] * z / np.float32(ks.fy) for i in range(3)]
    zbuf = np.full(target.height * target.width, np.inf, np.float32)
    offsets = [np.float32((i + 0.5) / k - 0.5) for i in range(k)]
    for dv in offsets:
        row = [start[i] + dv * step_v[i] for i in range(3)]
        for du in offsets:
            px, py, pz = (row[i] + du * step_u[i] for i in range(3))
            with np.errstate(divide="ignore", invalid="ignore"):
                ut = np.rint(np.float32(kt.fx) * px / pz + np.float32(kt.cx))
                vt = np.rint(np.float32(kt.fy) * py / pz + np.float32(kt.cy))
            inside = (pz > 0) & (ut >= 0) & (ut < target.width) & (vt >= 0) & (vt < target.height)
            index = vt[inside].astype(np.int64) * target.width + ut[inside].astype(np.int64)
            np.minimum.at(zbuf, index, pz[inside])
    out = zbuf.reshape(target.height, target.width).astype(np.float32)
    out[~np.isfinite(out)] = np.nan
    return fill_holes(out, sgm.fill_holes_px, sgm.fill_tolerance)


def fill_holes(depth: np.ndarray, max_px: int, tolerance: float) -> np.ndarray:
    """Fill runs of up to ``max_px`` invalid (NaN) pixels, along rows or columns, by interpolating
    between the valid pixels on either side, only where those agree within ``tolerance · depth``.

    Warping leaves such cracks on smooth surfaces; at an occlusion the two sides differ in depth,
    so the gap stays invalid. Narrower gaps are filled first.
    """
    out = depth.copy()
    for width in range(1, max_px + 1):
        hole = np.isnan(out)
        if not hole.any():
            break
        fill = np.full(out.shape, np.nan, np.float32)
        for axis in (1, 0):
            for before in range(1, width + 1):
                after = width + 1 - before
                za = _shifted(depth, before, axis)  # the pixel `before` steps back
                zb = _shifted(depth, -after, axis)  # the pixel `after` steps ahead
                with np.errstate(invalid="ignore"):
                    agree = np.abs(za - zb) <= tolerance * np.fmin(za, zb)
                value = (after * za + before * zb) / (before + after)
                take = hole & agree & np.isnan(fill)
                fill[take] = value[take]
        out = np.where(hole, fill, out)
        depth = out
    return out


def _shifted(a: np.ndarray, shift: int, axis: int) -> np.ndarray:
    """``out[i] = a[i - shift]`` along ``axis``, NaN where that falls outside."""
    out = np.full(a.shape, np.nan, np.float32)
    n = a.shape[axis]
    src = [slice(None)] * a.ndim
    dst = [slice(None)] * a.ndim
    if shift >= 0:
        src[axis], dst[axis] = slice(0, n - shift), slice(shift, n)
    else:
        src[axis], dst[axis] = slice(-shift, n), slice(0, n + shift)
    out[tuple(dst)] = a[tuple(src)]
    return out


def stereo_depth(left: np.ndarray, right: np.ndarray, rgb_camera: Camera,
                 config: StereoConfig | None = None, depth_range: tuple[float, float] | None = None,
                 timings: dict[str, float] | None = None) -> np.ndarray:
    """Stereo depth (H, W) float32 in ``rgb_camera``'s pixel grid, metres, invalid = -1.0.

    ``left``/``right``: the IR pair of the rig ``config`` around ``rgb_camera`` (float in [0, 1] or
    uint8). ``depth_range`` (near, far) bounds the disparities searched; default
    ``config.sgm.depth_range_m``, which is wide and slow: pass the scene's own range
    (:func:`scene_depth_range`) when it is known. ``timings`` receives seconds for ``sgm`` and
    ``register``.
    """
    config = config or StereoConfig()
    sgm = config.sgm
    left_camera, _ = ir_cameras(rgb_camera, config)
    if np.shape(left) != (left_camera.height, left_camera.width):
        raise ValueError(f"IR images are {np.shape(left)}, the rig's IR camera is "
                         f"{(left_camera.height, left_camera.width)}")
    t0 = time.perf_counter()
    fb = left_camera.intrinsics.fx * config.baseline_m
    lo, n = disparity_range(fb, depth_range or sgm.depth_range_m, sgm.disparity_margin_px)
    disparity = match(left, right, sgm, lo, n)
    t1 = time.perf_counter()
    registered = register_depth(fb / disparity, left_camera, rgb_camera, sgm)
    if timings is not None:
        timings["sgm"] = t1 - t0
        timings["register"] = time.perf_counter() - t1
    return np.where(np.isnan(registered), np.float32(STEREO_INVALID), registered).astype(np.float32)


def scene_depth_range(rgb_camera: Camera, config: StereoConfig, vertices_world: np.ndarray | None,
                      plane_height: float | None = 0.0) -> tuple[float, float]:
    """Nearest and farthest depth the left IR camera can see: the object's nearest vertex and the
    plane's farthest corner (``config.sgm.depth_range_m`` stands in for what is unbounded)."""
    near_default, far_default = config.sgm.depth_range_m
    left, _ = ir_cameras(rgb_camera, config)
    corners = np.array([[0, 0], [left.width - 1, 0], [0, left.height - 1],
                        [left.width - 1, left.height - 1]], float)
    plane = [far_default]
    if plane_height is not None:
        d = left.rays(corners) @ left.rotation.T
        with np.errstate(divide="ignore"):
            t = (plane_height - left.position[2]) / d[:, 2]
        plane = t if np.all(t > 0) else plane
    far = float(np.max(plane))
    near = float(np.min(plane))
    if vertices_world is not None and len(vertices_world):
        z = left.world_to_cam(vertices_world)[:, 2]
        near = min(near, float(z.min())) if np.all(z > 0) else near_default
    return max(near, 0.05), max(far, near)


def stereo_seed(record: SceneRecord) -> int:
    """The scene's stereo seed: ``record.seeds["stereo"]``, else one derived from its name and seed."""
    return recorded_seed(record.seeds, record.name, "stereo")


def render_stereo_depth(record: SceneRecord, obj: PreparedObject | Sequence[PreparedObject],
                        config: StereoConfig | None = None, renderer: str | IRPairRenderer = "raycast", *,
                        raycaster: MeshRaycaster | None = None, seed: int | None = None,
                        timings: dict[str, float] | None = None) -> np.ndarray:
    """The scene's stereo depth (RGB pixel grid, float32, invalid = -1.0).

    ``obj``: the scene's object, or its objects in the record's order (rays are then cast at all of
    them as one mesh in the world frame). ``renderer``: ``"raycast"``
    (:func:`~jacquard.render.ir_raycast.render_ir_pair`), or a callable ``(record, obj, config) ->
    (left, right)`` that renders the pair another way (Blender). Pass the object's ``raycaster`` (one
    object) to reuse its BVH. ``seed`` (default :func:`stereo_seed`) draws the noise. ``timings``
    receives seconds for ``ir``, ``sgm`` and ``register``.
    """
    config = config or StereoConfig()
    objects = as_objects(obj)
    if len(objects) == 1:
        first = record.poses[0]
        pose: tuple[np.ndarray, np.ndarray] | None = (first.position, first.quaternion)
        mesh = (objects[0].mesh_vertices, objects[0].mesh_faces)
    else:
        pose, raycaster = None, None
        mesh = world_mesh([(o.mesh_vertices, o.mesh_faces, (p.position, p.quaternion))
                           for o, p in zip(objects, record.poses, strict=True)])
    t0 = time.perf_counter()
    if renderer == "raycast":
        raycaster = raycaster or MeshRaycaster(*mesh)
        seed = stereo_seed(record) if seed is None else seed
        left, right = render_ir_pair(record.camera, config, raycaster, pose, seed=seed)
    elif callable(renderer):
        left, right = renderer(record, obj, config)
    else:
        raise ValueError(f"renderer must be 'raycast' or a callable, not {renderer!r}")
    if timings is not None:
        timings["ir"] = time.perf_counter() - t0
    transform = pose_matrix(pose)
    vertices = mesh[0] @ transform[:3, :3].T + transform[:3, 3]
    depth_range = scene_depth_range(record.camera, config, vertices)
    return stereo_depth(left, right, record.camera, config, depth_range, timings)
