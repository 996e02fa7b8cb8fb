"""Remove near-duplicate grasps: one representative per cluster of similar rectangles."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jacquard.config.annotate import DedupConfig
from jacquard.grasp import Grasp, angle_differences


class KeptGrasps:
    """The representatives kept so far by greedy dedup, growing one grasp at a time.

    ``covers(g)`` says whether ``g`` duplicates a kept grasp: such a grasp is dropped whatever comes
    later, which lets annotation skip simulating candidates that could not add a position.
    """

    def __init__(self, config: DedupConfig, image_width: int = 1024) -> None:
        s = image_width / 1024.0
        self._position = config.position_px * s
        self._angle = config.angle_deg
        self._opening = config.opening_px * s
        self._rows = np.zeros((0, 4))

    def __len__(self) -> int:
        return len(self._rows)

    def covers(self, grasp: Grasp) -> bool:
        if not len(self._rows):
            return False
        x, y, angle, opening = grasp.as_tuple()[:4]
        k = self._rows
        return bool(np.any((np.hypot(k[:, 0] - x, k[:, 1] - y) < self._position)
                           & (angle_differences(k[:, 2], angle) < self._angle)
                           & (np.abs(k[:, 3] - opening) < self._opening)))

    def copy(self) -> KeptGrasps:
        """An independent copy: what the kept set would become, tried without changing this one."""
        other = KeptGrasps.__new__(KeptGrasps)
        other._position, other._angle, other._opening = self._position, self._angle, self._opening
        other._rows = self._rows.copy()
        return other

    def add(self, grasp: Grasp) -> bool:
        """Keep ``grasp`` unless it is covered; returns whether it was kept."""
        if self.covers(grasp):
            return False
        self._rows = np.vstack([self._rows, np.array(grasp.as_tuple()[:4], dtype=float)])
        return True


def deduplicate(grasps: Sequence[Grasp], config: DedupConfig, image_width: int = 1024) -> list[int]:
    """Indices of the grasps kept, in input order: a grasp is dropped if it duplicates one kept before.

    Greedy in input order, so the result is deterministic and the first of a cluster stands for it.
    """
    kept = KeptGrasps(config, image_width)
    return [i for i, g in enumerate(grasps) if kept.add(g)]
