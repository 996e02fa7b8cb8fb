"""Train/test splits of a dataset's images: object-wise or image-wise, k folds, seeded, saved as JSON.

Object-wise (the default, the paper's harder protocol): every image of an object falls in the same
fold, so the test images show objects the model never saw. Image-wise: images are dealt into folds
one by one, so the same object may be in both parts. Folds are made by shuffling the sorted groups
(objects or images) with ``numpy.random.default_rng(seed)`` and cutting the shuffled list into
``folds`` contiguous parts whose sizes differ by at most one: the same refs, seed and fold count give
the same folds on any machine, and the ``folds`` test parts together cover every image exactly once.

The split is saved in the run folder (:meth:`Split.save`) so that an evaluation finds the held-out
images of the run it evaluates.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from jacquard.config.learn import SPLIT_KINDS
from jacquard.errors import DataError
from jacquard.formats.jacquard import CLUTTER_FOLDER
from jacquard.io import read_text, write_text_atomic

if TYPE_CHECKING:
    from jacquard.learn.data import ImageRef



@dataclass
class Split:
    """Which images (by name, ``<k>_<objid>`` for Jacquard) train and which test, and how it was made."""

    kind: str
    folds: int
    fold: int
    seed: int
    train: list[str] = field(default_factory=list)
    test: list[str] = field(default_factory=list)

    def save(self, path: str | Path) -> Path:
        """Write as JSON (atomically: a temporary name, then renamed)."""
        path = Path(path)
        write_text_atomic(path, json.dumps(asdict(self), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Split:
        """Read a saved split; a malformed file or an empty part is a :class:`DataError` naming it."""
        path = Path(path)
        try:
            raw = json.loads(read_text(path))
        except json.JSONDecodeError as e:
            raise DataError(path, f"invalid JSON ({e.msg})", e.lineno) from None
        names = ("kind", "folds", "fold", "seed", "train", "test")
        if not isinstance(raw, dict) or any(k not in raw for k in names):
            raise DataError(path, f"not a split: expected the keys {', '.join(names)}")
        if raw["kind"] not in SPLIT_KINDS:
            raise DataError(path, f"split kind must be one of {', '.join(SPLIT_KINDS)}, got {raw['kind']!r}")
        if not (isinstance(raw["train"], list) and isinstance(raw["test"], list)
                and all(isinstance(n, str) for n in raw["train"] + raw["test"])):
            raise DataError(path, "train and test must be lists of image names")
        if not raw["train"] or not raw["test"]:
            raise DataError(path, f"split has an empty {'train' if not raw['train'] else 'test'} part")
        return cls(str(raw["kind"]), int(raw["folds"]), int(raw["fold"]), int(raw["seed"]),
                   list(raw["train"]), list(raw["test"]))

    def select(self, refs: Sequence[ImageRef], part: str) -> list[ImageRef]:
        """The refs of ``part`` ("train" or "test"), in the order of ``refs``.

        A name of the split that ``refs`` lacks means the data changed since the split was made: a
        :class:`DataError` naming the first missing image.
        """
        if part not in ("train", "test"):
            raise ValueError(f"part must be 'train' or 'test', got {part!r}")
        wanted = self.train if part == "train" else self.test
        by_name = {r.name: r for r in refs}
        missing = [n for n in wanted if n not in by_name]
        if missing:
            root = refs[0].root if refs else "<no images>"
            raise DataError(root, f"{len(missing)} image(s) of the split's {part} part are not in this "
                            f"dataset (first: {missing[0]})")
        keep = set(wanted)
        return [r for r in refs if r.name in keep]


def make_split(refs: Sequence[ImageRef], kind: str = "object", folds: int = 5, fold: int = 0,
               seed: int = 0) -> Split:
    """Fold ``fold`` of ``folds`` as the test part, the others as the training part.

    Raises :class:`DataError` when there are fewer objects (object-wise) or images (image-wise)
    than folds, which would leave a fold empty.
    """
    if kind not in SPLIT_KINDS:
        raise ValueError(f"split kind must be one of {', '.join(SPLIT_KINDS)}, got {kind!r}")
    if folds < 2:
        raise ValueError(f"folds must be at least 2, got {folds}")
    if not 0 <= fold < folds:
        raise ValueError(f"fold must be in 0..{folds - 1}, got {fold}")
    root = refs[0].root if refs else "<no images>"
    names = [r.name for r in refs]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise DataError(root, f"image name {dup!r} appears twice: a split needs unique image names")
    group_of = {r.name: (r.object_id if kind == "object" else r.name) for r in refs}
    groups = sorted(set(group_of.values()))
    what = "objects" if kind == "object" else "images"
    if len(groups) < folds:
        hint = ("use fewer --folds" if groups != [CLUTTER_FOLDER] else
                "the scenes of several objects are all in one folder, clutter/: use --split image")
        raise DataError(root, f"{len(groups)} {what} cannot fill {folds} folds: each fold needs at least "
                        f"one ({hint})")
    order = np.random.default_rng(seed).permutation(len(groups))
    test_groups = {groups[i] for i in np.array_split(order, folds)[fold]}
    train = [r.name for r in refs if group_of[r.name] not in test_groups]
    test = [r.name for r in refs if group_of[r.name] in test_groups]
    return Split(kind, folds, fold, seed, train, test)
