"""A fully convolutional grasp detector of the GG-CNN / GR-ConvNet family, the default model.

The network maps an image to four maps of its size: grasp quality, cos 2θ, sin 2θ and opening
(the angle encoding of :mod:`jacquard.learn.encoding`, per pixel). A grasp is read at a peak of the
quality map.

Network (GR-ConvNet-like, sized for a CPU). Encoder: three stride-2 convolutions (5×5 to 32
channels, 3×3 to 64, 3×3 to 128), each with batch norm and ReLU, down to 1/8 of the input; three
residual blocks of two 3×3 convolutions at 128 channels; decoder: three stride-2 transposed
convolutions (4×4; 64, 32, 16 channels) back to the input size, each added to the encoder feature
of the same resolution (additive skips, which GR-ConvNet has not: they give the decoder the fine
positions the 1/8 bottleneck lost); one 3×3 convolution gives the four maps. 1,154,916 parameters
for RGB-D (1,154,116 RGB, 1,152,516 depth). The input size must be a multiple of 8.

Training targets, drawn from the annotated rectangles (:func:`draw_targets`). Each rectangle marks
its central third along the closing direction (GG-CNN's choice: a gripper centred anywhere there
still closes on the object) over its full jaw size, each half-size at least 2 px (a narrower region
aliases on the pixel grid). Inside, the quality is not GG-CNN's flat 1 but a peak,
``(1 − (a / (L/6))²)·(1 − (b / (J/2))²)`` for a pixel at ``(a, b)`` from the centre along the closing
and jaw directions (L the opening, J the jaw): 1 at the centre, 0 on the region's edge, so the
maximum of a map says where the rectangle's centre is, not only that a plateau contains it. Where
regions overlap, a pixel belongs to the rectangle of highest quality there. The angle maps hold
(cos 2θ, sin 2θ) and the width map the opening divided by ``max_opening × input size`` (clipped to
[0, 1]; 0.5 by default, 112 px at 224, like GG-CNN's 150 px at 300) on the pixels a rectangle owns,
0 elsewhere. Loss: the quality map's mean squared error over all pixels (GG-CNN's) plus every
map's mean squared error over the pixels a rectangle owns. GG-CNN averages
those over all pixels too, where the 0 targets off the rectangles outweigh the few on them: after a
CPU-sized training (400 iterations of 8 images on 46 built-in scenes) its widths at the quality
peaks were still ~3 px for 20-px rectangles and no held-out prediction passed the rectangle metric.
Off the rectangles the angle and width are never read (prediction weights them by quality).

Prediction (:func:`maps_to_grasps`): the quality map smoothed by a Gaussian (σ = ``blur_sigma`` px,
2 by default, GG-CNN's); its local maxima, at least :func:`peak_separation` apart, are the grasps,
best first, each moved to the vertex of a quadric fitted to its 3×3 neighbourhood (sub-pixel). The
angle and opening at a peak are averages weighted by the positive quality under the same Gaussian,
so they are exact on target maps and smooth on network outputs; the angle is decoded from the
averaged (cos 2θ, sin 2θ), wrap-safe. The jaw is the ``jaw`` option, a fraction of the input size
set at training from the labels (:func:`jacquard.learn.data.label_jaw`: the median jaw of each
position's first row, the 2 cm pad every Jacquard position was found with), so SGT runs the pad the
labels were tried with; without it (runs trained before the option) half the opening, as GG-CNN
writes it, which asks for 5–7 cm pads on wide grasps (docs/learning.md measures the difference).
The opening is multiplied by the ``opening_scale`` option, set when training ends
(:func:`jacquard.learn.train.calibrate_opening`): the width map, a regression at the quality peak,
comes out at about 0.8 of the label it matches (on held-out images as on unseen meshes), and an
opening too narrow lands a finger on the part where the label's would not; runs trained before the
option write the map's own opening.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from jacquard.grasp import Grasp
from jacquard.learn.encoding import MIN_SIZE_PX, decode_angle, encode_angle
from jacquard.learn.grasp_model import GraspModel, eval_mode

if TYPE_CHECKING:
    from jacquard.learn.data import Batch

QUALITY, COS, SIN, WIDTH = range(4)
MAPS = ("quality", "cos2t", "sin2t", "width")
DOWNSAMPLING = 8
MIN_HALF_SIZE_PX = 2.0


def conv_bn_relu(c_in: int, c_out: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, kernel, stride, kernel // 2, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1, bias=False), nn.BatchNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.body(x))


def up(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class GRConvNet(GraspModel):
    """Per-pixel quality, cos 2θ, sin 2θ and opening maps (see the module docstring)."""

    name = "grconv"
    label_options = ("jaw",)
    calibrates_opening = True

    def __init__(self, input_kind: str = "rgbd", input_size: int = 224, blocks: int = 3,
                 max_opening: float = 0.5, blur_sigma: float = 2.0, jaw: float | None = None,
                 opening_scale: float | None = None) -> None:
        options = {"blocks": int(blocks), "max_opening": float(max_opening), "blur_sigma": float(blur_sigma)}
        if jaw is not None:
            if not 0 < jaw <= 1:
                raise ValueError(f"grconv's jaw is a fraction of the input size in (0, 1], got {jaw}")
            options["jaw"] = float(jaw)
        if opening_scale is not None:
            if not opening_scale > 0:
                raise ValueError(f"grconv's opening_scale must be positive, got {opening_scale}")
            options["opening_scale"] = float(opening_scale)
        super().__init__(input_kind, input_size, options)
        if input_size % DOWNSAMPLING or input_size <= 0:
            raise ValueError(f"grconv needs an input size that is a multiple of {DOWNSAMPLING}, "
                             f"got {input_size}")
        self.down1 = conv_bn_relu(self.in_channels, 32, 5, 2)
        self.down2 = conv_bn_relu(32, 64, 3, 2)
        self.down3 = conv_bn_relu(64, 128, 3, 2)
        self.residual = nn.Sequential(*(ResidualBlock(128) for _ in range(blocks)))
        self.up3 = up(128, 64)
        self.up2 = up(64, 32)
        self.up1 = up(32, 16)
        self.maps = nn.Conv2d(16, len(MAPS), 3, padding=1)

    @property
    def max_opening_px(self) -> float:
        return self.options["max_opening"] * self.input_size

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 4, S, S)``: quality, cos 2θ, sin 2θ, opening / :attr:`max_opening_px`."""
        d1 = self.down1(images)
        d2 = self.down2(d1)
        x = self.residual(self.down3(d2))
        x = self.up3(x) + d2
        x = self.up2(x) + d1
        return self.maps(self.up1(x))

    def targets(self, grasps: list[np.ndarray]) -> torch.Tensor:
        """``(B, 4, S, S)`` target maps of a batch's annotations, on the model's device."""
        maps = np.stack([draw_targets(g, self.input_size, self.max_opening_px) for g in grasps])
        return torch.from_numpy(maps).to(self.device)

    def loss(self, batch: Batch) -> torch.Tensor:
        self.check_images(batch.images)
        predicted = self(batch.images)
        target = self.targets(batch.grasps)
        squared = (predicted - target) ** 2
        owned = (target[:, QUALITY] > 0).unsqueeze(1).float()  # pixels some rectangle owns
        on_rectangles = (squared * owned).sum(dim=(0, 2, 3)) / owned.sum().clamp(min=1.0)
        return squared[:, QUALITY].mean() + on_rectangles.sum()

    @torch.no_grad()
    def predict_top_k(self, images: torch.Tensor, k: int = 1) -> list[list[Grasp]]:
        self.check_images(images)
        with eval_mode(self):
            maps = self(images)
        jaw = self.options.get("jaw")
        return maps_to_grasps(maps, k, self.max_opening_px * self.options.get("opening_scale", 1.0),
                              self.options["blur_sigma"], jaw * self.input_size if jaw is not None else None)


def draw_targets(grasps: np.ndarray, size: int, max_opening_px: float) -> np.ndarray:
    """``(4, size, size)`` float32 target maps of ``(N, 5)`` rectangles in input pixels (see the
    module docstring for what each map holds)."""
    maps = np.zeros((len(MAPS), size, size), dtype=np.float32)
    quality = np.zeros((size, size))
    for x, y, theta, opening, jaw in np.asarray(grasps, dtype=np.float64).reshape(-1, 5):
        # Half-sizes of the region, at least MIN_HALF_SIZE_PX: a narrower one aliases on the pixel grid
        # (how many pixel centres it covers jumps along its length) and shifts the quality's peak.
        half_a, half_b = max(opening / 6.0, MIN_HALF_SIZE_PX), max(jaw / 2.0, MIN_HALF_SIZE_PX)
        reach = math.hypot(half_a, half_b)
        c0, c1 = max(math.floor(x - reach), 0), min(math.ceil(x + reach), size - 1)
        r0, r1 = max(math.floor(y - reach), 0), min(math.ceil(y + reach), size - 1)
        if c0 > c1 or r0 > r1:
            continue
        cols, rows = np.meshgrid(np.arange(c0, c1 + 1) - x, np.arange(r0, r1 + 1) - y)
        t = math.radians(theta)
        a = cols * math.cos(t) + rows * math.sin(t)  # along the closing direction
        b = -cols * math.sin(t) + rows * math.cos(t)  # along the jaws
        inside = (np.abs(a) <= half_a) & (np.abs(b) <= half_b)
        q = np.where(inside, (1.0 - (a / half_a) ** 2) * (1.0 - (b / half_b) ** 2), 0.0)
        window = quality[r0:r1 + 1, c0:c1 + 1]
        owns = q > window
        window[owns] = q[owns]
        cos2t, sin2t = encode_angle(theta)
        for channel, value in ((COS, cos2t), (SIN, sin2t),
                               (WIDTH, min(max(opening / max_opening_px, 0.0), 1.0))):
            maps[channel, r0:r1 + 1, c0:c1 + 1][owns] = value
    maps[QUALITY] = quality
    return maps


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """``(B, C, H, W)`` smoothed by a separable Gaussian of ``sigma`` px (zeros beyond the border)."""
    if sigma <= 0:
        return x
    radius = max(1, math.ceil(3.0 * sigma))
    t = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-(t**2) / (2.0 * sigma**2))
    kernel = kernel / kernel.sum()
    b, c, h, w = x.shape
    y = x.reshape(b * c, 1, h, w)
    y = F.conv2d(y, kernel.view(1, 1, 1, -1), padding=(0, radius))
    y = F.conv2d(y, kernel.view(1, 1, -1, 1), padding=(radius, 0))
    return y.reshape(b, c, h, w)


def peak_separation(size: int) -> int:
    """Minimum distance in pixels (Chebyshev) between two top-k peaks of a ``size`` px map."""
    return max(2, size // 32)


def subpixel_peak(quality: torch.Tensor, row: int, col: int) -> tuple[float, float]:
    """``(x, y)`` of the vertex of the quadric fitted to the 3×3 neighbourhood of a peak of a
    ``(S, S)`` map: the peak's pixel where the neighbourhood leaves the map or is not a maximum,
    and never more than a pixel from it."""
    size = quality.shape[-1]
    if not (0 < row < size - 1 and 0 < col < size - 1):
        return float(col), float(row)
    f = quality[row - 1:row + 2, col - 1:col + 2].double().cpu().numpy()
    gradient = np.array([f[1, 2] - f[1, 0], f[2, 1] - f[0, 1]]) / 2.0
    hxy = (f[2, 2] - f[0, 2] - f[2, 0] + f[0, 0]) / 4.0
    hessian = np.array([[f[1, 2] - 2 * f[1, 1] + f[1, 0], hxy], [hxy, f[2, 1] - 2 * f[1, 1] + f[0, 1]]])
    if hessian[0, 0] >= 0 or np.linalg.det(hessian) <= 0:  # not a maximum (flat, ridge, saddle)
        return float(col), float(row)
    dx, dy = np.clip(-np.linalg.solve(hessian, gradient), -1.0, 1.0)
    return float(col + dx), float(row + dy)


def maps_to_grasps(maps: torch.Tensor, k: int, max_opening_px: float,
                   blur_sigma: float = 2.0, jaw_px: float | None = None) -> list[list[Grasp]]:
    """Up to ``k`` grasps per image, best first, from ``(B, 4, S, S)`` maps (network outputs or
    :func:`draw_targets`): see the module docstring. Always at least one per image. ``jaw_px``: every
    grasp's jaw; None for half its opening."""
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    maps = maps.detach().float()
    size = maps.shape[-1]
    quality = gaussian_blur(maps[:, QUALITY:QUALITY + 1], blur_sigma)[:, 0]
    weight = maps[:, QUALITY:QUALITY + 1].clamp(min=0.0)
    weighted = gaussian_blur(torch.cat([weight, maps[:, COS:] * weight], dim=1), blur_sigma)
    plain = gaussian_blur(maps[:, COS:], blur_sigma)
    norm = weighted[:, :1]
    values = torch.where(norm > 1e-6, weighted[:, 1:] / norm.clamp(min=1e-6), plain)  # cos, sin, width
    sep = peak_separation(size)
    local_max = F.max_pool2d(quality[:, None], 2 * sep + 1, stride=1, padding=sep)[:, 0]
    score = torch.where(quality >= local_max, quality, torch.full_like(quality, -math.inf)).flatten(1)
    count = min(k, score.shape[1])
    best, index = score.topk(count, dim=1)
    out: list[list[Grasp]] = []
    for i in range(maps.shape[0]):
        grasps = []
        for s, flat in zip(best[i].tolist(), index[i].tolist(), strict=True):
            if grasps and s == -math.inf:
                break
            row, col = divmod(flat, size)
            cos2t, sin2t, width = values[i, :, row, col].double().tolist()
            opening = max(width * max_opening_px, MIN_SIZE_PX)
            x, y = subpixel_peak(quality[i], row, col)
            jaw = jaw_px if jaw_px is not None else opening / 2.0
            grasps.append(Grasp(x, y, float(decode_angle(cos2t, sin2t)), opening, jaw))
        out.append(grasps)
    return out
