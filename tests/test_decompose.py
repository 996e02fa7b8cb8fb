"""Convex decomposition: exact shortcuts, CoACD in a subprocess, the on-disk cache, fallbacks."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from jacquard.config.objects import CoacdParams, DecompositionConfig
from jacquard.objects import ObjectConfig, decompose_mesh, prepare_object, resolve_objects
from jacquard.objects import decompose as decompose_module
from jacquard.objects.decompose import DecompositionTimeout, clean_hulls, default_cache_dir, is_convex

# Tiny CoACD settings: an L of two boxes decomposes in ~0.1 s plus ~0.3 s of interpreter start.
FAST = CoacdParams(resolution=500, mcts_iterations=30, mcts_nodes=10, preprocess_resolution=20)
COARSE = CoacdParams(threshold=0.2, resolution=300, mcts_iterations=10, mcts_nodes=5, mcts_max_depth=2)
TINY_LIMIT = 0.01  # no CoACD child even starts in 10 ms


@pytest.fixture(scope="module")
def l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box((1.0, 0.2, 0.2))
    b = trimesh.creation.box((0.2, 0.2, 1.0))
    b.apply_translation((0.4, 0.0, 0.5))
    return trimesh.boolean.union([a, b], engine="manifold")


@pytest.fixture(scope="module")
def decomposed(l_shape: trimesh.Trimesh, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    """One real CoACD run shared by the tests below (it is the only slow-ish step)."""
    cache = tmp_path_factory.mktemp("hulls")
    return cache, decompose_mesh(l_shape, FAST, cache_dir=cache, time_limit_s=60, name="l.obj")


class _Counter:
    """Wraps the CoACD runner to count how often it is reached."""

    def __init__(self, inner: object) -> None:
        self.inner, self.calls = inner, 0

    def __call__(self, *args: object, **kwargs: object) -> object:
        self.calls += 1
        self.args = (args, kwargs)
        return self.inner(*args, **kwargs)  # type: ignore[operator]


@pytest.fixture
def counter(monkeypatch: pytest.MonkeyPatch) -> _Counter:
    c = _Counter(decompose_module._run_coacd)
    monkeypatch.setattr(decompose_module, "_run_coacd", c)
    return c


def test_convex_mesh_stays_one_hull_without_coacd(tmp_path: Path, counter: _Counter) -> None:
    for mesh in [
        trimesh.creation.box((1, 2, 3)),
        trimesh.creation.icosphere(3),
        trimesh.creation.cylinder(1, 2),
    ]:
        result = decompose_mesh(mesh, cache_dir=tmp_path)
        assert result.method == "convex"
        assert len(result.hulls) == 1
        assert ConvexHull(result.hulls[0]).volume == pytest.approx(mesh.volume)
    assert counter.calls == 0
    assert not any(tmp_path.iterdir())


def test_convexity_detection(l_shape: trimesh.Trimesh) -> None:
    assert not is_convex(l_shape)
    box = trimesh.creation.box((1, 1, 1)).subdivide().subdivide()
    assert is_convex(trimesh.Trimesh(box.vertices, box.faces[1:]))  # a small crack: still convex
    tray = trimesh.creation.box((1, 1, 0.2))
    top = tray.face_normals[:, 2] > 0.5
    assert not is_convex(trimesh.Trimesh(tray.vertices, tray.faces[~top]))  # an open tray is not


def test_coacd_hulls_are_convex_and_cover_the_mesh(l_shape: trimesh.Trimesh, decomposed: tuple) -> None:
    _, result = decomposed
    assert result.method == "coacd"
    assert len(result.hulls) >= 2
    volumes = []
    for hull in result.hulls:
        q = ConvexHull(hull)
        assert q.volume > 0 and len(q.vertices) == len(hull)
        volumes.append(q.volume)
    assert 0.9 * l_shape.volume <= sum(volumes) <= 1.3 * l_shape.volume


def test_cache_hit_is_identical_fast_and_skips_coacd(
    l_shape: trimesh.Trimesh, decomposed: tuple, counter: _Counter
) -> None:
    cache, first = decomposed
    start = time.perf_counter()
    again = decompose_mesh(l_shape, FAST, cache_dir=cache, time_limit_s=60)
    elapsed = time.perf_counter() - start
    assert counter.calls == 0
    assert again.cached and not first.cached
    assert again.method == first.method == "coacd"
    assert again.record() == first.record()  # what scene.json stores does not say "cache"
    assert len(again.hulls) == len(first.hulls)
    assert all(np.array_equal(a, b) for a, b in zip(again.hulls, first.hulls, strict=True))
    assert elapsed < 0.5  # milliseconds in practice; loose for a loaded machine
    assert not list(cache.glob("*.tmp"))  # written atomically, nothing left behind


def test_cache_key_includes_the_parameters(
    l_shape: trimesh.Trimesh, decomposed: tuple, counter: _Counter
) -> None:
    cache, _ = decomposed
    other = FAST.model_copy(update={"threshold": 0.2})
    result = decompose_mesh(l_shape, other, cache_dir=cache, time_limit_s=60)
    assert counter.calls == 1 and result.method == "coacd" and not result.cached


def test_corrupt_cache_entry_is_recomputed(
    l_shape: trimesh.Trimesh, tmp_path: Path, counter: _Counter
) -> None:
    entry = tmp_path / f"{decompose_module.cache_key(l_shape, FAST)}.npz"
    entry.write_bytes(b"not an npz")
    result = decompose_mesh(l_shape, FAST, cache_dir=tmp_path, time_limit_s=60)
    assert counter.calls == 1 and result.method == "coacd" and not result.cached
    assert decompose_mesh(l_shape, FAST, cache_dir=tmp_path).cached


def test_time_limit_is_a_retryable_timeout_never_a_fallback(
    l_shape: trimesh.Trimesh, tmp_path: Path, counter: _Counter
) -> None:
    """Past its limit CoACD raises DecompositionTimeout: no coarser hulls, nothing remembered, retried."""
    config = DecompositionConfig(coacd=FAST, time_limit_s=TINY_LIMIT, coarse=COARSE, coarse_time_limit_s=60)
    start = time.perf_counter()
    with pytest.raises(DecompositionTimeout, match=r"l\.obj: coacd ran past its 0\.01 s time limit") as info:
        decompose_mesh(l_shape, config, cache_dir=tmp_path, name="l.obj")
    assert time.perf_counter() - start < 10
    assert (info.value.stage, info.value.limit_s) == ("coacd", TINY_LIMIT)
    assert counter.calls == 1  # the coarse stage was not tried: the clock does not pick the hulls
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no marker, no cache entry

    with pytest.raises(DecompositionTimeout):
        decompose_mesh(l_shape, config, cache_dir=tmp_path, name="l.obj")
    assert counter.calls == 2  # the same limit tries the stage again: nothing remembers the clock

    longer = decompose_mesh(l_shape, config.model_copy(update={"time_limit_s": 60}), cache_dir=tmp_path)
    assert counter.calls == 3
    assert longer.method == "coacd" and longer.fallback_reason is None


def test_final_fallback_is_the_hull_of_each_body(
    l_shape: trimesh.Trimesh, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both CoACD stages failing: one hull per connected body, never an error."""
    monkeypatch.setattr(decompose_module, "_CHILD", "import sys; sys.exit('boom')")
    box = trimesh.creation.box((0.2, 0.2, 0.2)).apply_translation((-1.0, 0.0, 0.0))
    mesh = trimesh.util.concatenate([l_shape, box])
    config = DecompositionConfig(coacd=FAST, coarse=COARSE)
    result = decompose_mesh(mesh, config, cache_dir=tmp_path, name="two.obj")
    assert result.method == "hull-per-body"
    assert result.fallback_reason == "coacd failed (exit 1); coacd-coarse failed (exit 1)"
    volumes = sorted(ConvexHull(h).volume for h in result.hulls)
    assert volumes == pytest.approx(sorted([box.volume, l_shape.convex_hull.volume]))
    assert decompose_mesh(mesh, config, cache_dir=tmp_path).record() == result.record()
    none = DecompositionConfig(coacd=FAST, coarse=None)
    only = decompose_mesh(l_shape, none, cache_dir=tmp_path / "other")
    assert only.method == "hull-per-body" and only.fallback_reason == "coacd failed (exit 1)"


def test_failing_child_falls_back(
    l_shape: trimesh.Trimesh,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    caplog: pytest.LogCaptureFixture,
) -> None:
    monkeypatch.setattr(decompose_module, "_CHILD", "import sys; sys.exit('boom')")
    result = decompose_mesh(l_shape, cache_dir=tmp_path, name="l.obj")
    assert result.method == "hull-per-body"
    assert result.fallback_reason == "coacd failed (exit 1); coacd-coarse failed (exit 1)"
    assert "boom" in caplog.text and "l.obj" in caplog.text


def test_mesh_of_convex_bodies_needs_no_coacd(tmp_path: Path, counter: _Counter) -> None:
    a = trimesh.creation.box((1.0, 0.2, 0.2))
    b = trimesh.creation.icosphere(2, radius=0.3).apply_translation((0.0, 0.0, 0.6))
    c = trimesh.creation.box((0.2, 0.2, 0.6)).apply_translation((0.45, 0.0, 0.3))  # overlaps a
    result = decompose_mesh(trimesh.util.concatenate([a, b, c]), cache_dir=tmp_path)
    assert result.method == "convex-bodies" and len(result.hulls) == 3
    assert sorted(ConvexHull(h).volume for h in result.hulls) == pytest.approx(
        sorted([a.volume, b.volume, c.volume]))
    assert counter.calls == 0


def test_bodies_are_decomposed_one_by_one(
    l_shape: trimesh.Trimesh, tmp_path: Path, counter: _Counter
) -> None:
    """A convex body keeps its exact hull, a non-convex one goes to CoACD alone, a stray triangle goes."""
    box = trimesh.creation.box((0.2, 0.2, 0.2)).apply_translation((-1.0, 0.0, 0.0))
    stray = trimesh.Trimesh([[2, 0, 0], [2.01, 0, 0], [2, 0.01, 0]], [[0, 1, 2]])
    mesh = trimesh.util.concatenate([l_shape, box, stray])
    result = decompose_mesh(mesh, FAST, cache_dir=tmp_path)
    assert result.method == "coacd" and counter.calls == 1
    (meshes, _, _), _ = counter.args
    assert len(meshes) == 1 and len(meshes[0][1]) == len(l_shape.faces)  # only the L reached CoACD
    volumes = [ConvexHull(h).volume for h in result.hulls]
    assert any(v == pytest.approx(box.volume) for v in volumes)
    assert max(np.max(h[:, 0]) for h in result.hulls) < 1.0  # nothing of the stray triangle


def test_large_mesh_is_simplified_for_coacd_only(
    l_shape: trimesh.Trimesh, tmp_path: Path, counter: _Counter
) -> None:
    dense = l_shape.subdivide().subdivide()  # same shape, 16x the faces
    path = tmp_path / "dense.obj"
    dense.export(path)
    (ref,) = resolve_objects(path)
    faces = len(load_faces(path))
    config = ObjectConfig(cache_dir=tmp_path / "cache", decomposition=DecompositionConfig(
        coacd=FAST, simplify_above_faces=faces - 1, simplify_to_faces=200))
    obj = prepare_object(ref, longest_side=0.2, config=config)
    record = obj.extra["decomposition"]
    assert record["method"] == "coacd" and record["faces"] == faces
    assert 100 <= record["simplified_faces"] <= 200 < faces
    assert len(obj.mesh_faces) == faces  # the visual / ray-cast mesh keeps every face
    again = prepare_object(ref, longest_side=0.3, config=config)
    assert again.extra["decomposition"] == record and counter.calls == 1
    plain = ObjectConfig(cache_dir=tmp_path / "cache", decomposition=DecompositionConfig(coacd=FAST))
    whole = prepare_object(ref, longest_side=0.2, config=plain)
    assert "simplified_faces" not in whole.extra["decomposition"]


def load_faces(path: Path) -> np.ndarray:
    from jacquard.objects import load_mesh

    return load_mesh(path).faces


def test_object_prepares_with_a_fallback_recorded(
    l_shape: trimesh.Trimesh, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A CoACD that fails (not a clock) still gives a usable object, recorded the same every time."""
    monkeypatch.setattr(decompose_module, "_CHILD", "import sys; sys.exit('boom')")
    path = tmp_path / "l.obj"
    l_shape.export(path)
    (ref,) = resolve_objects(path)
    config = ObjectConfig(cache_dir=tmp_path / "cache", decomposition=DecompositionConfig(
        coacd=FAST, coarse=COARSE))
    fresh = prepare_object(ref, longest_side=0.2, config=config)
    again = prepare_object(ref, longest_side=0.2, config=config)
    assert fresh.extra["decomposition"]["method"] == "hull-per-body"
    reason = "coacd failed (exit 1); coacd-coarse failed (exit 1)"
    assert fresh.extra["decomposition"]["fallback_reason"] == reason
    assert again.extra["decomposition"] == fresh.extra["decomposition"]
    assert again.hull_hash == fresh.hull_hash
    assert fresh.mass > 0 and np.all(np.linalg.eigvalsh(fresh.inertia) > 0)


def test_clean_hulls_drops_degenerate_pieces() -> None:
    tetra = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [0.1, 0.1, 0.1]])
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0.0]])
    sliver = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1e-9]])
    hulls = clean_hulls([tetra, flat, line, sliver, tetra[:3]], reference_volume=1.0)
    assert len(hulls) == 1
    assert len(hulls[0]) == 4  # the interior point is gone


def test_default_cache_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("JACQUARD_CACHE", str(tmp_path))
    assert default_cache_dir() == tmp_path / "hulls"
    monkeypatch.delenv("JACQUARD_CACHE")
    assert default_cache_dir() == Path.home() / ".cache" / "jacquard" / "hulls"


def test_prepared_mesh_file_reuses_hulls_across_sizes(
    l_shape: trimesh.Trimesh, tmp_path: Path, counter: _Counter
) -> None:
    """Decomposition runs in a size-free frame, so a second size of the same file is a cache hit."""
    path = tmp_path / "l.obj"
    l_shape.export(path)
    (ref,) = resolve_objects(path)
    config = ObjectConfig(cache_dir=tmp_path / "cache", decomposition=DecompositionConfig(coacd=FAST))
    small = prepare_object(ref, longest_side=0.1, config=config)
    large = prepare_object(ref, longest_side=0.5, config=config)
    assert counter.calls == 1
    assert small.extra["hull_method"] == large.extra["hull_method"] == "coacd"
    assert small.extra["decomposition"] == large.extra["decomposition"]  # cache hit and miss alike
    assert small.extra["mass_method"] == "mesh"
    for a, b in zip(small.hulls, large.hulls, strict=True):
        assert np.allclose(a * 5, b)
    assert small.hull_hash != large.hull_hash


@pytest.mark.slow
def test_open_mesh_is_decomposed_and_massed_from_its_hulls(tmp_path: Path) -> None:
    """A tray without its top face: not watertight, not convex, still a usable object.

    Slow (~10–20 s): CoACD remeshes non-manifold input before decomposing it.
    """
    tray = trimesh.boolean.difference(
        [
            trimesh.creation.box((1.0, 0.6, 0.3)),
            trimesh.creation.box((0.9, 0.5, 0.3)).apply_translation((0, 0, 0.05)),
        ],
        engine="manifold",
    )
    top = tray.triangles_center[:, 2] > 0.149
    open_tray = trimesh.Trimesh(tray.vertices, tray.faces[~top])
    assert not open_tray.is_watertight
    path = tmp_path / "tray.ply"
    open_tray.export(path)
    (ref,) = resolve_objects(path)
    config = ObjectConfig(cache_dir=tmp_path / "cache", decomposition=DecompositionConfig(coacd=FAST))
    obj = prepare_object(ref, seed=np.random.default_rng(1), config=config)
    assert obj.extra["hull_method"] == "coacd"
    assert obj.extra["mass_method"] in {"hull", "hull-union-grid"}
    assert len(obj.hulls) >= 2
    assert obj.mass == pytest.approx(obj.extents.max())
    assert np.all(np.isfinite(obj.inertia)) and np.all(np.linalg.eigvalsh(obj.inertia) > 0)
