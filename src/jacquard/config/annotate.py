"""Settings of annotation: the opening law, the candidate sampler, dedup and the two passes."""

from __future__ import annotations

import itertools
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator


class OpeningLaw(BaseModel):
    """How a candidate's written opening follows from its closing width (recorded in scene.json).

    The default writes real Jacquard's relation, ``1.5 × the mask run``, as a law and not as noise:
    the real spread around it comes from the objects' geometry (raised thin bars whose side faces
    widen the mask, jaws closing across rails), which a random ratio per candidate does not
    reproduce: drawn from ``REAL_RATIO_QUANTILES`` it makes the successful (written) openings wider
    than real ones (wide jaws succeed more often) and duplicates positions by opening
    (docs/openings.md).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    width: Literal["mask-or-contact", "mask", "contact"] = Field(
        "mask-or-contact", description="mask: the mask run along the closing line (what "
        "opening_figures measures); contact: only the mask pixels standing at least as high as the "
        "fingertips (the centre's height less contact_depth_m), what the jaws close on: a cup's wall "
        "rather than the cup; mask-or-contact: the mask run, or the contact width where the mask run "
        "is wider than the gripper opens (real Jacquard writes 0.24 × such runs, not 1.5 ×)")
    contact_depth_m: float = Field(
        0.02, ge=0, description="contact width: fingertips this far below the centre's surface "
        "(TrialConfig.grasp_depth)")
    ratio_quantiles: tuple[float, ...] = Field(
        (1.5, 1.5),
        description="quantile function of opening / width at equally spaced probabilities 0 … 1 "
        "(inverse-CDF sampling, linear in between); default: exactly 1.5, the real median. "
        "REAL_RATIO_QUANTILES is the real distribution")
    quantum_px: float = Field(
        1.5, ge=0, description="openings are written as multiples of this at 1024 px (scaled with the "
        "image width; real Jacquard: 1.5 px); 0 keeps the drawn value (5 decimals)")
    min_opening_px: float = Field(
        1.5, ge=0, description="smallest written opening at 1024 px (scaled with the image width)")
    clutter_width: Literal["object", "union"] = Field(
        "object", description="in a scene of several objects, the closing width of a centre on an "
        "object is measured on that object's own mask (object), so a neighbour touching it along the "
        "closing line does not widen it, or on the union of the objects (union: clutter datasets made "
        "before 2026-12-23); a centre between objects is measured on the union either way (a gap)")

    @field_validator("ratio_quantiles")
    @classmethod
    def _monotone(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) < 2 or any(b < a for a, b in itertools.pairwise(v)) or v[0] <= 0:
            raise ValueError("ratio_quantiles: at least two positive, non-decreasing values")
        return v


class SamplerConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    candidates: int = Field(2000, ge=1, description="candidates drawn per scene")
    uniform_fraction: float = Field(0.1, ge=0, le=1, description="share drawn uniformly on the mask")
    max_opening_m: float = Field(
        0.10, gt=0, description="gripper's largest opening: wider edge pairs cannot be grasped (the pair "
        "law also caps openings at it)")
    opening_law: Literal["jacquard", "pair"] = Field(
        "jacquard", description="jacquard: opening = closing width (mask run) × the ratio of "
        "`opening` (1.5), as real Jacquard writes it, not capped; pair: the former rule, pair distance × "
        "uniform(opening_factor) + opening_extra_m, capped at max_opening_m")
    opening: OpeningLaw = Field(
        default_factory=OpeningLaw, description="the jacquard law: which width, the ratio, the quantum")
    opening_factor: tuple[float, float] = Field(
        (1.15, 1.8), description="pair law: opening / pair distance range")
    opening_extra_m: float = Field(
        0.004, ge=0, description="pair law: added to every opening; jacquard law: an edge pair is kept if "
        "its distance plus this clearance fits in max_opening_m")
    angle_jitter_deg: float = Field(6.0, ge=0, description="s.d. of the angle noise")
    centre_jitter: float = Field(0.35, ge=0, description="centre jitter along the edges, × pair distance")
    min_edge_height_m: float = Field(0.003, gt=0, description="height step that makes an edge")
    antipodal_cos: float = Field(0.8, ge=0, le=1, description="|cos| between opposing edge normals")
    max_pairs: int = Field(20000, ge=1, description="edge pixels paired at most (subsampled)")
    jaw_m: float = Field(0.02, gt=0, description="jaw size of the candidates (the 2 cm first pass)")
    strategy: Literal["edges", "uniform"] = Field(
        "edges", description="edges: the aligned-edge density; uniform: centres uniform over the image "
        "(the baseline of benchmarks/bench_sampling.py)"
    )


class DedupConfig(BaseModel):
    """Two grasps are duplicates when they are this close in all three respects.

    Pixel thresholds are given for 1024-px images and scale with the image width.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_px: float = Field(
        20.0, ge=0, description="centre distance at 1024 px: 20 packs positions as densely as real "
        "Jacquard's (0.21 pairs of positions within 20 px and 15° per position; docs/objects.md)")
    angle_deg: float = Field(15.0, ge=0, description="angle difference modulo 180°")
    opening_px: float = Field(25.0, ge=0, description="opening difference at 1024 px")


# Robust labels (Dex-Net's idea): a grasp is a label only if it also succeeds a gripper's near-miss
# away: 2.1 px (1.7 mm at the Jacquard camera) off diagonally, turned 6°, opened 5% more or less, each
# way (docs/trial.md measures what they cost and buy; 4° left the new real meshes' detector-scale
# near-misses under 90%).
ROBUST_MOVES: tuple[tuple[float, float, float, float], ...] = (
    (1.5, 1.5, 6.0, 1.05), (-1.5, -1.5, -6.0, 0.95))


class AnnotationConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    sampler: SamplerConfig = Field(default_factory=SamplerConfig)
    dedup: DedupConfig = Field(default_factory=DedupConfig)
    first_jaw_m: float = Field(0.02, gt=0, description="jaw size of pass 1 (the paper's 2 cm)")
    chunk: int = Field(250, ge=1, description="pass 1 judges progress over chunks of this many candidates")
    batch: int = Field(
        25, ge=1, description="pass 1 simulates a chunk in batches of this many, skipping candidates that "
        "duplicate a position kept by an earlier batch (speed only: the labels do not depend on it)")
    min_new_positions: int = Field(3, ge=1, description="a chunk finding fewer new positions is stale")
    stale_chunks: int = Field(
        2, ge=0, description="stop pass 1 after this many stale chunks in a row (0: try every candidate)"
    )
    min_positions: int = Field(
        10, ge=0, description="a scene with fewer positions is never stale, and once its candidates are "
        "tried draws `chunk` more at a time, up to max_candidates_factor × sampler.candidates in all (real "
        "Jacquard: 10th percentile 10 positions per scene, minimum 9); a scene whose whole first draw found "
        "no position draws no more (0: off)")
    max_candidates_factor: int = Field(
        4, ge=1, description="a thin scene draws at most this many × sampler.candidates candidates in all "
        "(1: no top-up)")
    top_up_dry_chunks: int = Field(
        0, ge=0, description="this many top-up chunks in a row without a new position end the top-up, "
        "a speed option for thin scenes: 2 halves their cost and their positions on real meshes "
        "(docs/trial.md; 0, the default: top up to min_positions or the cap)")
    skip_failed_regions: int = Field(
        3, ge=0, description="pass 1 does not simulate a candidate near which at least this many trials of "
        "earlier chunks failed and none succeeded (near: failed_region; 0: off; docs/trial.md)")
    failed_region: DedupConfig = Field(
        default_factory=lambda: DedupConfig(position_px=10.0, angle_deg=10.0, opening_px=15.0),
        description="how near an earlier trial counts for skip_failed_regions (px at 1024, scaled with "
        "the image)")
    robust_moves: tuple[tuple[float, float, float, float], ...] = Field(
        ROBUST_MOVES, description="robust labels: a success is written only if the same rectangle moved by "
        "each of these also succeeds: (px along the closing direction, px along the jaws, degrees, "
        "opening factor), px at 1024 px and scaled with the image (docs/trial.md; empty: off)")
    robust_moves_other_jaws: int = Field(
        1, ge=0, description="pass 2's jaw sizes are checked with the first this many robust_moves only")
    dedup_within: Literal["image", "object"] = Field(
        "image", description="in a scene of several objects, near-duplicates are removed in the image "
        "(image: two rectangles within `dedup` are one grasp whichever object they meet) or among the "
        "rectangles centred on the same object (object: the object under the centre, so a grasp beside "
        "another object's is kept); one object: the same either way")
    threads: int = Field(0, ge=0, description="mujoco.rollout threads (0: the calling thread only)")
