"""Label one scene as the paper does: candidates → 2 cm trials → dedup → the other jaw sizes.

Self-consistency is by construction: every trial starts from exactly what SGT will later read — the
rectangle as written (5 decimals), the depth image as written (float32), the same
``Grasp.to_3d`` and the object at its recorded pose — so a grasp written as good succeeds again
when SGT re-simulates it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from jacquard.annotate.dedup import KeptGrasps
from jacquard.annotate.sampler import draw_candidates
from jacquard.camera import Camera
from jacquard.config import (
    AnnotationConfig,
)
from jacquard.grasp import Grasp, GraspPose
from jacquard.scene import Scene
from jacquard.sim.trial import run_trials


@dataclass
class Annotation:
    """Rows in Jacquard order (per position: the first-pass jaw, then the other successful sizes)."""

    grasps: list[Grasp]
    poses: list[GraspPose]
    jaws_m: list[float]
    stats: dict[str, Any] = field(default_factory=dict)

    def pose_records(self) -> list[dict[str, Any]]:
        return [{**p.to_dict(), "jaw_size": j} for p, j in zip(self.poses, self.jaws_m, strict=True)]


def grasp_pose(camera: Camera, depth: np.ndarray, grasp: Grasp) -> GraspPose | None:
    """The 3D pose SGT will compute for this rectangle, or None where it has none (no depth)."""
    try:
        return grasp.to_3d(camera, depth)
    except ValueError:
        return None


def jaw_pixels(camera: Camera, pose: GraspPose, jaw_m: float) -> float:
    """Rectangle height (px) of a jaw size at this pose: the projected jaw axis, 5 decimals."""
    return round(replace(pose, jaw=jaw_m).to_image(camera).jaw, 5)


def annotate_scene(scene: Scene, rng: np.random.Generator,
                   config: AnnotationConfig | None = None) -> Annotation:
    """Successful grasps of one settled scene, tried in its own simulation (physics, gripper, trial),
    on its depth image as written (float32)."""
    config = config or AnnotationConfig()
    camera, depth, mask = scene.camera, np.asarray(scene.depth, dtype=np.float32), scene.mask
    physics, gripper, trial = scene.physics, scene.gripper, scene.trial
    state = scene.state
    sizes = sorted(gripper.jaw_sizes)
    first = min(sizes, key=lambda s: abs(s - config.first_jaw_m))

    candidates = draw_candidates(camera, depth, mask, config.sampler, rng)
    located = [(g, p) for g in candidates if (p := grasp_pose(camera, depth, g)) is not None]
    # Pass 1: candidates with the first jaw size, chunk by chunk until no new position turns up.
    # Greedy dedup in input order makes the positions of a prefix a prefix of the positions, so
    # stopping early changes only how many positions are found, never which ones come first. For
    # the same reason a candidate that duplicates a position already kept can never become one:
    # it is skipped unsimulated (this changes no label, only the cost), batch by batch.
    results: list = []
    kept_grasps = KeptGrasps(config.dedup, camera.width)
    kept: list[tuple[Grasp, GraspPose]] = []
    successes = skipped = stale = 0
    for start in range(0, len(located), config.chunk):
        chunk = located[start : start + config.chunk]
        before = len(kept)
        for b in range(0, len(chunk), config.batch):
            part = chunk[b : b + config.batch]
            batch = [(g, p) for g, p in part if not kept_grasps.covers(g)]
            skipped += len(part) - len(batch)
            out = run_trials(state, [p for _, p in batch], physics=physics, gripper=gripper,
                             trial=trial, jaw=first, nthread=config.threads) if batch else []
            results += out
            for (g, p), r in zip(batch, out, strict=True):
                successes += r.success
                # Near-duplicates go before pass 2, so they cost no more trials.
                if r.success and kept_grasps.add(g):
                    kept.append((g, p))
        # A scene is stale only once it has positions: one without any gets every candidate before
        # it is declared to have none (a hard object's first success may come late).
        stale = stale + 1 if kept and len(kept) - before < config.min_new_positions else 0
        if config.stale_chunks and stale >= config.stale_chunks:
            break
    reasons: dict[str, int] = {}
    for r in results:
        reasons[r.reason.value] = reasons.get(r.reason.value, 0) + 1

    # Pass 2: each kept position with every other jaw size.
    others = [s for s in sizes if s != first]
    tries = [(i, s) for i in range(len(kept)) for s in others]
    results2 = run_trials(state, [replace(kept[i][1], jaw=s) for i, s in tries], physics=physics,
                          gripper=gripper, trial=trial, nthread=config.threads) if tries else []
    extra: dict[int, list[float]] = {}
    for (i, s), r in zip(tries, results2, strict=True):
        if r.success:
            extra.setdefault(i, []).append(s)

    rows: list[Grasp] = []
    poses: list[GraspPose] = []
    jaws: list[float] = []
    for i, (g, p) in enumerate(kept):
        for s in [first, *extra.get(i, [])]:
            rows.append(replace(g, jaw=jaw_pixels(camera, p, s)))
            poses.append(replace(p, jaw=s))
            jaws.append(s)
    stats = {
        "candidates": len(candidates),
        "located": len(located),
        "pass1_tried": len(results),
        "pass1_skipped_duplicates": skipped,
        "pass1_outcomes": dict(sorted(reasons.items())),
        "pass1_successes": successes,
        "positions": len(kept),
        "pass2_trials": len(tries),
        "pass2_successes": sum(r.success for r in results2),
        "rows": len(rows),
        "simulated_trials": sum(r.steps > 0 for r in results) + sum(r.steps > 0 for r in results2),
    }
    return Annotation(rows, poses, jaws, stats)
