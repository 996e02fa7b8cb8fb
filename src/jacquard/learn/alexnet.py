"""The Jacquard paper's detector: AlexNet convolutions regressing one grasp vector per image.

Layers. ``features`` is AlexNet's convolution stack with torchvision's layout and parameter names
(``features.0`` conv 64×11×11 stride 4 pad 2, ReLU, max-pool 3/2, ``features.3`` conv 192×5×5 pad 2,
ReLU, max-pool, ``features.6`` conv 384×3×3, ``features.8`` conv 256×3×3, ``features.10`` conv
256×3×3, each with ReLU, then max-pool), so an ImageNet state dict of torchvision's AlexNet loads into
it (:func:`load_pretrained_alexnet`); ``avgpool`` pools to 6×6 whatever the input size (at least
:data:`MIN_INPUT_SIZE`). The fully connected part is new and trained from scratch, named ``head`` (not
torchvision's ``classifier``, so ImageNet's classifier can never load into it): as in the paper, two
hidden layers (dropout, linear, ReLU) and then the output, six numbers (the grasp vector of
:mod:`jacquard.learn.encoding`). The hidden layers have ``hidden`` units, 512 by default rather than
AlexNet's 4096: the paper's 9216×4096 layer alone is 38M weights, too slow to train on a CPU budget,
and one grasp vector needs far fewer.

Input. Channels RGB then depth. An RGB-D model's conv1 has four input channels; loading ImageNet
weights copies the RGB filters and gives the depth channel a copy of the blue filters (the paper's
choice: depth, normalised as the data module does, enters where blue did). ImageNet weights expect
``(v − mean) / std`` per channel (v in [0, 1]; torchvision's mean and std), our data gives
``u = v − ½``: the loader folds that difference into conv1 (weights ÷ std, bias + Σ w·(½ − mean)/std),
so the pretrained filters see the activations they were trained on without a second normalisation
in the data (:func:`fold_imagenet_normalisation`).

Loss (the paper's equation): for each image, the minimum over its annotated grasps of the squared
distance between the predicted and the annotated grasp vector, averaged over the batch's images that
have annotations. Only the nearest annotation receives gradient, so the network learns to predict one
of the grasps rather than their (often ungraspable) mean.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from jacquard.errors import DataError
from jacquard.grasp import Grasp
from jacquard.learn.encoding import VECTOR_SIZE, decode_vectors, encode_grasps
from jacquard.learn.grasp_model import GraspModel, eval_mode

if TYPE_CHECKING:
    from jacquard.learn.data import Batch

MIN_INPUT_SIZE = 63  # the smallest input the three 3/2 max-pools accept
FEATURE_CHANNELS = 256
POOLED = 6
BLUE = 2  # index of the blue channel in RGB


def alexnet_features(in_channels: int) -> nn.Sequential:
    """AlexNet's convolution stack; indices (and so parameter names) as in torchvision."""
    return nn.Sequential(
        nn.Conv2d(in_channels, 64, kernel_size=11, stride=4, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(64, 192, kernel_size=5, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
        nn.Conv2d(192, 384, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(384, 256, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(256, FEATURE_CHANNELS, kernel_size=3, padding=1),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(kernel_size=3, stride=2),
    )


class AlexNetGrasp(GraspModel):
    """The paper's AlexNet grasp regressor (see the module docstring).

    Parameters at the defaults (``hidden=512``): 7,454,534 for RGB, 7,439,046 for depth, 7,462,278
    for RGB-D; of these 2,469,696 (RGB) are the convolutions, 4,984,838 the fully connected head.
    """

    name = "alexnet"

    def __init__(self, input_kind: str = "rgbd", input_size: int = 224, hidden: int = 512,
                 dropout: float = 0.5) -> None:
        super().__init__(input_kind, input_size, {"hidden": int(hidden), "dropout": float(dropout)})
        if input_size < MIN_INPUT_SIZE:
            raise ValueError(f"alexnet needs an input of at least {MIN_INPUT_SIZE} px, got {input_size}")
        self.features = alexnet_features(self.in_channels)
        self.avgpool = nn.AdaptiveAvgPool2d((POOLED, POOLED))
        self.head = nn.Sequential(
            nn.Dropout(dropout),
            nn.Linear(FEATURE_CHANNELS * POOLED * POOLED, hidden),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(hidden, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, VECTOR_SIZE),
        )

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 6)`` grasp vectors."""
        x = self.avgpool(self.features(images))
        return self.head(torch.flatten(x, 1))

    def loss(self, batch: Batch) -> torch.Tensor:
        self.check_images(batch.images)
        return min_annotation_loss(self(batch.images), batch.grasps, self.input_size)

    @torch.no_grad()
    def predict_top_k(self, images: torch.Tensor, k: int = 1) -> list[list[Grasp]]:
        """One grasp per image (a regressor has no ranking): lists of length 1 whatever ``k``."""
        self.check_images(images)
        with eval_mode(self):
            vectors = self(images).double().cpu().numpy()
        return [[g] for g in decode_vectors(vectors, self.input_size)]


def min_annotation_loss(predicted: torch.Tensor, grasps: list[np.ndarray], size: int) -> torch.Tensor:
    """The paper's loss: mean over images of min over annotations of ‖predicted − annotated‖².

    ``predicted`` is ``(B, 6)`` grasp vectors, ``grasps`` B arrays ``(N_i, 5)`` in input pixels of an
    ``size``×``size`` image. Images without annotations are left out (a zero that keeps the graph
    when none has any).
    """
    if len(grasps) != len(predicted):
        raise ValueError(f"{len(predicted)} predictions for {len(grasps)} images")
    terms = []
    for vector, annotated in zip(predicted, grasps, strict=True):
        if len(annotated) == 0:
            continue
        target = torch.as_tensor(encode_grasps(annotated, size), dtype=vector.dtype, device=vector.device)
        terms.append(((target - vector) ** 2).sum(dim=1).min())
    if not terms:
        return predicted.sum() * 0.0
    return torch.stack(terms).mean()


def load_pretrained_alexnet(model: AlexNetGrasp, path: str | Path) -> list[str]:
    """Load the convolutions of a torchvision ImageNet AlexNet state dict file into ``model``.

    Only ``features.*`` is taken (the classifier is ignored). For each input channel of ``model``,
    conv1 takes the ImageNet filters of R, G, B in order and, for depth, those of blue, with the
    ImageNet input normalisation folded in (:func:`fold_imagenet_normalisation`). Returns the
    names loaded. A file that is not such a state dict raises DataError, and ``model`` is unchanged.
    """
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds (pickle, zip, EOF) for a bad file
        raise DataError(path, f"not a PyTorch state dict file ({type(exc).__name__})") from exc
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise DataError(path, f"not a state dict (a {type(state).__name__})")
    own = model.state_dict()
    wanted = [name for name in own if name.startswith("features.")]
    missing = [name for name in wanted if name not in state]
    if missing:
        raise DataError(path, f"not a torchvision AlexNet state dict: no {', '.join(missing[:3])}"
                              + (" ..." if len(missing) > 3 else ""))
    loaded: dict[str, torch.Tensor] = {}
    for name in wanted:
        value = state[name]
        if not isinstance(value, torch.Tensor):
            raise DataError(path, f"{name} is a {type(value).__name__}, not a tensor")
        if name == "features.0.weight":
            if value.ndim != 4 or value.shape[1] != 3:
                raise DataError(path, f"features.0.weight has shape {tuple(value.shape)}, "
                                      "not AlexNet's RGB conv1 (64, 3, 11, 11)")
            value = value[:, rgb_then_blue(model.input_kind)]
        if value.shape != own[name].shape:
            raise DataError(path, f"{name} has shape {tuple(value.shape)}, AlexNet's is "
                                  f"{tuple(own[name].shape)}")
        loaded[name] = value.to(own[name].dtype)
    if "features.0.weight" in loaded:
        weight, bias = fold_imagenet_normalisation(state["features.0.weight"].to(torch.float64),
                                                   state["features.0.bias"].to(torch.float64))
        conv1 = weight[:, rgb_then_blue(model.input_kind)]
        loaded["features.0.weight"] = conv1.to(own["features.0.weight"].dtype)
        if model.input_kind != "depth":  # a depth-only conv1 sees no RGB: its bias stays ImageNet's
            loaded["features.0.bias"] = bias.to(own["features.0.bias"].dtype)
    model.load_state_dict(loaded, strict=False)
    return list(loaded)


IMAGENET_MEAN = (0.485, 0.456, 0.406)  # torchvision's ImageNet input normalisation, RGB
IMAGENET_STD = (0.229, 0.224, 0.225)


def fold_imagenet_normalisation(weight: torch.Tensor,
                                bias: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """ImageNet conv1 (64, 3, k, k) rewritten for our RGB input ``u = v − ½`` instead of
    ``(v − mean) / std``: the same output wherever the filter does not overlap the zero padding.

    ``w·(u + ½ − mean)/std + b = (w/std)·u + (b + Σ w·(½ − mean)/std)``.
    """
    mean = torch.tensor(IMAGENET_MEAN, dtype=weight.dtype).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=weight.dtype).view(1, 3, 1, 1)
    folded = weight / std
    return folded, bias + (weight * (0.5 - mean) / std).sum(dim=(1, 2, 3))


def rgb_then_blue(input_kind: str) -> list[int]:
    """The ImageNet conv1 channel each input channel of ``input_kind`` takes: R, G, B; depth: B."""
    return {"rgb": [0, 1, 2], "depth": [BLUE], "rgbd": [0, 1, 2, BLUE]}[input_kind]
