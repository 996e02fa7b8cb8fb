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

The texture threshold trades invalid table pixels (shadow bands) against invalid object pixels; it
was set on the benchmark's built-in scenes. At 512 px the same settings give about twice the depth
error (half the disparity resolution) and far fewer invalid pixels: the defaults are for 1024².
Geometric limit: at the RGB view's left edge the right IR camera sees only surfaces farther than
~1.30 m, so an object more than ~20 cm tall touching that edge is invalid there (the table never is).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jacquard.camera import Camera, Intrinsics

Vec3 = tuple[float, float, float]


class SGMConfig(BaseModel):
    """Semi-global matching (OpenCV ``StereoSGBM``) and registration settings: the sensor's matcher.

    It lives in the rig, beside the optics it was tuned with, so one :class:`StereoConfig` describes
    the whole sensor (and is saved whole into the dataset card). Defaults were tuned at 1024² so that
    the stereo depth matches real Jacquard's invalid fractions and errors (see
    ``benchmarks/bench_stereo_fidelity.py``); sizes in pixels are given for 1024 px and scaled with
    the image width where noted.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["sgbm", "hh", "hh4", "3way"] = Field(
        "3way", description="OpenCV mode: 5 paths (sgbm), 8 paths (hh, hh4), or the fast 3-way"
    )
    block_size: int = Field(5, ge=1, le=11, description="matching block side, px (odd)")
    p1: float = Field(8.0, ge=0, description="small-jump penalty, × block_size² (OpenCV's P1 / size²)")
    p2: float = Field(32.0, ge=0, description="large-jump penalty, × block_size² (must exceed p1)")
    uniqueness_ratio: int = Field(10, ge=0, le=100, description="best cost must beat the 2nd by this %")
    disp12_max_diff: int = Field(1, description="OpenCV's internal left-right check, px (-1: off)")
    lr_check_px: float = Field(
        1.0, description="full left-right check (a second, right-to-left SGM pass): disparities of the "
        "two views must agree within this, px (-1: off)"
    )
    pre_filter_cap: int = Field(31, ge=1, le=63, description="clip of the x-derivative prefilter")
    texture_threshold: float = Field(
        0.032, ge=0, description="pixels whose block in the left image varies less than this (s.d., [0, 1] "
        "intensities) are invalid, as a sensor's texture filter: projector shadows hold no dots"
    )
    speckle_window_px: int = Field(
        200, ge=0, description="blobs smaller than this are invalidated (at 1024 px; scaled by area)"
    )
    speckle_range_px: int = Field(1, ge=0, description="disparity spread within one blob, px")
    depth_range_m: tuple[float, float] = Field(
        (0.4, 2.0), description="depths searched when the scene's own range is not known"
    )
    disparity_margin_px: int = Field(2, ge=0, description="margin around the scene's disparity range")
    fill_holes_px: int = Field(2, ge=0, le=4, description="registration holes up to this width are filled")
    fill_tolerance: float = Field(
        0.01, ge=0, description="fill only where the hole's neighbours agree within this fraction of depth"
    )


class StereoConfig(BaseModel):
    """The sensor: optics, projector, IR image formation and the matcher (``sgm``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    baseline_m: float = Field(0.1005, gt=0, description="distance between the IR cameras' optical centres")
    left_offset_m: Vec3 = Field(
        (-0.015, 0.0, 0.0), description="left IR camera relative to the RGB camera, in the RGB camera frame"
    )
    projector_offset_m: Vec3 = Field(
        (-0.04, -0.03, 0.0), description="projector relative to the RGB camera, in the RGB camera frame"
    )
    ir_focal_scale: float = Field(0.8, gt=0, description="IR focal length / RGB focal length (wider view)")
    ir_resolution_scale: float = Field(1.0, gt=0, description="IR image size / RGB image size")
    projector_fov_deg: float = Field(45.0, gt=0, lt=170, description="full field of view of the projector")
    pattern_resolution: int = Field(2048, ge=64, description="projector pattern image size, px")
    dots: int = Field(300000, ge=1, description="dots in the pattern")
    dot_radius_px: float = Field(1.2, gt=0, description="dot radius in the pattern image, px")
    projector_power_w: float = Field(30.0, gt=0, description="spot light power (Blender W)")
    ambient: float = Field(0.05, ge=0, description="uniform IR ambient light, relative to the dots")
    noise_sigma: float = Field(0.01, ge=0, description="IR sensor noise s.d. on [0, 1] intensities")
    samples: int = Field(4, ge=1, description="Cycles samples per IR pixel (not denoised)")
    ray_supersampling: int = Field(
        1, ge=1, le=4, description="ray-cast path: n×n rays per IR pixel (1: one ray, the pattern "
        "prefiltered over the pixel's footprint instead)"
    )
    fixed_pattern_seed: int | None = Field(
        0, description="seed of the projector's pattern, the same in every scene as in a real sensor "
        "(None: the pattern is drawn from each scene's seed)"
    )
    # Cycles gives every surface materials.IR_ALBEDO (0.8); the ray caster's defaults match it.
    plane_albedo: float = Field(0.8, ge=0, le=1, description="IR reflectance of the table (ray-cast path)")
    object_albedo: float = Field(0.8, ge=0, le=1, description="IR reflectance of the object (ray-cast path)")
    sgm: SGMConfig = Field(default_factory=SGMConfig, description="matching and registration")

    def pattern_seed(self, seed: int) -> int:
        return seed if self.fixed_pattern_seed is None else self.fixed_pattern_seed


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
