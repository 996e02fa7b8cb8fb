"""Remove near-duplicate grasps: one representative per cluster of similar rectangles."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jacquard.grasp import Grasp


class DedupConfig(BaseModel):
    """Two grasps are duplicates when they are this close in all three respects.

    Pixel thresholds are given for 1024-px images and scale with the image width.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_px: float = Field(12.0, ge=0, description="centre distance at 1024 px")
    angle_deg: float = Field(15.0, ge=0, description="angle difference modulo 180°")
    opening_px: float = Field(25.0, ge=0, description="opening difference at 1024 px")


def deduplicate(grasps: Sequence[Grasp], config: DedupConfig, image_width: int = 1024) -> list[int]:
    """Indices of the grasps kept, in input order: a grasp is dropped if it duplicates one kept before.

    Greedy in input order, so the result is deterministic and the first of a cluster stands for it.
    """
    if not grasps:
        return []
    s = image_width / 1024.0
    a = np.array([g.as_tuple()[:4] for g in grasps], dtype=float)
    kept: list[int] = []
    kept_rows = np.zeros((0, 4))
    for i, row in enumerate(a):
        if len(kept_rows):
            d_pos = np.hypot(kept_rows[:, 0] - row[0], kept_rows[:, 1] - row[1])
            d_ang = np.abs((kept_rows[:, 2] - row[2] + 90.0) % 180.0 - 90.0)
            d_open = np.abs(kept_rows[:, 3] - row[3])
            dup = ((d_pos < config.position_px * s) & (d_ang < config.angle_deg)
                   & (d_open < config.opening_px * s))
            if dup.any():
                continue
        kept.append(i)
        kept_rows = np.vstack([kept_rows, row])
    return kept
