"""Grasp candidates drawn from the density of aligned edges, as in the Jacquard paper.

A parallel-jaw grasp holds when the jaws close on two opposing surfaces. In a top view these are
pairs of *aligned edges*: an edge of the object's height field whose uphill direction points into
the object, and, at most one gripper opening further along that direction, an edge whose uphill
direction points back. Every edge pixel is paired this way (a vectorised march along its gradient),
and the midpoints of the pairs form the probability map candidates are drawn from: a candidate takes
a random pair and jitters its centre along the edges and its angle. A small fraction of candidates is
drawn uniformly over the object mask, so that shapes without clean edge pairs are still explored.

The opening written for a candidate follows real Jacquard's (``opening_law="jacquard"``, see
``jacquard.annotate.openings`` and docs/openings.md): its closing width (the run of mask pixels
through the centre along the closing direction) times the ratio of ``SamplerConfig.opening``
(default exactly 1.5, the real median), in 1.5-px steps, not capped at the gripper. In a scene of
several objects (``instances``, the object ids) the run is that of the object under the centre
(``OpeningLaw.clutter_width``): a neighbour touching it does not make it a wider object. The simulated
gripper opens to at most its maximum whatever is written (``GripperGeometry.pregrasp_half_opening``,
the same for annotation and SGT). Edge pairs wider than the gripper's opening less a clearance
cannot be grasped and are dropped. ``opening_law="pair"``
keeps the former rule (pair distance × uniform 1.15–1.8 + 4 mm, capped at 10 cm).

Everything is in pixels of the given camera; lengths in metres are converted with the depth at the
candidate's centre (``px = m · f / z``). Deterministic for a given ``numpy.random.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jacquard.annotate.openings import closing_widths, draw_ratios, masks_by_object, written_openings
from jacquard.camera import Camera
from jacquard.config.annotate import SamplerConfig
from jacquard.grasp import Grasp


@dataclass(frozen=True)
class EdgePairs:
    """Aligned edge pairs: midpoints (N, 2) in pixels, unit closing directions (N, 2), distances (N,)."""

    midpoints: np.ndarray
    directions: np.ndarray
    distances: np.ndarray

    def __len__(self) -> int:
        return len(self.distances)


def height_field(camera: Camera, depth: np.ndarray) -> np.ndarray:
    """Height of the seen surface above the table along the camera z (m); 0 on the table."""
    plane = camera.plane_depth()
    h = np.where(np.isfinite(depth) & (depth > 0), plane - depth, 0.0)
    return np.clip(h, 0.0, None)


def edge_pairs(camera: Camera, depth: np.ndarray, mask: np.ndarray, config: SamplerConfig,
               rng: np.random.Generator) -> EdgePairs:
    """Pair each edge pixel with the first opposing edge along its uphill direction."""
    import cv2

    h = height_field(camera, depth).astype(np.float32)
    h = np.where(mask, np.maximum(h, config.min_edge_height_m), h)  # flat objects still have a rim
    gx = cv2.Sobel(h, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(h, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    mag = np.hypot(gx, gy)
    edges = mag > config.min_edge_height_m / 2.0
    vs, us = np.nonzero(edges)
    if len(us) == 0:
        return EdgePairs(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    if len(us) > config.max_pairs:
        keep = np.sort(rng.choice(len(us), config.max_pairs, replace=False))
        us, vs = us[keep], vs[keep]
    nx = gx[vs, us] / mag[vs, us]
    ny = gy[vs, us] / mag[vs, us]
    z = depth[vs, us]
    max_px = np.ceil(config.max_opening_m * camera.intrinsics.fx / np.nanmin(depth[mask]) if mask.any()
                     else config.max_opening_m * camera.intrinsics.fx / np.nanmin(depth))
    steps = np.arange(2, int(max_px) + 1, dtype=np.float32)
    qu = np.rint(us[:, None] + nx[:, None] * steps[None, :]).astype(np.int64)
    qv = np.rint(vs[:, None] + ny[:, None] * steps[None, :]).astype(np.int64)
    inside = (qu >= 0) & (qu < camera.width) & (qv >= 0) & (qv < camera.height)
    qu, qv = np.clip(qu, 0, camera.width - 1), np.clip(qv, 0, camera.height - 1)
    q_mag = mag[qv, qu]
    dot = (gx[qv, qu] * nx[:, None] + gy[qv, qu] * ny[:, None]) / np.maximum(q_mag, 1e-12)
    hit = inside & edges[qv, qu] & (dot < -config.antipodal_cos)
    found = hit.any(axis=1)
    first = np.argmax(hit, axis=1)
    dist = steps[first].astype(float)
    # Pairs wider than the gripper at their own depth cannot be grasped.
    limit = config.max_opening_m * camera.intrinsics.fx / np.where(z > 0, z, np.inf)
    if config.opening_law == "pair":
        ok = found & (dist * config.opening_factor[0] <= limit)
    else:  # the object plus a clearance must fit between the open jaws
        ok = found & (dist + config.opening_extra_m * limit / config.max_opening_m <= limit)
    d = np.stack([nx, ny], axis=1)[ok]
    mid = np.stack([us, vs], axis=1)[ok] + d * dist[ok, None] / 2.0
    return EdgePairs(mid.astype(float), d.astype(float), dist[ok])


def probability_map(pairs: EdgePairs, shape: tuple[int, int], blur_px: float = 3.0) -> np.ndarray:
    """Density of aligned-edge midpoints, normalised to sum 1 (for pictures and diagnostics)."""
    import cv2

    m = np.zeros(shape, np.float32)
    if len(pairs):
        u = np.clip(np.rint(pairs.midpoints[:, 0]).astype(int), 0, shape[1] - 1)
        v = np.clip(np.rint(pairs.midpoints[:, 1]).astype(int), 0, shape[0] - 1)
        np.add.at(m, (v, u), 1.0)
        m = cv2.GaussianBlur(m, (0, 0), blur_px)
    total = m.sum()
    return m / total if total > 0 else m


def _px_per_m(camera: Camera, depth: np.ndarray, uv: np.ndarray) -> np.ndarray:
    u = np.clip(np.rint(uv[:, 0]).astype(int), 0, camera.width - 1)
    v = np.clip(np.rint(uv[:, 1]).astype(int), 0, camera.height - 1)
    z = depth[v, u]
    return camera.intrinsics.fx / np.where(z > 0, z, np.nan)


def sample_candidates(camera: Camera, depth: np.ndarray, mask: np.ndarray, config: SamplerConfig,
                      rng: np.random.Generator, n: int | None = None,
                      instances: np.ndarray | None = None) -> list[Grasp]:
    """``n`` (default ``config.candidates``) edge-density candidates, the rest uniform on the mask
    (``instances``: the object ids of a scene of several objects, for their openings)."""
    n = config.candidates if n is None else n
    pairs = edge_pairs(camera, depth, mask, config, rng)
    n_uniform = n if len(pairs) == 0 else round(n * config.uniform_fraction)
    n_edge = n - n_uniform
    out: list[Grasp] = []
    if n_edge:
        idx = rng.integers(0, len(pairs), n_edge)
        d = pairs.directions[idx]
        dist = pairs.distances[idx]
        along = np.stack([-d[:, 1], d[:, 0]], axis=1)  # along the edges
        shift = rng.uniform(-1, 1, n_edge) * config.centre_jitter * dist
        centre = pairs.midpoints[idx] + along * shift[:, None] + rng.normal(0, 0.5, (n_edge, 2))
        theta = np.degrees(np.arctan2(d[:, 1], d[:, 0])) + rng.normal(0, config.angle_jitter_deg, n_edge)
        if config.opening_law == "pair":
            factor = rng.uniform(*config.opening_factor, n_edge)
            out += _grasps(camera, depth, config, centre, theta, dist * factor)
        else:
            ratios = draw_ratios(config.opening, rng, n_edge)
            width = _closing_width(camera, depth, mask, config, centre, theta, instances)
            # A centre jittered off the object: its pair distance is its width.
            width = np.where(np.isfinite(width), width, dist)
            out += _grasps(camera, depth, config, centre, theta,
                           written_openings(config.opening, width, ratios, camera.width))
    if n_uniform:
        out += _uniform(camera, depth, mask, config, rng, n_uniform, on_mask=True, width_mask=mask,
                        instances=instances)
    return out


def draw_candidates(camera: Camera, depth: np.ndarray, mask: np.ndarray, config: SamplerConfig,
                    rng: np.random.Generator, instances: np.ndarray | None = None) -> list[Grasp]:
    """Candidates by the configured strategy (``instances``: see :func:`sample_candidates`)."""
    if config.strategy == "uniform":
        return sample_uniform(camera, depth, config, rng, width_mask=mask, instances=instances)
    return sample_candidates(camera, depth, mask, config, rng, instances=instances)


def sample_uniform(camera: Camera, depth: np.ndarray, config: SamplerConfig, rng: np.random.Generator,
                   n: int | None = None, mask: np.ndarray | None = None,
                   width_mask: np.ndarray | None = None,
                   instances: np.ndarray | None = None) -> list[Grasp]:
    """Baseline: centres uniform over the image (or the ``mask``), random angle.

    The opening follows the configured law where the centre lies on the object of ``width_mask``
    (default ``mask``; ``instances``: the object ids of a scene of several objects); elsewhere, and
    without a mask, it is uniform from 1 cm to the gripper's maximum at the centre's depth.
    """
    n = config.candidates if n is None else n
    return _uniform(camera, depth, mask, config, rng, n, on_mask=mask is not None,
                    width_mask=mask if width_mask is None else width_mask, instances=instances)


def _closing_width(camera: Camera, depth: np.ndarray, mask: np.ndarray, config: SamplerConfig,
                   centre: np.ndarray, theta: np.ndarray,
                   instances: np.ndarray | None = None) -> np.ndarray:
    """Closing widths (px) of candidates as :func:`_grasps` will write them (NaN off the object).

    With ``instances`` (and ``clutter_width="object"``) a centre on an object is measured on that
    object's mask alone, a centre between objects on ``mask``.
    """
    if config.opening.clutter_width == "union":
        instances = None
    height = height_field(camera, depth)  # once per draw, whatever the number of objects
    width = np.full(len(centre), np.nan)
    for on, own in masks_by_object(instances, mask, centre):
        width[on] = _mask_closing_width(camera, depth, own, config, centre[on], theta[on], height)
    return width


def _mask_closing_width(camera: Camera, depth: np.ndarray, mask: np.ndarray, config: SamplerConfig,
                        centre: np.ndarray, theta: np.ndarray,
                        height: np.ndarray) -> np.ndarray:
    """Closing widths (px) on one mask (``height``: :func:`height_field` of ``depth``).

    A centre in a gap counts when the object resumes on both sides within half the gripper's
    opening: the jaws can straddle it. With the ``mask-or-contact`` width, a mask run wider than
    the gripper opens (the line runs along a wide silhouette while the jaws close on a thin part
    standing out of it) is replaced by the contact width.
    """
    centre = np.clip(centre, 0, [camera.width - 1, camera.height - 1])
    ppm = _px_per_m(camera, depth, centre)
    reach = np.nan_to_num(config.max_opening_m / 2.0 * ppm, nan=0.0)
    law = config.opening
    angle = (theta + 90.0) % 180.0 - 90.0
    mask_width = closing_widths(mask, centre, angle, gap_reach=reach).width_px
    if law.width == "mask":
        return mask_width
    u = np.rint(centre[:, 0]).astype(int)
    v = np.rint(centre[:, 1]).astype(int)
    contact = closing_widths(mask, centre, angle, gap_reach=reach, height=height,
                             min_height=height[v, u] - law.contact_depth_m).width_px
    if law.width == "contact":
        return contact
    too_wide = mask_width > config.max_opening_m * ppm
    return np.where(too_wide & np.isfinite(contact), contact, mask_width)


def _uniform(camera: Camera, depth: np.ndarray, mask: np.ndarray | None, config: SamplerConfig,
             rng: np.random.Generator, n: int, on_mask: bool,
             width_mask: np.ndarray | None = None, instances: np.ndarray | None = None) -> list[Grasp]:
    if on_mask and mask is not None and mask.any():
        vs, us = np.nonzero(mask)
        pick = rng.integers(0, len(us), n)
        centre = np.stack([us[pick], vs[pick]], axis=1) + rng.uniform(-0.5, 0.5, (n, 2))
    else:
        centre = rng.uniform([0, 0], [camera.width - 1, camera.height - 1], (n, 2))
    theta = rng.uniform(-90, 90, n)
    opening_m = rng.uniform(0.01, config.max_opening_m, n)
    opening = opening_m * _px_per_m(camera, depth, centre)
    if config.opening_law != "pair" and width_mask is not None:
        ratios = draw_ratios(config.opening, rng, n)
        width = _closing_width(camera, depth, width_mask, config, centre, theta, instances)
        law = written_openings(config.opening, np.nan_to_num(width, nan=1.0), ratios, camera.width)
        opening = np.where(np.isfinite(width), law, opening)
    return _grasps(camera, depth, config, centre, theta, opening, add_extra=False)


def _grasps(camera: Camera, depth: np.ndarray, config: SamplerConfig, centre: np.ndarray,
            theta: np.ndarray, opening_px: np.ndarray, add_extra: bool = True) -> list[Grasp]:
    """Clip to the image (and, by the pair law, to the gripper's opening), set the jaw size, round
    like Jacquard files. Openings by the jacquard law are written as given, uncapped."""
    centre = np.clip(centre, 0, [camera.width - 1, camera.height - 1])
    ppm = _px_per_m(camera, depth, centre)
    if config.opening_law == "pair":
        if add_extra:
            opening_px = opening_px + config.opening_extra_m * ppm
        opening_px = np.minimum(opening_px, config.max_opening_m * ppm)
    jaw_px = config.jaw_m * ppm
    theta = (theta + 90.0) % 180.0 - 90.0
    rows = np.round(np.stack([centre[:, 0], centre[:, 1], theta, opening_px, jaw_px], axis=1), 5)
    return [Grasp(*map(float, r)) for r in rows if np.isfinite(r).all()]
