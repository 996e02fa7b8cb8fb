"""Settings of rendering: the active-stereo sensor (rig, SGM) and Cycles."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Vec3 = tuple[float, float, float]


class SGMConfig(BaseModel):
    """Semi-global matching (OpenCV ``StereoSGBM``) and registration settings: the sensor's matcher.

    It lives in the rig, beside the optics it was tuned with, so one :class:`StereoConfig` describes
    the whole sensor (and is saved whole into the dataset card). Defaults were tuned at 1024² so that
    the stereo depth matches real Jacquard's invalid fractions and errors (see
    ``benchmarks/bench_stereo_fidelity.py``); sizes in pixels are given for 1024 px and scaled with
    the image width where noted.

    The texture filter (``texture_threshold``) sits just above the IR sensor's noise (1.6 ×
    ``StereoConfig.noise_sigma``; a 5 × 5 block's s.d. of pure noise scatters by ~14%, so no shadow
    block passes): what it removes is projector shadows, never dim dots, which SGM matches well
    (grazing-lit sphere rims and box sides). Measured with ``benchmarks/bench_stereo_fidelity.py``'s
    figures, 1024², medians over scenes (invalid % of the image / of object pixels / of the object's
    interior, 3 px in from its edge; MAE mm image / object):

    ====================  ================================  ================================
    texture_threshold     27 real meshes, 44 scenes         built-in, 16 scenes
    ====================  ================================  ================================
    0.032 (old)           0.18 / 6.33 / 4.48; 2.21 / 2.88   0.095 / 1.95 / 0.60; 2.20 / 2.75
    0.0144 (-10%)         0.061 / 2.25 / 0.74; 2.21 / 3.04  0.011 / 0.54 / 0.02; 2.20 / 2.88
    **0.016**             0.064 / 2.34 / 0.85; 2.21 / 2.96  0.013 / 0.56 / 0.04; 2.20 / 2.85
    0.0176 (+10%)         0.067 / 2.44 / 0.93; 2.21 / 2.96  0.016 / 0.70 / 0.05; 2.20 / 2.84
    off                   0.058 / 1.92 / 0.60; 2.21 / 3.15  0.008 / 0.53 / 0.02; 2.20 / 2.96
    ====================  ================================  ================================

    Real Jacquard (48 samples): 0.18 / 2.41 / 0.33; 2.3 / 3.2. Half its invalid image pixels
    (0.08% of the image, in every sample) are a band at the left image edge, which this rig does not
    have by design (its IR views cover the RGB view); without that band real is 0.088% of the image,
    which 0.016 meets within ×1.5. A relative filter (s.d. < 0.30 × block mean) reached 0.14% of the
    image only by invalidating the dimmest table regions, failed at 256 px, where the dots blur below
    a pixel, and is sharp (0.30 → 0.35: 0.14% → 0.96% of the image). At 256 px the default table is
    fully valid (0.032: 77%); dots at 40% brightness pass at 512 px and 1024 px but not at 256 px,
    where their blurred contrast is within the noise.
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
        0.016, ge=0, description="pixels whose block in the left image varies less than this (s.d., [0, 1] "
        "intensities) are invalid, as a sensor's texture filter: projector shadows hold no dots (1.6 × the "
        "sensor noise s.d.; see the class docstring)"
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


IR_MODES = ("raycast", "blender")  # how the stereo pair's IR images are rendered


class RenderConfig(BaseModel):
    """How images are rendered (saved with the dataset: these settings change the pixels).

    The defaults are the cheapest that still look clean at 1024² beside a 32 spp + OIDN
    HIGH/ACCURATE reference with 8 bounces on textured real meshes (the sweep and its figures:
    ``benchmarks/bench_render.py --sweep``, docs/speed.md). Raise ``samples`` and
    ``denoise_quality`` for hero images, not for training data.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    samples: int = Field(1, ge=1, description="Cycles samples per RGB pixel (denoised)")
    denoise: bool = Field(True, description="OpenImageDenoise on RGB (never on IR)")
    denoise_prefilter: Literal["NONE", "FAST", "ACCURATE"] = "FAST"
    denoise_quality: Literal["FAST", "BALANCED", "HIGH"] = Field(
        "FAST", description="OIDN model: FAST costs ~1.5 CPU s at 1024², HIGH ~3 s more")
    max_bounces: int = Field(4, ge=0, description="light path bounces (all kinds)")
    filter_width_px: float = Field(1.5, ge=0.01, description="Blackman-Harris pixel filter")
    device: Literal["auto", "cpu"] = Field("auto", description="auto: a GPU when Cycles finds one")
    threads: int = Field(0, ge=0, description="CPU render threads (0: all cores)")


class RenderSettings(BaseModel):
    """Rendering stage: Blender RGB and the active-stereo depth."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = Field(True, description="False: geometry only (no RGB, no stereo depth)")
    blender: RenderConfig = Field(default_factory=RenderConfig)
    stereo: StereoConfig = Field(default_factory=StereoConfig)
    ir: Literal[IR_MODES] = Field("raycast", description="how the IR pair is rendered: ray cast (fast) or "
                                  "by Blender")
    min_mask_iou: float = Field(0.9, ge=0, le=1, description="render vs geometry mask agreement")
