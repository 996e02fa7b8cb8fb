"""Building grasp detectors by name, and rebuilding them from a checkpoint's config and weights.

``grconv`` (the default, :mod:`jacquard.learn.grconv`) and ``alexnet`` (the paper's,
:mod:`jacquard.learn.alexnet`). A checkpoint is a config (:meth:`GraspModel.config`, JSON) and a
state dict; :func:`load_checkpoint_state` checks every weight's name and shape before loading, so a
config naming another model or input kind than the weights were trained as is a one-line DataError,
not a page of torch's "size mismatch" text.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from jacquard.config.learn import DEFAULT_INPUT_SIZE
from jacquard.errors import DataError
from jacquard.learn.alexnet import AlexNetGrasp, load_pretrained_alexnet
from jacquard.learn.data import CHANNELS
from jacquard.learn.grasp_model import GraspModel
from jacquard.learn.grconv import GRConvNet

__all__ = ["MODELS", "GraspModel", "build_model", "load_checkpoint_state",
           "load_pretrained_alexnet", "model_from_config"]

MODELS: dict[str, type[GraspModel]] = {"grconv": GRConvNet, "alexnet": AlexNetGrasp}


def build_model(name: str = "grconv", input_kind: str = "rgbd", input_size: int | None = None,
                **options: Any) -> GraspModel:
    """A freshly initialised model (weights from torch's global generator: seed it first).

    ``input_size`` defaults to :data:`DEFAULT_INPUT_SIZE`; ``options`` are the model's own keyword
    arguments (grconv: ``blocks``, ``max_opening``, ``blur_sigma``; alexnet: ``hidden``, ``dropout``).
    Raises ValueError for an unknown name, input kind or option.
    """
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}: one of {', '.join(MODELS)}")
    if input_kind not in CHANNELS:
        raise ValueError(f"unknown input kind {input_kind!r}: one of {', '.join(CHANNELS)}")
    size = DEFAULT_INPUT_SIZE[name] if input_size is None else int(input_size)
    try:
        return MODELS[name](input_kind=input_kind, input_size=size, **options)
    except TypeError as exc:
        raise ValueError(f"{name}: {exc}") from exc


def model_from_config(config: Mapping[str, Any], source: str | Path = "config") -> GraspModel:
    """The model a :meth:`GraspModel.config` describes; DataError naming ``source`` (the config's
    file) when the config is not one."""
    if not isinstance(config, Mapping) or not {"name", "input_kind", "input_size"} <= config.keys():
        raise DataError(source, "not a model config (needs name, input_kind, input_size)")
    options = config.get("options") or {}
    try:
        return build_model(config["name"], config["input_kind"], config["input_size"], **options)
    except (ValueError, TypeError) as exc:
        raise DataError(source, str(exc)) from exc


def load_checkpoint_state(model: GraspModel, state_dict: Mapping[str, Any],
                          source: str | Path = "checkpoint") -> None:
    """Load ``state_dict`` into ``model`` after checking that every name and shape matches.

    A mismatch (weights of another model, input kind or size option) raises a one-line DataError
    naming ``source`` and leaves ``model`` unchanged.
    """
    if not isinstance(state_dict, Mapping):
        raise DataError(source, f"weights are a {type(state_dict).__name__}, not a state dict")
    own = model.state_dict()
    what = f"{model.name} ({model.input_kind} input)"
    missing = [k for k in own if k not in state_dict]
    unexpected = [k for k in state_dict if k not in own]
    if missing or unexpected:
        detail = "; ".join(part for part in (
            f"missing {_names(missing)}" if missing else "",
            f"unexpected {_names(unexpected)}" if unexpected else "") if part)
        raise DataError(source, f"the weights are not those of a {what} model: {detail}")
    for key, value in state_dict.items():
        shape = tuple(value.shape) if isinstance(value, torch.Tensor) else None
        if shape != tuple(own[key].shape):
            raise DataError(source, f"the weights are not those of a {what} model: {key} has shape "
                                    f"{shape}, the model's is {tuple(own[key].shape)} (another model "
                                    "or input kind?)")
    model.load_state_dict(dict(state_dict))


def _names(keys: list[str], shown: int = 3) -> str:
    return ", ".join(keys[:shown]) + (f" and {len(keys) - shown} more" if len(keys) > shown else "")
