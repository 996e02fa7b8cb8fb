"""Re-derive the default camera from the real samples: focal length from the 2 cm jaws, distance
and pitch from the background depth (see jacquard.camera's docstring for the method)."""

import math

import numpy as np
import pytest

from jacquard.camera import JACQUARD_DISTANCE_M, JACQUARD_FOCAL_PX, JACQUARD_PITCH_DEG, jacquard_camera
from jacquard.formats.jacquard import JacquardDataset

pytestmark = pytest.mark.samples


@pytest.fixture(scope="module")
def scenes(samples_root):
    return list(JacquardDataset(samples_root))


@pytest.fixture(scope="module")
def background(scenes):
    # The plane is the farthest surface: the per-pixel maximum over scenes removes the objects.
    return np.max(np.stack([s.perfect_depth for s in scenes]), axis=0).astype(float)


def test_focal_length_from_2cm_jaws(scenes):
    estimates = []
    for s in scenes:
        d = s.perfect_depth
        for g in s.grasp_groups:
            z = d[round(g.y), round(g.x)]
            estimates.append(g.jaws[0] * z / 0.02)  # the first row of a position is the 2 cm jaw
    assert len(estimates) == 1293
    assert np.median(estimates) == pytest.approx(JACQUARD_FOCAL_PX, rel=0.005)


def test_distance_and_pitch_from_background(background):
    v = np.arange(1024) - 511.5
    inv = 1.0 / background[:, 0]
    a = np.stack([np.ones_like(v), v], axis=1)
    intercept, slope = np.linalg.lstsq(a, inv, rcond=None)[0]
    distance = 1.0 / intercept
    pitch = math.degrees(math.atan(slope * distance * JACQUARD_FOCAL_PX))
    assert distance == pytest.approx(JACQUARD_DISTANCE_M, abs=2e-5)
    assert pitch == pytest.approx(JACQUARD_PITCH_DEG, abs=2e-3)


def test_default_camera_reproduces_background_within_1mm(background):
    err = np.abs(jacquard_camera().plane_depth() - background)
    assert err.max() < 1e-3
