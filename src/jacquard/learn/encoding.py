"""The wrap-safe grasp encodings the models regress.

A grasp is symmetric under θ → θ + 180°, so its angle is a point on a circle of period 180°, not a
number: regressing θ itself punishes a prediction of 89° for a truth of −89° as a 178° error when
the two are 2° apart. Doubling the angle makes the period 360°, and the pair ``(cos 2θ, sin 2θ)`` is
then continuous and single-valued; decoding is ``θ = ½·atan2(sin 2θ, cos 2θ)``, which gives back the
angle modulo 180° in (−90°, 90°] (the convention of :func:`jacquard.grasp.normalize_angle`). The
angle is that of the file (Jacquard's: y down, closing direction (cos θ, sin θ)); it is never negated.

The grasp vector of the paper's AlexNet, ``g = (x, y, h, w, θ)``, is written here as six numbers
(:data:`VECTOR_FIELDS`), each of order one so that a squared distance weighs them alike:

* ``x, y``: the centre as a fraction of the input size, ``(x + ½) / S`` (pixel centres at integers,
  so the image spans [0, 1]);
* ``opening, jaw``: the rectangle's length along the closing direction (the paper's ``w``) and its
  jaw size (the paper's ``h``), as fractions of ``S``;
* ``cos 2θ, sin 2θ``: the angle, as above.
"""

from __future__ import annotations

import numpy as np

from jacquard.grasp import Grasp

VECTOR_FIELDS = ("x", "y", "opening", "jaw", "cos2t", "sin2t")
VECTOR_SIZE = len(VECTOR_FIELDS)
MIN_SIZE_PX = 1.0  # decoded openings and jaws are at least one pixel


def encode_angle(theta_deg: np.ndarray | float) -> np.ndarray:
    """``(..., 2)``: ``(cos 2θ, sin 2θ)`` of angles in degrees."""
    t = np.radians(2.0 * np.asarray(theta_deg, dtype=np.float64))
    return np.stack([np.cos(t), np.sin(t)], axis=-1)


def decode_angle(cos2t: np.ndarray | float, sin2t: np.ndarray | float) -> np.ndarray:
    """Angles in degrees in (−90, 90] from ``(cos 2θ, sin 2θ)`` (the pair need not be unit length)."""
    a = 0.5 * np.degrees(np.arctan2(np.asarray(sin2t, dtype=np.float64), np.asarray(cos2t, dtype=np.float64)))
    return np.where(a <= -90.0, a + 180.0, a)


def encode_grasps(grasps: np.ndarray, size: int) -> np.ndarray:
    """``(N, 6)`` grasp vectors of ``(N, 5)`` grasps ``x, y, θ, opening, jaw`` in pixels of an
    ``size``×``size`` input."""
    g = np.asarray(grasps, dtype=np.float64).reshape(-1, 5)
    out = np.empty((len(g), VECTOR_SIZE))
    out[:, 0] = (g[:, 0] + 0.5) / size
    out[:, 1] = (g[:, 1] + 0.5) / size
    out[:, 2] = g[:, 3] / size
    out[:, 3] = g[:, 4] / size
    out[:, 4:6] = encode_angle(g[:, 2])
    return out


def decode_vectors(vectors: np.ndarray, size: int) -> list[Grasp]:
    """The grasps, in pixels of an ``size``×``size`` input, of ``(N, 6)`` grasp vectors. Openings
    and jaws are taken by magnitude and at least :data:`MIN_SIZE_PX` (a regressor may output any
    real number)."""
    v = np.asarray(vectors, dtype=np.float64).reshape(-1, VECTOR_SIZE)
    theta = decode_angle(v[:, 4], v[:, 5])
    return [
        Grasp(
            float(row[0] * size - 0.5),
            float(row[1] * size - 0.5),
            float(t),
            max(abs(float(row[2])) * size, MIN_SIZE_PX),
            max(abs(float(row[3])) * size, MIN_SIZE_PX),
        )
        for row, t in zip(v, theta, strict=True)
    ]
