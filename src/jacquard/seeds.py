"""Every seed of a scene, derived from the global seed and names alone.

A scene's randomness comes only from ``derive_seed(seed, object id, k, purpose)`` (SHA-256), so a
scene is the same whichever other scenes are generated, in which order and on which worker. This
module imports only the standard library, like the settings (:mod:`jacquard.config`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping


def derive_seed(seed: int, *parts: object) -> int:
    """A 63-bit seed from the global seed and names (stable across runs, processes and platforms)."""
    text = "\x1f".join([str(seed), *map(str, parts)])
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def recorded_seed(seeds: Mapping[str, int], scene_name: str, purpose: str) -> int:
    """A scene's seed for ``purpose``: the one its record holds, else derived from its name and the
    recorded global seed (records written before that seed was recorded)."""
    if purpose in seeds:
        return int(seeds[purpose])
    return derive_seed(int(seeds.get("global", 0)), scene_name, purpose)
