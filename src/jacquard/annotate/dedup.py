"""Grasps near each other: near-duplicates removed (one representative per cluster of similar
rectangles), and the regions where trials failed, which pass 1 does not simulate again."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from jacquard.config.annotate import DedupConfig
from jacquard.grasp import Grasp, angle_differences


class GraspSet:
    """Grasps collected so far, and which of them are near a given grasp: closer than ``config``'s
    thresholds in position, angle (modulo 180°) and opening all at once (px at 1024, scaled with
    ``image_width``)."""

    def __init__(self, config: DedupConfig, image_width: int = 1024) -> None:
        s = image_width / 1024.0
        self._position = config.position_px * s
        self._angle = config.angle_deg
        self._opening = config.opening_px * s
        self._rows = np.zeros((0, 4))

    def __len__(self) -> int:
        return len(self._rows)

    def count_near(self, grasp: Grasp) -> int:
        if not len(self._rows):
            return 0
        x, y, angle, opening = grasp.as_tuple()[:4]
        k = self._rows
        return int(np.count_nonzero((np.hypot(k[:, 0] - x, k[:, 1] - y) < self._position)
                                    & (angle_differences(k[:, 2], angle) < self._angle)
                                    & (np.abs(k[:, 3] - opening) < self._opening)))

    def covers(self, grasp: Grasp) -> bool:
        return self.count_near(grasp) > 0

    def append(self, grasp: Grasp) -> None:
        self._rows = np.vstack([self._rows, np.array(grasp.as_tuple()[:4], dtype=float)])

    def copy(self) -> GraspSet:
        """An independent copy: what the set would become, tried without changing this one."""
        other = type(self).__new__(type(self))
        other._position, other._angle, other._opening = self._position, self._angle, self._opening
        other._rows = self._rows.copy()
        return other


class KeptGrasps(GraspSet):
    """The representatives kept so far by greedy dedup, growing one grasp at a time.

    ``covers(g)`` says whether ``g`` duplicates a kept grasp: such a grasp is dropped whatever comes
    later, which lets annotation skip simulating candidates that could not add a position.
    """

    def add(self, grasp: Grasp) -> bool:
        """Keep ``grasp`` unless it is covered; returns whether it was kept."""
        if self.covers(grasp):
            return False
        self.append(grasp)
        return True


class KeptGraspsByObject:
    """Greedy dedup within each object of a scene of several objects: a grasp duplicates only the
    kept grasps with its key (the object under its centre), so the key is known before the trial
    and a covered candidate can still be skipped unsimulated."""

    def __init__(self, config: DedupConfig, image_width: int, key: Callable[[Grasp], int]) -> None:
        self._config, self._width, self._key = config, image_width, key
        self._kept: dict[int, KeptGrasps] = {}

    def covers(self, grasp: Grasp) -> bool:
        kept = self._kept.get(self._key(grasp))
        return kept is not None and kept.covers(grasp)

    def add(self, grasp: Grasp) -> bool:
        key = self._key(grasp)
        if key not in self._kept:
            self._kept[key] = KeptGrasps(self._config, self._width)
        return self._kept[key].add(grasp)

    def copy(self) -> KeptGraspsByObject:
        other = KeptGraspsByObject(self._config, self._width, self._key)
        other._kept = {k: v.copy() for k, v in self._kept.items()}
        return other


class FailedRegions:
    """Where simulated trials have failed and nothing has succeeded: pass 1 does not simulate there.

    On real meshes most of pass 1 is simulated failures in regions where nothing holds (a rim too
    wide, a side too smooth): a candidate with ``failures`` failed trials near it (thresholds
    ``region``) and no success near it is skipped. Only simulated failures count (a kinematic
    rejection costs nothing to repeat), and a success that failed its robust check still counts as
    a success. ``failures`` 0: off.
    """

    def __init__(self, failures: int, region: DedupConfig, image_width: int = 1024) -> None:
        self.failures = failures
        self._failed = GraspSet(region, image_width)
        self._succeeded = GraspSet(region, image_width)

    def hopeless(self, grasp: Grasp) -> bool:
        return bool(self.failures) and self._failed.count_near(grasp) >= self.failures \
            and not self._succeeded.covers(grasp)

    def record(self, grasp: Grasp, success: bool) -> None:
        """One simulated pass-1 trial's outcome (not for kinematic rejections)."""
        (self._succeeded if success else self._failed).append(grasp)


def deduplicate(grasps: Sequence[Grasp], config: DedupConfig, image_width: int = 1024) -> list[int]:
    """Indices of the grasps kept, in input order: a grasp is dropped if it duplicates one kept before.

    Greedy in input order, so the result is deterministic and the first of a cluster stands for it.
    """
    kept = KeptGrasps(config, image_width)
    return [i for i, g in enumerate(grasps) if kept.add(g)]
