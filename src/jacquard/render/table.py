"""The table's texture: a tileable light-plaster albedo, baked once into a cached image."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np
from PIL import Image

TABLE_TILE_M = 1.0  # the table texture repeats every metre (the camera sees about 0.8 m)
TABLE_TEXELS = 2048  # 0.5 mm per texel: finer than a 1024-px pixel's 0.8 mm footprint
TABLE_ALBEDO = 0.57  # mean linear albedo: renders about as bright as real Jacquard's table (~183/255)
_TABLE_VERSION = 1  # bump when the recipe below changes (names the cache file)


def table_texture(cache_dir: Path | None = None, seed: int = 0) -> np.ndarray:
    """The table's albedo as an 8-bit sRGB grey image (TABLE_TEXELS², tileable), made once and cached.

    Light plaster: broad mottling (wavelengths 1–25 cm, ±4%), a fine grain (1–4 mm, ±1.5%) and
    sparse darker specks of a few millimetres. Band-limited white noise filtered in the Fourier
    domain is periodic, so the tile repeats without seams. Baked into an image because a procedural
    noise shader on the table, which fills most pixels, costs about as much as the rest of the render.
    """
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"table-v{_TABLE_VERSION}-{TABLE_TEXELS}-{seed}.png"
        if path.is_file():
            with contextlib.suppress(OSError, ValueError), Image.open(path) as im:
                return np.asarray(im.convert("L"))
    n = TABLE_TEXELS
    rng = np.random.default_rng(seed)
    fy = np.fft.fftfreq(n, d=TABLE_TILE_M / n)
    fx = np.fft.rfftfreq(n, d=TABLE_TILE_M / n)
    k = np.hypot(fy[:, None], fx[None, :]).astype(np.float32)  # cycles per metre

    def band(shortest: float, longest: float, slope: float) -> np.ndarray:
        """Periodic noise of wavelengths in [shortest, longest] m, power ∝ k^-slope, unit s.d."""
        spectrum = np.fft.rfft2(rng.standard_normal((n, n), dtype=np.float32))
        keep = (k >= 1 / longest) & (k <= 1 / shortest)
        amplitude = np.where(keep, np.power(np.maximum(k, 1e-6), -slope / 2), 0.0)
        x = np.fft.irfft2(spectrum * amplitude, s=(n, n))
        return ((x - x.mean()) / x.std()).astype(np.float32)

    mottle = band(0.01, 0.25, 2.0)
    grain = band(0.0008, 0.004, 0.0)
    specks = np.clip((band(0.003, 0.012, 0.0) - 2.5) / 0.5, 0.0, 1.0)
    albedo = TABLE_ALBEDO * (1 + 0.04 * mottle + 0.015 * grain) * (1 - 0.3 * specks)
    image = linear_to_srgb8(albedo)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.png")
        Image.fromarray(image).save(tmp)
        os.replace(tmp, path)
    return image


def linear_to_srgb8(values: np.ndarray) -> np.ndarray:
    """Linear [0, 1] → 8-bit sRGB, as Blender's *Standard* view transform (clipped, rounded, no dither)."""
    c = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)
