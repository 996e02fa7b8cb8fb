"""The active-stereo sensor: two IR cameras and a random-dot projector, placed relative to the RGB camera.

This module is the contract between the renderers (Blender Cycles in ``render.blender``, ray casting in
``render.ir_raycast``) and stereo matching (``render.stereo``): all of them take the rig from here.

Defaults are like a common active-stereo depth sensor (55 mm baseline, the RGB imager 15 mm right of the
left IR imager, projector between the IR imagers). The IR cameras share the RGB camera's orientation
and have a wider field of view (``ir_focal_scale`` < 1), so that the band at the left edge of the left
IR image where stereo has no match falls outside what the RGB camera sees: once the depth is
registered into the RGB pixel grid, no image edge is invalid, as in real Jacquard.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jacquard.camera import Camera, Intrinsics

Vec3 = tuple[float, float, float]


class StereoConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    baseline_m: float = Field(0.055, gt=0, description="distance between the IR cameras' optical centres")
    left_offset_m: Vec3 = Field(
        (-0.015, 0.0, 0.0), description="left IR camera relative to the RGB camera, in the RGB camera frame"
    )
    projector_offset_m: Vec3 = Field(
        (0.0125, 0.0, 0.0), description="projector relative to the RGB camera, in the RGB camera frame"
    )
    ir_focal_scale: float = Field(0.8, gt=0, description="IR focal length / RGB focal length (wider view)")
    ir_resolution_scale: float = Field(1.0, gt=0, description="IR image size / RGB image size")
    projector_fov_deg: float = Field(45.0, gt=0, lt=170, description="full field of view of the projector")
    pattern_resolution: int = Field(2048, ge=64, description="projector pattern image size, px")
    dots: int = Field(60000, ge=1, description="dots in the pattern")
    dot_radius_px: float = Field(1.2, gt=0, description="dot radius in the pattern image, px")
    projector_power_w: float = Field(30.0, gt=0, description="spot light power (Blender W)")
    ambient: float = Field(0.05, ge=0, description="uniform IR ambient light, relative to the dots")
    noise_sigma: float = Field(0.01, ge=0, description="IR sensor noise s.d. on [0, 1] intensities")
    samples: int = Field(4, ge=1, description="Cycles samples per IR pixel (not denoised)")

    def pattern_seed(self, seed: int) -> int:
        return seed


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
    for x, y in centres.astype(int):
        cv2.circle(big, (int(x), int(y)), r, 255, -1, lineType=cv2.LINE_8)
    small = cv2.resize(big, (n, n), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32) / 255.0
