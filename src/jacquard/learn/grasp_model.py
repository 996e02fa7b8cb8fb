"""What every grasp detector offers the trainer and the evaluator: :class:`GraspModel`.

Kept apart from :mod:`jacquard.learn.models` (which builds the concrete models) so that the models
can subclass it without an import cycle.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import torch

from jacquard.grasp import Grasp
from jacquard.learn.data import CHANNELS

if TYPE_CHECKING:
    from jacquard.learn.data import Batch


class GraspModel(torch.nn.Module):
    """A grasp detector on ``input_size``×``input_size`` images of ``input_kind``.

    Subclasses set :attr:`name`, implement ``forward``, :meth:`loss` and :meth:`predict_top_k`, and
    keep in :attr:`options` the keyword arguments ``build_model`` needs to rebuild them.
    """

    name: str = ""
    # Options the trainer sets from the training labels before the first step (``train.label_options``).
    label_options: tuple[str, ...] = ()
    # Whether the trainer calibrates the openings it writes when training ends (``opening_scale``).
    calibrates_opening: bool = False

    def __init__(self, input_kind: str, input_size: int, options: dict[str, Any]) -> None:
        super().__init__()
        if input_kind not in CHANNELS:
            raise ValueError(f"unknown input kind {input_kind!r}: one of {', '.join(CHANNELS)}")
        self.input_kind = input_kind
        self.input_size = int(input_size)
        self.options = dict(options)

    @property
    def in_channels(self) -> int:
        return CHANNELS[self.input_kind]

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def check_images(self, images: torch.Tensor) -> None:
        """Raise ValueError unless ``images`` is ``(B, C, S, S)`` for this model's kind and size."""
        want = (self.in_channels, self.input_size, self.input_size)
        if images.ndim != 4 or tuple(images.shape[1:]) != want:
            raise ValueError(f"{self.name} ({self.input_kind}, {self.input_size} px) takes images "
                             f"(B, {', '.join(map(str, want))}), got {tuple(images.shape)}")

    def loss(self, batch: Batch) -> torch.Tensor:
        """Scalar training loss of a batch."""
        raise NotImplementedError

    @torch.no_grad()
    def predict_top_k(self, images: torch.Tensor, k: int = 1) -> list[list[Grasp]]:
        """Up to ``k`` grasps per image, best first, in input pixels."""
        raise NotImplementedError

    @torch.no_grad()
    def predict(self, images: torch.Tensor) -> list[Grasp]:
        """The top-1 grasp of each image, in input pixels (computed in eval mode; the mode the
        model was in is restored)."""
        return [grasps[0] for grasps in self.predict_top_k(images, 1)]

    def config(self) -> dict[str, Any]:
        """JSON-ready: what :func:`jacquard.learn.models.model_from_config` needs to rebuild the model."""
        return {"name": self.name, "input_kind": self.input_kind, "input_size": self.input_size,
                "options": dict(self.options)}

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())


@contextmanager
def eval_mode(model: torch.nn.Module) -> Iterator[torch.nn.Module]:
    """The model in eval mode inside the block (batch norm and dropout as at inference), its previous
    mode restored after."""
    was_training = model.training
    model.eval()
    try:
        yield model
    finally:
        model.train(was_training)
