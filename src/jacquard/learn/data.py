"""Placeholder: only the contract's ``Batch``, so the models can be built and tested in this branch.

The data engineer's full module (Sample, GraspDataset, collate, ...) replaces this file on merge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


@dataclass
class Batch:
    images: torch.Tensor  # (B, C, S, S)
    grasps: list[np.ndarray]  # B arrays (N_i, 5), input pixels
    masks: list[np.ndarray | None]
    samples: list[Any]  # list[Sample]
