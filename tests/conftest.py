"""Shared fixtures: the real Jacquard samples (skipped when absent) and small generated datasets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jacquard.camera import jacquard_camera
from jacquard.formats.jacquard import write_scene
from jacquard.grasp import Grasp

SAMPLES = Path(__file__).resolve().parents[1].parent / "shared" / "jacquard-samples"


def peer_load(root: Path) -> list[dict]:
    """Read a Jacquard root exactly as GG-CNN / GR-ConvNet do.

    glob ``root/*/*_grasps.txt``, other files by suffix replacement, images with imageio, each grasp
    line parsed as ``[float(v) for v in l[:-1].split(';')]`` (the last character dropped).
    """
    import glob
    import os

    import imageio.v2 as imageio

    out = []
    for gf in sorted(glob.glob(os.path.join(str(root), "*", "*_grasps.txt"))):
        item = {"grasps_file": gf, "grasps": []}
        for suffix in ("perfect_depth.tiff", "stereo_depth.tiff", "RGB.png", "mask.png"):
            path = gf.replace("grasps.txt", suffix)
            item[suffix] = imageio.imread(path) if os.path.exists(path) else None
        with open(gf) as f:
            for line in f:
                x, y, theta, w, h = [float(v) for v in line[:-1].split(";")]
                item["grasps"].append((x, y, theta, w, h))
        out.append(item)
    return out


@pytest.fixture(scope="session")
def samples_root() -> Path:
    if not SAMPLES.is_dir():
        pytest.skip(f"real Jacquard samples not found at {SAMPLES}")
    return SAMPLES


def make_scene_arrays(size: int, seed: int) -> dict:
    """A synthetic scene: a box on the Jacquard plane, seen by the Jacquard camera at ``size`` px."""
    rng = np.random.default_rng(seed)
    cam = jacquard_camera(size)
    depth = cam.plane_depth().astype(np.float32)
    mask = np.zeros((size, size), bool)
    a, b = size // 3, size // 3 + size // 4
    mask[a:b, a + 2 : b + 5] = True
    depth[mask] -= 0.05
    stereo = depth + rng.normal(0, 0.002, depth.shape).astype(np.float32)
    stereo[rng.random(depth.shape) < 0.01] = -1.0
    rgb = rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
    c = (a + b) / 2
    grasps = [Grasp(c, c, 12.5, 20.0, 6.0), Grasp(c, c, 12.5, 20.0, 3.0),
              Grasp(c + 3, c - 2, -40.0, 15.5, 6.0)]
    return {"rgb": rgb, "perfect_depth": depth, "stereo_depth": stereo, "mask": mask, "grasps": grasps}


@pytest.fixture
def tiny_dataset(tmp_path: Path) -> Path:
    """Two objects (one with a 31-character id), three scenes, 64 px."""
    root = tmp_path / "data"
    for obj, ks in (("a" * 32, (0, 1)), ("b" * 31, (3,))):
        for k in ks:
            write_scene(root, obj, k, **make_scene_arrays(64, seed=k))
    return root
