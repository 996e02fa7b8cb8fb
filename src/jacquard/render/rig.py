"""The active-stereo sensor: two IR cameras and a random-dot projector, placed relative to the RGB camera.

This module is the contract between the renderers (Blender Cycles in ``render.blender``, ray casting in
``render.ir_raycast``) and stereo matching (``render.stereo``): all of them take the rig from here.

The IR cameras share the RGB camera's orientation (rectified, right = left + baseline along x; the
RGB imager 15 mm right of the left IR imager, as on common active-stereo sensors) and have a wider
field of view (``ir_focal_scale`` < 1), so that what the RGB camera sees is inside both IR views:
once the depth is registered into the RGB pixel grid, no image edge is invalid, as in real Jacquard.

Defaults were tuned so that the stereo depth reproduces real Jacquard's figures at 1024² (invalid
0.18% of the image and 2.4% of object pixels, mean absolute error 2.3 mm and 3.2 mm; see
``benchmarks/bench_stereo_fidelity.py``), from these facts measured on the real samples:

* real stereo depth takes values on a grid of ``1/z`` with step 4.09e-4 m⁻¹, which is SGBM's
  1/16-pixel disparity step for ``f · b = 152.8 px·m`` at 1024 px. With the IR focal length at 0.8 ×
  the RGB one (1520 px), that is a baseline of 100.5 mm (a common sensor's 55 mm would double every
  depth error: SGBM's sub-pixel error, ~0.15 px here, is what sets the error in millimetres);
* invalid pixels outline the objects on both sides and below horizontal edges: the projector sits
  off the baseline, up and to the left of the left IR camera, and casts shadows there, which hold no
  dots and which the texture filter (``SGMConfig.texture_threshold``) invalidates;
* the plane's errors are horizontal stripes of SGBM's sub-pixel bias (pixel locking), which a dense
  pattern (300k dots, about 4 per 5 × 5 block) and a 5-pixel block reproduce.

The texture threshold sits just above the sensor noise, so that it invalidates shadows, not dim
dots on surfaces lit at grazing incidence (real Jacquard's invalid object pixels are at the
silhouette: 85% within 3 px of the mask's edge); it was set on real-mesh scenes (figures in
:class:`~jacquard.config.render.SGMConfig`). At 512 px the same settings give about twice the depth
error (half the disparity resolution) and far fewer invalid pixels: the defaults are for 1024².
Geometric limit: at the RGB view's left edge the right IR camera sees only surfaces farther than
~1.30 m, so an object more than ~20 cm tall touching that edge is invalid there (the table never is).
"""

from __future__ import annotations

import numpy as np

from jacquard.camera import Camera, Intrinsics
from jacquard.config.render import StereoConfig


def _offset_camera(rgb: Camera, offset_cam: np.ndarray, intrinsics: Intrinsics) -> Camera:
    return Camera(intrinsics, rgb.rotation, rgb.position + rgb.rotation @ np.asarray(offset_cam, float))


def ir_intrinsics(rgb: Camera, config: StereoConfig) -> Intrinsics:
    w = round(rgb.width * config.ir_resolution_scale)
    h = round(rgb.height * config.ir_resolution_scale)
    f = rgb.intrinsics.fx * config.ir_focal_scale * w / rgb.width
    return Intrinsics.centred(w, h, f)


def ir_cameras(rgb: Camera, config: StereoConfig) -> tuple[Camera, Camera]:
    """Left and right IR cameras: rectified (same orientation), right = left + baseline along x."""
    k = ir_intrinsics(rgb, config)
    left_off = np.asarray(config.left_offset_m, float)
    right_off = left_off + np.array([config.baseline_m, 0.0, 0.0])
    return _offset_camera(rgb, left_off, k), _offset_camera(rgb, right_off, k)


def projector_pose(rgb: Camera, config: StereoConfig) -> tuple[np.ndarray, np.ndarray]:
    """Projector position (world) and rotation (columns: x right, y down, z forward, as cameras)."""
    return rgb.position + rgb.rotation @ np.asarray(config.projector_offset_m, float), rgb.rotation.copy()


def dot_pattern(config: StereoConfig, seed: int) -> np.ndarray:
    """The projected pattern: random dots on black, float32 (H, W) in [0, 1], deterministic in ``seed``."""
    import cv2

    rng = np.random.default_rng(config.pattern_seed(seed))
    n = config.pattern_resolution
    scale = 4  # draw at 4× and downsample: anti-aliased, sub-pixel dot positions
    big = np.zeros((n * scale, n * scale), np.uint8)
    centres = rng.uniform(0, n * scale, (config.dots, 2))
    r = max(1, round(config.dot_radius_px * scale))
    x, y = centres.astype(int).T
    big[y, x] = 255
    big = cv2.dilate(big, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))  # discs
    small = cv2.resize(big, (n, n), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32) / 255.0


def projector_intrinsics(config: StereoConfig) -> Intrinsics:
    """The projector as a pinhole over its pattern image: ``projector_fov_deg`` spans the pattern's width."""
    n = config.pattern_resolution
    return Intrinsics.centred(n, n, (n / 2.0) / np.tan(np.radians(config.projector_fov_deg) / 2.0))
