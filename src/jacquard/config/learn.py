"""Settings of learning: a training run's ``TrainConfig`` (saved in its ``config.json``) and the
choices it offers. Data only, like every settings module, so the CLI reads them without torch."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from jacquard.errors import DataError

MODEL_NAMES = ("grconv", "alexnet")  # the GR-ConvNet family (default) and the paper's AlexNet
DEFAULT_INPUT_SIZE = {"grconv": 224, "alexnet": 224}  # px, each model's input when none is given
DATASET_FORMATS = ("jacquard", "cornell")
INPUT_KINDS = ("rgb", "depth", "rgbd")
DEPTHS = ("perfect", "stereo")  # which depth image a model reads
SPLIT_KINDS = ("object", "image")  # held-out objects, or held-out images
METRICS = ("rect", "sgt", "both")  # what jacquard evaluate computes
DEVICE_CHOICES = ("auto", "cpu", "cuda")  # a learning command's torch device (or cuda:N)


def _setting(default: object, about: str) -> object:
    """A field with its description, which the CLI's help shows beside the default."""
    return field(default=default, metadata={"help": about})


@dataclass(frozen=True)
class TrainConfig:
    """Everything that decides a run's result (saved in ``config.json``)."""

    data: str
    fmt: str = _setting("jacquard", "dataset format")
    model: str = _setting("grconv", "grasp detector")
    input_kind: str = _setting("rgbd", "what the model sees")
    input_size: int | None = _setting(None, "input px (None: the model's DEFAULT_INPUT_SIZE)")
    depth: str = _setting("perfect", "the depth image the model reads")
    split: str = _setting("object", "held-out objects or held-out images")
    folds: int = _setting(5, "folds of the split")
    fold: int = _setting(0, "the held-out fold")
    iterations: int = _setting(1000, "training iterations")
    batch: int = _setting(8, "images per iteration")
    seed: int = _setting(0, "seed of split, initialisation and data order")
    augment: bool = _setting(True, "rotation, translation, zoom, mirror and background augmentation")
    textures: str | None = _setting(None, "a folder of background images for augmentation")
    pretrained: str | None = _setting(None, "a torchvision AlexNet state dict (alexnet only)")
    eval_every: int | None = _setting(None, "held-out evaluation every this many iterations "
                                      "(None: every checkpoint)")
    checkpoint_every: int | None = _setting(None, "checkpoint every this many iterations (None: a tenth)")
    eval_images: int = _setting(200, "held-out images evaluated during training (all at the end)")
    log_every: int = _setting(10, "iterations between logged losses")

    @property
    def size(self) -> int:
        return self.input_size or DEFAULT_INPUT_SIZE[self.model]

    @property
    def checkpoint_interval(self) -> int:
        return self.checkpoint_every or max(10, self.iterations // 10)

    @property
    def eval_interval(self) -> int:
        return self.eval_every or self.checkpoint_interval

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, raw: dict, path: str | Path) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(raw) - names
        if unknown or "data" not in raw:
            raise DataError(path, f"not a training config (unknown keys {sorted(unknown)} or no 'data')")
        return cls(**raw)
