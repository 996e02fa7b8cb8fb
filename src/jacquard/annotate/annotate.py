"""Label one scene as the paper does: candidates → 2 cm trials → dedup → the other jaw sizes.

Self-consistency is by construction: every trial starts from exactly what SGT will later read — the
rectangle as written (5 decimals), the depth image as written (float32), the same
``trial_pose`` and the object at its recorded pose — so a grasp written as good succeeds again
when SGT re-simulates it.

In a scene of several objects a success is a trial that lifted, carried and dropped exactly one
of them; each written row records which (``Annotation.objects``), and a success counts again (its
robust moves, its other jaw sizes) only when it lifts that same object. Candidates are drawn over
the union of the objects, each written opening follows the width of the object under its centre
(``OpeningLaw.clutter_width``), and dedup is in the image as for one object (two grasps a few
pixels and degrees apart are one grasp, whichever object they meet) unless
``AnnotationConfig.dedup_within`` is ``"object"`` (among the grasps centred on the same object).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from jacquard.annotate.dedup import FailedRegions, KeptGrasps, KeptGraspsByObject
from jacquard.annotate.openings import objects_under
from jacquard.annotate.sampler import draw_candidates
from jacquard.camera import Camera
from jacquard.config.annotate import AnnotationConfig
from jacquard.config.sim import TrialConfig
from jacquard.grasp import DepthView, Grasp, GraspPose, trial_pose
from jacquard.scene import Scene
from jacquard.sim.trial import run_trials


@dataclass
class Annotation:
    """Rows in Jacquard order (per position: the first-pass jaw, then the other successful sizes)."""

    grasps: list[Grasp]
    poses: list[GraspPose]
    jaws_m: list[float]
    stats: dict[str, Any] = field(default_factory=dict)
    objects: list[int | None] = field(default_factory=list)  # per row: the object lifted (index), or None

    def pose_records(self) -> list[dict[str, Any]]:
        """Per row: its 3D pose and jaw size, and in a scene of several objects the id of the object
        it lifted (``object``: index + 1, as in ``_instances.png``)."""
        lifted = self.objects or [None] * len(self.poses)
        return [{**p.to_dict(), "jaw_size": j, **({} if o is None else {"object": o + 1})}
                for p, j, o in zip(self.poses, self.jaws_m, lifted, strict=True)]


def grasp_pose(view: DepthView, grasp: Grasp, trial: TrialConfig) -> GraspPose | None:
    """The 3D pose SGT will compute for this rectangle, or None where it has none (no depth)."""
    try:
        return trial_pose(view, grasp, trial)
    except ValueError:
        return None


def jaw_pixels(camera: Camera, pose: GraspPose, jaw_m: float) -> float:
    """Rectangle height (px) of a jaw size at this pose: the projected jaw axis, 5 decimals."""
    return round(replace(pose, jaw=jaw_m).to_image(camera).jaw, 5)


def moved(row: Grasp, move: tuple[float, float, float, float], scale: float) -> Grasp:
    """``row`` moved by one robust move: (px along its closing direction, px along its jaws, degrees,
    opening factor), pixels × ``scale``."""
    along, across, turn, factor = move
    shift = (row.closing_direction * along + row.jaw_direction * across) * scale
    return replace(row, x=row.x + float(shift[0]), y=row.y + float(shift[1]), theta=row.theta + turn,
                   opening=row.opening * factor)


def top_up_sizes(config: AnnotationConfig) -> list[int]:
    """The draws a thin scene may add after its first one: ``chunk`` candidates each, up to
    ``max_candidates_factor`` × ``sampler.candidates`` in all (none where ``min_positions`` is 0)."""
    if not config.min_positions:
        return []
    extra = (config.max_candidates_factor - 1) * config.sampler.candidates
    return [min(config.chunk, extra - n) for n in range(0, extra, config.chunk)]


def dedup_for(config: AnnotationConfig, image_width: int, instances: np.ndarray | None
              ) -> KeptGrasps | KeptGraspsByObject:
    """Pass 1's dedup: in the image, or (``dedup_within="object"``, several objects) among the grasps
    centred on the same object of ``instances`` (0, between objects, is one more key)."""
    if instances is None or config.dedup_within == "image":
        return KeptGrasps(config.dedup, image_width)
    return KeptGraspsByObject(config.dedup, image_width,
                              lambda g: int(objects_under(instances, [g.x, g.y])[0]))


class SceneCandidates:
    """A scene's candidates in trial order: the first draw, then top-up draws.

    ``draw(n)`` draws ``n`` candidates from the scene's one rng stream, so the same seed gives the
    same candidates, and a scene that never tops up draws exactly what it drew before top-ups
    existed; only candidates ``on_surface`` (their centre on valid depth) are kept. Their poses are
    computed when they are tried: most are skipped as duplicates or never reached.
    """

    def __init__(self, draw: Callable[[int], list[Grasp]], on_surface: Callable[[Grasp], bool],
                 config: AnnotationConfig) -> None:
        self._draw_n, self._on_surface = draw, on_surface
        self._sizes = top_up_sizes(config)
        self.drawn = self.top_up_candidates = self.top_ups = 0
        self.located: list[Grasp] = []
        self._draw(config.sampler.candidates)

    def _draw(self, n: int) -> int:
        grasps = self._draw_n(n)
        self.drawn += len(grasps)
        self.located += [g for g in grasps if self._on_surface(g)]
        return len(grasps)

    def top_up(self) -> bool:
        """Draw the next top-up chunk; False (nothing drawn) once the cap is reached."""
        if self.top_ups >= len(self._sizes):
            return False
        self.top_up_candidates += self._draw(self._sizes[self.top_ups])
        self.top_ups += 1
        return True


def clutter_stats(count: int, positions: list[int | None], rows: list[int | None],
                  pass2_other_object: int) -> dict[str, Any]:
    """A cluttered scene's labels per object (by index): positions, rows, and the pass-2 successes
    that lifted another object than their position's (not written)."""
    return {"positions_by_object": [positions.count(i) for i in range(count)],
            "rows_by_object": [rows.count(i) for i in range(count)],
            "pass2_other_object": pass2_other_object}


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

    instances = scene.instances if scene.cluttered else None  # openings (and dedup) per object

    def draw(n: int) -> list[Grasp]:
        sampler = config.sampler.model_copy(update={"candidates": n})
        return draw_candidates(camera, depth, mask, sampler, rng, instances)

    view = DepthView(camera, depth)

    def row_and_pose(row: Grasp, jaw_m: float, pose: GraspPose) -> tuple[Grasp, GraspPose] | None:
        """The row written for a jaw size at ``pose`` (its height there) and the pose SGT computes
        from that very row, which is what the trial tries (the grasp plane can depend on the
        rectangle's height: ``TrialConfig.grasp_height``)."""
        written = replace(row, jaw=jaw_pixels(camera, pose, jaw_m))
        tried = grasp_pose(view, written, trial)
        return None if tried is None else (written, tried)

    def locate(g: Grasp) -> tuple[Grasp, GraspPose] | None:
        p = grasp_pose(view, g, trial)
        return None if p is None else row_and_pose(g, first, p)

    scale = camera.width / 1024.0

    def robust(found: list[tuple[Grasp, GraspPose]], lifted: list[int | None], jaw: float | None,
               moves: int) -> list[bool]:
        """Which successes succeed again, lifting the same object (``lifted``), moved by each of the
        first ``moves`` robust moves (a move without a pose fails). One batch of trials per move, and
        a success that failed a move is not tried with the next: the answer is the same, at fewer
        trials."""
        nonlocal robust_trials
        ok = [True] * len(found)
        for move in config.robust_moves[:moves]:
            tried: list[tuple[int, GraspPose]] = []
            for i, (row, pose) in enumerate(found):
                if not ok[i]:
                    continue
                p = grasp_pose(view, moved(row, move, scale), trial)
                if p is None:
                    ok[i] = False
                else:
                    tried.append((i, replace(p, jaw=pose.jaw)))
            out = run_trials(state, [p for _, p in tried], physics=physics, gripper=gripper,
                             trial=trial, jaw=jaw, nthread=config.threads) if tried else []
            for (i, _), r in zip(tried, out, strict=True):
                ok[i] = r.success and r.lifted == lifted[i]
            robust_trials += len(tried)
        return ok

    def robust_positions(batch: list[tuple[Grasp, GraspPose]], lifted: list[int | None],
                         new: list[int]) -> dict[int, bool]:
        """Which of a batch's new successes (indices into ``batch``, in order) hold, decided only for
        those that could become a position: a success covered by an earlier one of the batch that
        holds is dropped by dedup whatever its own check says, so it is not checked. Checks the
        successes that greedy dedup would keep if every unchecked one held, until those are all
        checked; the positions kept are those of checking every success (dropping a success that
        greedy dedup does not keep changes nothing after it)."""
        holds: dict[int, bool] = {}
        while True:
            would_keep = kept_grasps.copy()
            unchecked = [k for k in new if holds.get(k, True) and would_keep.add(batch[k][0])
                         and k not in holds]
            if not unchecked:
                return holds
            holds.update(zip(unchecked, robust([batch[k] for k in unchecked], [lifted[k] for k in unchecked],
                                               first, len(config.robust_moves)), strict=True))

    robust_trials = 0
    candidates = SceneCandidates(draw, view.has_surface, config)
    located = candidates.located  # grows in place with each top-up
    # Pass 1: candidates with the first jaw size, chunk by chunk until no new position turns up.
    # Greedy dedup in input order makes the positions of a prefix a prefix of the positions, so
    # stopping early changes only how many positions are found, never which ones come first. For
    # the same reason a candidate that duplicates a position already kept can never become one:
    # it is skipped unsimulated (this changes no label, only the cost), batch by batch.
    # A thin scene (fewer than min_positions) is never stale: it tries all its candidates, then
    # draws top-up chunks appended to them, one pass-1 chunk each. Appending keeps the prefix rule,
    # and a scene that reaches min_positions stops exactly where it stopped without top-ups; a
    # top-up may also end after top_up_dry_chunks top-up chunks in a row without a new position.
    # Where trials of earlier chunks failed (at least skip_failed_regions near a candidate, none of
    # them a success) the candidate is not simulated: the regions where nothing holds are most of
    # pass 1's cost on real meshes. Only earlier chunks count, so the labels do not depend on batch.
    results: list = []
    kept_grasps = dedup_for(config, camera.width, instances)
    failed_regions = FailedRegions(config.skip_failed_regions, config.failed_region, camera.width)
    kept: list[tuple[Grasp, GraspPose]] = []
    kept_objects: list[int | None] = []  # the object each kept position lifted
    successes = skipped = in_failed_regions = stale = start = fragile = unlocated = 0
    dry_top_ups = 0
    new_by_chunk: list[int] = []
    while True:
        if start >= len(located):
            # A scene whose whole first draw found nothing is taken as ungraspable: no top-up.
            ended = bool(config.top_up_dry_chunks) and dry_top_ups >= config.top_up_dry_chunks
            if not kept or len(kept) >= config.min_positions or ended or not candidates.top_up():
                break
            continue
        chunk = located[start : start + config.chunk]
        start += len(chunk)
        from_top_up = candidates.top_ups > 0
        before = len(kept)
        simulated: list[tuple[Grasp, bool]] = []  # this chunk's, recorded for the next chunks
        for b in range(0, len(chunk), config.batch):
            part = chunk[b : b + config.batch]
            fresh = [g for g in part if not kept_grasps.covers(g)]
            skipped += len(part) - len(fresh)
            hopeful = [g for g in fresh if not failed_regions.hopeless(g)]
            in_failed_regions += len(fresh) - len(hopeful)
            batch = [found for g in hopeful if (found := locate(g)) is not None]
            unlocated += len(hopeful) - len(batch)
            out = run_trials(state, [p for _, p in batch], physics=physics, gripper=gripper,
                             trial=trial, jaw=first, nthread=config.threads) if batch else []
            results += out
            # Robust labels: the batch's new successes that could become positions are tried again,
            # moved (each on its own, so the positions kept still depend only on the candidates
            # before them; a success that another one of the batch covers is never checked).
            new = [k for k, ((g, _), r) in enumerate(zip(batch, out, strict=True))
                   if r.success and not kept_grasps.covers(g)]
            holds = robust_positions(batch, [r.lifted for r in out], new)
            for k, ((g, p), r) in enumerate(zip(batch, out, strict=True)):
                successes += r.success
                if r.steps > 0:
                    simulated.append((g, r.success))
                fragile += not holds.get(k, True)
                # Near-duplicates go before pass 2, so they cost no more trials.
                if holds.get(k, False) and kept_grasps.add(g):
                    kept.append((g, p))
                    kept_objects.append(r.lifted)
        for g, success in simulated:
            failed_regions.record(g, success)
        new_by_chunk.append(len(kept) - before)
        if from_top_up:
            dry_top_ups = dry_top_ups + 1 if len(kept) == before else 0
        # A scene is stale only once it has positions: one without any gets every candidate before
        # it is declared to have none (a hard object's first success may come late).
        stale = stale + 1 if kept and len(kept) - before < config.min_new_positions else 0
        if config.stale_chunks and stale >= config.stale_chunks and len(kept) >= config.min_positions:
            break
    reasons: dict[str, int] = {}
    for r in results:
        reasons[r.reason.value] = reasons.get(r.reason.value, 0) + 1

    # Pass 2: each kept position with every other jaw size.
    others = [s for s in sizes if s != first]
    tries = [(i, s, found) for i in range(len(kept)) for s in others
             if (found := row_and_pose(kept[i][0], s, kept[i][1])) is not None]
    results2 = run_trials(state, [p for _, _, (_, p) in tries], physics=physics, gripper=gripper,
                          trial=trial, nthread=config.threads) if tries else []
    won = [(i, s, found) for (i, s, found), r in zip(tries, results2, strict=True)
           if r.success and r.lifted == kept_objects[i]]
    holds2 = robust([found for _, _, found in won], [kept_objects[i] for i, _, _ in won], None,
                    config.robust_moves_other_jaws)
    extra: dict[int, list[tuple[float, Grasp, GraspPose]]] = {}
    for (i, s, (g, p)), ok in zip(won, holds2, strict=True):
        if ok:
            extra.setdefault(i, []).append((s, g, p))

    rows: list[Grasp] = []
    poses: list[GraspPose] = []
    jaws: list[float] = []
    objects: list[int | None] = []
    for i, (g, p) in enumerate(kept):
        for s, row, pose in [(first, g, p), *extra.get(i, [])]:
            rows.append(row)
            poses.append(replace(pose, jaw=s))
            jaws.append(s)
            objects.append(kept_objects[i])
    stats = {
        "candidates": candidates.drawn,  # all drawn, the top-ups included
        "top_up_chunks": candidates.top_ups,
        "top_up_candidates": candidates.top_up_candidates,
        "located": len(located),
        "pass1_tried": len(results),
        "pass1_skipped_duplicates": skipped,
        "pass1_skipped_failed_regions": in_failed_regions,
        "pass1_without_pose": unlocated,
        "pass1_outcomes": dict(sorted(reasons.items())),
        "pass1_successes": successes,
        "positions": len(kept),
        "pass1_new_positions_by_chunk": new_by_chunk,
        "pass2_trials": len(tries),
        "pass2_successes": sum(r.success for r in results2),
        **(clutter_stats(len(scene.objects), kept_objects, objects,
                         sum(r.success for r in results2) - len(won)) if scene.cluttered else {}),
        "robust_trials": robust_trials,
        "pass1_fragile": fragile,
        "pass2_fragile": len(won) - sum(holds2),
        "rows": len(rows),
        "simulated_trials": sum(r.steps > 0 for r in results) + sum(r.steps > 0 for r in results2),
    }
    return Annotation(rows, poses, jaws, stats, objects)
