"""Annotation passes: skipping covered candidates saves trials without changing a single label."""

from __future__ import annotations

import numpy as np
import pytest

from jacquard.annotate.annotate import annotate_scene, grasp_pose
from jacquard.annotate.dedup import FailedRegions, deduplicate
from jacquard.annotate.sampler import draw_candidates
from jacquard.camera import jacquard_camera
from jacquard.config.annotate import AnnotationConfig, DedupConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.grasp import DepthView, Grasp
from jacquard.objects.source import prepare_object, resolve_objects
from jacquard.raycast import MeshRaycaster
from jacquard.scene import Scene
from jacquard.sim.settle import settle
from jacquard.sim.trial import SceneState, run_trials

RES = 256


@pytest.fixture(scope="module")
def box_scene():
    config = GenerateConfig()
    ref = resolve_objects("builtin:1", seed=0)[0]
    obj = prepare_object(ref, 1, config.objects)
    pose = settle(obj, 2, config.physics, config.settle).require().pose
    camera = jacquard_camera(RES)
    depth, mask = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces).render(
        camera, (pose.position, pose.quaternion))
    return obj, pose, camera, depth.astype(np.float32), mask, config


def _config(batch: int) -> AnnotationConfig:
    return AnnotationConfig(sampler=SamplerConfig(candidates=120), chunk=40, batch=batch,
                            min_new_positions=2, stale_chunks=2, min_positions=0,  # no top-up
                            robust_moves=(), skip_failed_regions=0)  # the skipping rule alone


def _positions_without_skipping(box_scene, config: AnnotationConfig) -> list[tuple]:
    """Pass 1 as first written: every candidate of a chunk simulated, then dedup over all successes."""
    obj, pose, camera, depth, mask, gen = box_scene
    candidates = draw_candidates(camera, depth, mask, config.sampler, np.random.default_rng(5))
    view = DepthView(camera, depth)
    located = [(g, p) for g in candidates if (p := grasp_pose(view, g, gen.trial)) is not None]
    good: list[Grasp] = []
    kept: list[Grasp] = []
    stale = 0
    for start in range(0, len(located), config.chunk):
        part = located[start : start + config.chunk]
        out = run_trials(SceneState(obj, pose), [p for _, p in part], physics=gen.physics,
                         gripper=gen.gripper, trial=gen.trial, jaw=0.02)
        good += [g for (g, _), r in zip(part, out, strict=True) if r.success]
        before = len(kept)
        kept = [good[i] for i in deduplicate(good, config.dedup, camera.width)]
        stale = stale + 1 if kept and len(kept) - before < config.min_new_positions else 0
        if stale >= config.stale_chunks:
            break
    return [g.as_tuple()[:4] for g in kept]


def _annotate(box_scene, batch: int):
    obj, pose, camera, depth, mask, gen = box_scene
    scene = Scene(obj, pose, camera, gen.physics, gen.gripper, gen.trial, given_depth=depth, given_mask=mask)
    return annotate_scene(scene, np.random.default_rng(5), _config(batch))


def test_skipping_covered_candidates_changes_the_cost_not_the_labels(box_scene) -> None:
    whole_chunks = _annotate(box_scene, batch=40)  # skips only across chunks
    small_batches = _annotate(box_scene, batch=4)
    assert small_batches.grasps == whole_chunks.grasps
    assert small_batches.pose_records() == whole_chunks.pose_records()
    assert whole_chunks.stats["positions"] >= 3
    # fewer simulated trials for the same labels, and the skipped ones are counted
    assert small_batches.stats["pass1_tried"] < whole_chunks.stats["pass1_tried"]
    assert small_batches.stats["pass1_skipped_duplicates"] > whole_chunks.stats["pass1_skipped_duplicates"]
    tried = small_batches.stats["pass1_tried"] + small_batches.stats["pass1_skipped_duplicates"]
    assert tried <= small_batches.stats["located"]

    first_jaw = [g.as_tuple()[:4] for g, j in
                 zip(small_batches.grasps, small_batches.jaws_m, strict=True) if j == 0.02]
    expected = _positions_without_skipping(box_scene, _config(batch=4))
    assert np.allclose(np.array(first_jaw), np.array(expected))


def test_a_scene_without_positions_is_never_stale(box_scene) -> None:
    """Pass 1 stops early only once the scene has positions: a scene whose first candidates all fail
    goes on to its first success (before, it stopped after ``stale_chunks`` chunks and was written
    off as having no grasp although it had one among its candidates)."""
    obj, pose, camera, depth, mask, gen = box_scene
    config = AnnotationConfig(sampler=SamplerConfig(candidates=120), chunk=1, batch=1,
                              min_new_positions=2, stale_chunks=1, min_positions=0)  # no top-up
    for seed in range(10, 60):  # a candidate order whose first candidate fails
        candidates = draw_candidates(camera, depth, mask, config.sampler, np.random.default_rng(seed))
        view = DepthView(camera, depth)
        located = [p for g in candidates if (p := grasp_pose(view, g, gen.trial)) is not None]
        outcomes = run_trials(SceneState(obj, pose), located, physics=gen.physics, gripper=gen.gripper,
                              trial=gen.trial, jaw=0.02)
        first = next(i for i, r in enumerate(outcomes) if r.success)
        if first > 0:  # the old rule gave up after the first chunk
            break
    assert first > 0
    scene = Scene(obj, pose, camera, gen.physics, gen.gripper, gen.trial, given_depth=depth, given_mask=mask)
    ann = annotate_scene(scene, np.random.default_rng(seed), config)
    assert ann.stats["pass1_tried"] == first + 1  # every candidate up to the first success …
    assert ann.stats["positions"] == 1  # … which is kept; its chunk is stale (1 < 2 new): stop


def test_robust_labels_succeed_again_moved_and_fragile_successes_are_not_written(box_scene) -> None:
    """With robust moves on, every written row succeeds again moved by each configured move (its
    jaw size's share of them); the first-pass successes that did not are counted as fragile and not
    written. Off, no robust trial runs."""
    from jacquard.annotate.annotate import moved

    obj, pose, camera, depth, mask, gen = box_scene
    scene = Scene(obj, pose, camera, gen.physics, gen.gripper, gen.trial, given_depth=depth, given_mask=mask)
    on = AnnotationConfig(sampler=SamplerConfig(candidates=150), min_positions=0,  # larger moves than
                          robust_moves=((4.0, 4.0, 8.0, 1.15), (-4.0, -4.0, -8.0, 0.85)),  # the default,
                          robust_moves_other_jaws=2)  # so that the box has fragile successes
    off = on.model_copy(update={"robust_moves": ()})
    robust = annotate_scene(scene, np.random.default_rng(3), on)
    plain = annotate_scene(scene, np.random.default_rng(3), off)
    assert plain.stats["robust_trials"] == 0 and robust.stats["robust_trials"] > 0
    assert robust.stats["pass1_fragile"] + robust.stats["pass2_fragile"] > 0
    assert 0 < len(robust.grasps) < len(plain.grasps)
    view = DepthView(camera, depth)
    scale = camera.width / 1024
    for row, jaw in zip(robust.grasps, robust.jaws_m, strict=True):
        n = len(on.robust_moves) if jaw == on.first_jaw_m else on.robust_moves_other_jaws
        poses = [grasp_pose(view, moved(row, m, scale), gen.trial) for m in on.robust_moves[:n]]
        results = run_trials(SceneState(obj, pose), poses, physics=gen.physics, gripper=gen.gripper,
                             trial=gen.trial, jaw=jaw)
        assert all(r.success for r in results)


def _robust_positions_checking_every_success(box_scene, config: AnnotationConfig
                                             ) -> tuple[list[tuple], int, int]:
    """Pass 1 with robust labels as first written: every success of a chunk checked with every move,
    then greedy dedup over the successes that held. Returns the positions, the checks' trials and how
    many successes held."""
    from jacquard.annotate.annotate import moved

    obj, pose, camera, depth, mask, gen = box_scene
    state = SceneState(obj, pose)
    candidates = draw_candidates(camera, depth, mask, config.sampler, np.random.default_rng(5))
    view = DepthView(camera, depth)
    located = [(g, p) for g in candidates if (p := grasp_pose(view, g, gen.trial)) is not None]
    held: list[Grasp] = []
    kept: list[Grasp] = []
    stale = checks = 0
    for start in range(0, len(located), config.chunk):
        part = located[start : start + config.chunk]
        out = run_trials(state, [p for _, p in part], physics=gen.physics, gripper=gen.gripper,
                         trial=gen.trial, jaw=0.02)
        for (g, _), r in zip(part, out, strict=True):
            if not r.success:
                continue
            poses = [grasp_pose(view, moved(g, m, camera.width / 1024), gen.trial)
                     for m in config.robust_moves]
            checks += len(poses)
            again = run_trials(state, [p for p in poses if p is not None], physics=gen.physics,
                               gripper=gen.gripper, trial=gen.trial, jaw=0.02)
            if None not in poses and all(a.success for a in again):
                held.append(g)
        before = len(kept)
        kept = [held[i] for i in deduplicate(held, config.dedup, camera.width)]
        stale = stale + 1 if kept and len(kept) - before < config.min_new_positions else 0
        if stale >= config.stale_chunks:
            break
    return [g.as_tuple()[:4] for g in kept], checks, len(held)


def test_robust_checks_only_for_successes_that_could_be_positions(box_scene) -> None:
    """A success that duplicates an earlier one of its batch that holds is not checked, and a success
    that fails a robust move is not tried with the next: fewer robust trials, the same labels as
    checking every success with every move."""
    obj, pose, camera, depth, mask, gen = box_scene
    scene = Scene(obj, pose, camera, gen.physics, gen.gripper, gen.trial, given_depth=depth, given_mask=mask)
    config = _config(batch=40).model_copy(update={
        "robust_moves": ((4.0, 4.0, 8.0, 1.15), (-4.0, -4.0, -8.0, 0.85)), "robust_moves_other_jaws": 0})
    ann = annotate_scene(scene, np.random.default_rng(5), config)
    first_jaw = [g.as_tuple()[:4] for g, j in zip(ann.grasps, ann.jaws_m, strict=True) if j == 0.02]
    expected, checks, held = _robust_positions_checking_every_success(box_scene, config)
    assert len(expected) >= 3 and ann.stats["pass1_fragile"] > 0
    assert held > len(expected)  # successes that hold but duplicate a position: checked before
    assert np.allclose(np.array(first_jaw), np.array(expected))
    # every trial went to a success that became a position or was found fragile
    moves = len(config.robust_moves)
    checked = ann.stats["positions"] + ann.stats["pass1_fragile"]
    assert ann.stats["robust_trials"] <= moves * checked < checks
    # the same labels whatever the batch size (the skipping rule and the lazy checks together)
    small = annotate_scene(scene, np.random.default_rng(5), config.model_copy(update={"batch": 4}))
    assert small.grasps == ann.grasps and small.pose_records() == ann.pose_records()


def test_failed_regions_are_where_trials_failed_and_none_succeeded() -> None:
    region = DedupConfig(position_px=10, angle_deg=10, opening_px=15)
    regions = FailedRegions(3, region, image_width=1024)
    grasp = Grasp(100, 100, 0, 40, 20)
    for dx in (0, 3, 6):
        regions.record(Grasp(100 + dx, 100, 2, 45, 20), success=False)
    assert regions.hopeless(grasp)
    assert not regions.hopeless(Grasp(100, 100, 30, 40, 20))  # turned: another region
    assert not regions.hopeless(Grasp(100, 100, 0, 70, 20))  # opened wider: another region
    assert not regions.hopeless(Grasp(112, 100, 0, 40, 20))  # two of the three failures are near
    assert not FailedRegions(3, region, image_width=512).hopeless(Grasp(50, 50, 0, 20, 10))  # scaled
    regions.record(Grasp(104, 102, -3, 38, 20), success=True)
    assert not regions.hopeless(grasp)  # something holds there
    off = FailedRegions(0, region)
    for _ in range(5):
        off.record(grasp, success=False)
    assert not off.hopeless(grasp)


def _skipping(batch: int, skip: int) -> AnnotationConfig:
    # a wide region so that the box at 256 px has failed regions within 120 candidates
    return AnnotationConfig(sampler=SamplerConfig(candidates=120), chunk=40, batch=batch,
                            min_new_positions=2, stale_chunks=0, min_positions=0, robust_moves=(),
                            skip_failed_regions=skip,
                            failed_region=DedupConfig(position_px=80, angle_deg=30, opening_px=80))


@pytest.fixture(scope="module")
def lumps_scene() -> Scene:
    """The built-in whose pass 1 fails most often (a third of its trials)."""
    config = GenerateConfig()
    obj = prepare_object(resolve_objects("builtin:6", seed=0)[5], 1, config.objects)
    assert "lumps" in obj.name
    pose = settle(obj, 2, config.physics, config.settle).require().pose
    camera = jacquard_camera(RES)
    depth, mask = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces).render(
        camera, (pose.position, pose.quaternion))
    return Scene(obj, pose, camera, config.physics, config.gripper, config.trial,
                 given_depth=depth.astype(np.float32), given_mask=mask)


def test_failed_regions_are_not_simulated_and_the_labels_do_not_depend_on_batch(lumps_scene) -> None:
    def run(config: AnnotationConfig):
        return annotate_scene(lumps_scene, np.random.default_rng(5), config)

    every = run(_skipping(40, skip=0))
    whole, small = run(_skipping(40, skip=2)), run(_skipping(4, skip=2))
    assert every.stats["pass1_skipped_failed_regions"] == 0
    s = whole.stats
    assert s["pass1_skipped_failed_regions"] > 0
    assert s["pass1_tried"] + s["pass1_skipped_failed_regions"] + s["pass1_skipped_duplicates"] \
        + s["pass1_without_pose"] == s["located"]
    assert s["pass1_tried"] < every.stats["pass1_tried"]
    # only earlier chunks decide what is skipped: the first chunk is tried as without the rule
    assert every.stats["pass1_new_positions_by_chunk"][0] == s["pass1_new_positions_by_chunk"][0]
    assert small.grasps == whole.grasps and small.pose_records() == whole.pose_records()
    assert s["positions"] >= 1
