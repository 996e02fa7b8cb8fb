"""Objects: loading, bad meshes, the built-in set, normalisation, ShapeNetSem, object sources."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from jacquard.config.objects import CoacdParams, DecompositionConfig
from jacquard.errors import JacquardError
from jacquard.objects import (
    DEFAULT_BUILTIN_COUNT,
    FAMILIES,
    MIN_THICKNESS,
    NOMINAL_LONGEST_SIDE,
    ObjectConfig,
    ObjectError,
    ObjectRef,
    alignment_rotation,
    builtin_shape,
    hull_hash,
    load_mesh,
    mass_from_size,
    mass_properties,
    prepare_object,
    read_catalogue,
    resolve_objects,
)

# Small CoACD settings: a tiny mesh decomposes in well under a second.
FAST = {"decomposition": DecompositionConfig(
    coacd=CoacdParams(resolution=500, mcts_iterations=30, mcts_nodes=10, preprocess_resolution=20))}


def _tetra(scale: float = 1.0, first: str = "0 0 0") -> bytes:
    s = f"{scale:g}"
    return f"v {first}\nv {s} 0 0\nv 0 {s} 0\nv 0 0 {s}\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n".encode()


def _assert_convex_nondegenerate(hull: np.ndarray) -> None:
    q = ConvexHull(hull)
    assert q.volume > 0
    assert len(q.vertices) == len(hull)  # stored as hull vertices only


# --- loading -------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".off", ".glb"])
def test_load_formats(tmp_path: Path, suffix: str) -> None:
    box = trimesh.creation.box((0.3, 0.2, 0.1))
    path = tmp_path / f"box{suffix}"
    box.export(path)
    mesh = load_mesh(path)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(0.006, rel=1e-5)


def test_scene_is_concatenated_with_transforms(tmp_path: Path) -> None:
    a = trimesh.creation.box((0.1, 0.1, 0.1))
    b = trimesh.creation.box((0.1, 0.1, 0.1))
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a")
    scene.add_geometry(b, node_name="b", transform=trimesh.transformations.translation_matrix([1, 0, 0]))
    path = tmp_path / "two.glb"
    scene.export(path)
    mesh = load_mesh(path)
    assert mesh.bounds[1][0] == pytest.approx(1.05)
    assert mesh.volume == pytest.approx(0.002)


BAD_MESHES = {
    "empty.obj": (b"", "empty"),
    "text.obj": (b"this is not a mesh\n", "empty"),
    "vertices_only.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "empty"),
    "broken.glb": (b"glTF not really" * 10, "unreadable"),
    "broken.off": (b"OFF\n3 1 0\n0 0 0\n1 0\n", "unreadable"),
    "nan.obj": (_tetra(first="nan 0 0"), "NaN"),
    "inf.obj": (_tetra(first="0 inf 0"), "infinite"),
    "collinear.obj": (b"v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n", "degenerate"),
    "flat.obj": (b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n", "coplanar"),
    "huge.obj": (_tetra(1e9), "absurd scale"),
    "tiny.obj": (_tetra(1e-9), "absurd scale"),
    "mesh.xyz": (b"0 0 0\n", "unsupported"),
}


@pytest.mark.parametrize("name", sorted(BAD_MESHES))
def test_bad_mesh_raises_object_error_naming_the_file(tmp_path: Path, name: str) -> None:
    content, reason = BAD_MESHES[name]
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ObjectError) as err:
        load_mesh(path)
    assert name in str(err.value)
    assert reason in str(err.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ObjectError, match="no such file"):
        load_mesh(tmp_path / "nope.obj")


def test_bad_mesh_through_the_object_source(tmp_path: Path) -> None:
    (tmp_path / "flat.obj").write_bytes(BAD_MESHES["flat.obj"][0])
    (ref,) = resolve_objects(tmp_path)
    with pytest.raises(ObjectError, match=r"flat\.obj"):
        prepare_object(ref, seed=0, config=ObjectConfig(cache_dir=tmp_path / "cache"))


def test_non_watertight_mesh_gets_finite_positive_mass_properties(tmp_path: Path) -> None:
    """A finely tessellated box with one triangle missing: cracked, but still one convex solid."""
    box = trimesh.creation.box((0.4, 0.2, 0.1)).subdivide().subdivide().subdivide()
    cracked = trimesh.Trimesh(box.vertices, box.faces[1:])
    assert not cracked.is_watertight
    path = tmp_path / "cracked.stl"
    cracked.export(path)
    (ref,) = resolve_objects(path)
    obj = prepare_object(ref, longest_side=0.4, config=ObjectConfig(cache_dir=tmp_path))
    assert obj.extra["hull_method"] == "convex"
    assert obj.extra["mass_method"] == "hull"
    assert obj.extra["volume"] == pytest.approx(0.008, rel=1e-6)
    assert np.all(np.isfinite(obj.inertia))
    assert np.all(np.linalg.eigvalsh(obj.inertia) > 0)
    assert obj.mass == pytest.approx(0.4)
    assert len(obj.hulls) == 1


def test_union_of_overlapping_hulls_counts_overlap_once() -> None:
    """Non-watertight meshes with several hulls integrate the union on a grid."""
    a = trimesh.creation.box((0.4, 0.1, 0.1))
    b = trimesh.creation.box((0.1, 0.1, 0.3))
    b.apply_translation((0.15, 0.0, 0.1))
    union = trimesh.boolean.union([a, b], engine="manifold")
    open_mesh = trimesh.Trimesh(union.vertices, union.faces[1:])
    props = mass_properties(open_mesh, [a.vertices, b.vertices])
    exact = union.mass_properties
    assert props.method == "hull-union-grid"
    assert props.volume == pytest.approx(exact["volume"], rel=0.02)
    assert np.allclose(props.com, exact["center_mass"], atol=0.005)
    assert np.allclose(props.inertia, exact["inertia"], rtol=0.05, atol=1e-6 * exact["volume"])


# --- the built-in set ----------------------------------------------------------------------------


def test_builtin_is_deterministic_and_independent_of_count() -> None:
    few, many = resolve_objects("builtin:3"), resolve_objects("builtin:12")
    assert few == many[:3]
    for ref in few:
        a, b = prepare_object(ref, seed=7), prepare_object(ref, seed=7)
        assert np.array_equal(a.mesh_vertices, b.mesh_vertices)
        assert np.array_equal(a.mesh_faces, b.mesh_faces)
        assert all(np.array_equal(x, y) for x, y in zip(a.hulls, b.hulls, strict=True))
        assert a.hull_hash == b.hull_hash
    assert builtin_shape(4, seed=1).mesh.volume != builtin_shape(4, seed=2).mesh.volume


def test_builtin_families_and_names() -> None:
    assert len(resolve_objects("builtin")) == DEFAULT_BUILTIN_COUNT
    refs = resolve_objects("builtin:10")
    assert len(refs) == 10
    families = {ref.name.split("-")[2] for ref in refs}
    assert families == set(FAMILIES)
    assert len(FAMILIES) >= 6
    assert refs[3].name == "builtin-0003-mug"


@pytest.mark.parametrize("size", [None, 0.08, 0.9])
@pytest.mark.parametrize("index", range(len(FAMILIES)))
def test_builtin_shapes_are_convex_pieces_with_a_watertight_union(index: int, size: float | None) -> None:
    shape = builtin_shape(index, longest_side=size)
    assert np.ptp(shape.mesh.vertices, axis=0).max() == pytest.approx(size or NOMINAL_LONGEST_SIDE, rel=1e-6)
    for piece in shape.pieces:
        _assert_convex_nondegenerate(piece)
    mesh = shape.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.body_count == 1
    piece_volumes = [ConvexHull(p).volume for p in shape.pieces]
    assert max(piece_volumes) * (1 - 1e-6) <= mesh.volume <= sum(piece_volumes) * (1 + 1e-6)
    # The union's surface is the pieces' outer surface: every vertex lies in or on some piece.
    eqs = [ConvexHull(p).equations for p in shape.pieces]
    inside = np.zeros(len(mesh.vertices), dtype=bool)
    for eq in eqs:
        inside |= np.all(mesh.vertices @ eq[:, :3].T + eq[:, 3] <= 1e-5, axis=1)
    assert inside.all()


def test_builtin_objects_need_no_decomposition(tmp_path: Path) -> None:
    obj = prepare_object(resolve_objects("builtin:4")[3], seed=0, config=ObjectConfig(cache_dir=tmp_path))
    assert obj.extra["hull_method"] == "builtin"
    assert len(obj.hulls) > 10
    assert not any(tmp_path.iterdir())


# Graspable parts have absolute sizes (metres), whatever the longest side: checked on the geometry.
GRIP = 0.08  # no graspable width above this: the 10 cm gripper must open around it with margin
EPS = 1e-6


def _sorted_extents(shape) -> np.ndarray:
    return np.sort(np.ptp(shape.mesh.vertices, axis=0))


def _in(value: float, lo: float, hi: float) -> bool:
    return lo - EPS <= value <= hi + EPS


def _check_box(shape, size: float) -> None:
    t, w, _ = _sorted_extents(shape)
    assert _in(t, 0.02, GRIP) and _in(w, 0.02, GRIP)  # lying on its widest face, w is horizontal


def _check_cylinder(shape, size: float) -> None:
    d = shape.dims["diameter"]
    assert _in(d, 0.02, GRIP)
    ext = np.ptp(shape.mesh.vertices, axis=0)
    assert ext[0] == pytest.approx(d, abs=5e-5) and ext[1] == pytest.approx(d, abs=5e-5)


def _check_superellipsoid(shape, size: float) -> None:
    t, w, _ = _sorted_extents(shape)
    assert _in(t, 0.03, GRIP) and _in(w, 0.03, GRIP)


def _check_mug(shape, size: float) -> None:
    assert _in(shape.dims["wall"], MIN_THICKNESS, 0.03)
    handle = shape.dims["handle"]
    assert _in(handle, 0.01 if size >= 0.08 else MIN_THICKNESS, 0.03)
    v = shape.mesh.vertices
    if size <= 0.25:  # a cup
        assert _in(shape.dims["base"], MIN_THICKNESS, 0.03)
    else:  # a basket: the bail's apex is the top, right over the axis and the centre of mass
        top = v[v[:, 2] > v[:, 2].max() - 1e-3]
        assert np.abs(top[:, :2]).max() <= handle / 2 + 0.01
        com = shape.mesh.center_mass
        assert np.hypot(*com[:2]) < 0.01 and com[2] < v[:, 2].min() + 0.35 * np.ptp(v[:, 2])
    # The handle lies in the xz plane: graspable across it, along y.
    assert any(abs(np.ptp(p[:, 1]) - handle) < 5e-5 for p in shape.pieces)


def _check_ring(shape, size: float) -> None:
    t = np.ptp(shape.mesh.vertices[:, 2])  # lying flat: the tube is the thickness
    assert t == pytest.approx(shape.dims["tube"], rel=1e-3)
    assert _in(t, 0.01 if size >= 0.08 else MIN_THICKNESS, 0.04)
    if size > 0.25:  # a spoke through the centre (of mass), no thicker than the tube
        assert 0 < shape.dims["spoke"] <= t + EPS
        assert shape.mesh.contains([[0.0, 0.0, 0.0]])[0]


def _check_lumps(shape, size: float) -> None:
    for piece in shape.pieces:
        assert np.ptp(piece, axis=0).max() <= GRIP + EPS
    assert shape.mesh.body_count == 1


def _check_plate(shape, size: float) -> None:
    t, w, _ = _sorted_extents(shape)
    assert _in(t, 0.008 if size >= 0.08 else MIN_THICKNESS, 0.03)
    assert _in(w, 0.03 if size >= 0.1 else 0.3 * size, GRIP)


def _check_rod(shape, size: float) -> None:
    d, _, _ = _sorted_extents(shape)
    assert _in(d, max(0.01, size / 50), 0.05)


def _check_profile(shape, size: float) -> None:
    wall = shape.dims["wall"]
    assert _in(wall, 0.01, 0.06)
    for bar in shape.pieces:
        assert np.sort(np.ptp(bar, axis=0))[0] == pytest.approx(wall, abs=5e-5)  # every bar is a wall
    t, w, _ = _sorted_extents(shape)
    assert _in(t, 0.03, GRIP) and _in(w, 0.03, GRIP)  # the whole section fits in the gripper


CHECKS = {
    "box": _check_box,
    "cylinder": _check_cylinder,
    "superellipsoid": _check_superellipsoid,
    "mug": _check_mug,
    "ring": _check_ring,
    "lumps": _check_lumps,
    "plate": _check_plate,
    "rod": _check_rod,
    "profile": _check_profile,
}


@pytest.mark.parametrize("size", [0.08, 0.9])
@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_builtin_graspable_dimensions_are_absolute(family: str, size: float) -> None:
    index = list(FAMILIES).index(family)
    for seed in range(4):
        shape = builtin_shape(index, seed, size)
        assert shape.family == family and shape.longest_side == size
        assert np.ptp(shape.mesh.vertices, axis=0).max() == pytest.approx(size, rel=1e-6)
        CHECKS[family](shape, size)
        # Nothing absurdly thin: every piece is at least 5 mm across in every direction.
        for piece in shape.pieces:
            q = piece - piece.mean(axis=0)
            principal = np.ptp(q @ np.linalg.eigh(q.T @ q)[1], axis=0)
            assert principal.min() >= MIN_THICKNESS * 0.95


def test_builtin_thin_parts_do_not_grow_with_the_size() -> None:
    small, large = builtin_shape(0, 3, 0.3), builtin_shape(0, 3, 0.9)  # a box: nothing capped at 0.3
    assert small.dims == pytest.approx(large.dims)
    assert np.allclose(_sorted_extents(small)[:2], _sorted_extents(large)[:2])
    assert _sorted_extents(large)[2] == pytest.approx(0.9)


def test_builtin_size_is_drawn_first_and_rebuilds_identically() -> None:
    """prepare_object draws one size from the seed's stream by the size law (log-uniform by default),
    then builds the shape at it: the recorded size rebuilds the identical geometry, as a scene file does."""
    for ref in resolve_objects("builtin:9", seed=2):
        obj = prepare_object(ref, seed=11)
        expected = np.exp(np.random.default_rng(11).uniform(np.log(0.08), np.log(0.90)))
        assert obj.extra["longest_side"] == expected
        assert obj.extra["size"]["law"] == "log-uniform" and obj.extra["size"]["redraws"] == 0
        assert obj.extents.max() == pytest.approx(obj.extra["longest_side"], rel=1e-6)
        assert obj.scale == 1.0 and obj.extra["hull_method"] == "builtin"
        again = prepare_object(ref, longest_side=obj.extra["longest_side"])
        assert again.hull_hash == obj.hull_hash
        assert np.array_equal(again.mesh_vertices, obj.mesh_vertices)
        shape = builtin_shape(ref.index, ref.seed, obj.extra["longest_side"])
        assert shape.dims == builtin_shape(ref.index, ref.seed, obj.extra["longest_side"]).dims
        assert obj.extra["translation"] == pytest.approx(
            (obj.mesh_vertices - shape.mesh.vertices).mean(axis=0).tolist()
        )


# --- normalisation -------------------------------------------------------------------------------


def test_mass_law_is_linear_between_the_paper_anchors() -> None:
    assert mass_from_size(0.08) == pytest.approx(0.08)
    assert mass_from_size(0.90) == pytest.approx(0.90)
    assert mass_from_size(0.49) == pytest.approx(0.49)
    assert mass_from_size(0.02, ((0.08, 0.08), (0.90, 0.90))) == pytest.approx(0.02)
    assert mass_from_size(0.0) == pytest.approx(1e-3)  # floored


def test_size_range_mass_and_frame() -> None:
    ref = resolve_objects("builtin:6")[5]  # lumps: an irregular shape
    sizes = []
    for seed in range(12):
        obj = prepare_object(ref, seed=seed)
        longest = obj.extents.max()
        sizes.append(longest)
        assert 0.08 <= longest <= 0.90
        assert longest == pytest.approx(obj.extra["longest_side"])
        assert obj.mass == pytest.approx(mass_from_size(longest))
        # Origin at the centre of mass of the (watertight) visual mesh.
        mesh = trimesh.Trimesh(obj.mesh_vertices, obj.mesh_faces)
        assert np.allclose(mesh.center_mass, 0.0, atol=1e-9)
        assert np.allclose(obj.com, 0.0)
        # Inertia of the mesh at the object's density.
        assert np.allclose(obj.inertia, mesh.moment_inertia * obj.mass / mesh.volume, rtol=1e-9)
        eig = np.linalg.eigvalsh(obj.inertia)
        assert np.all(eig > 0) and eig[2] <= eig[0] + eig[1] + 1e-12
    assert len(set(sizes)) == len(sizes)


def test_custom_size_range_and_mass_law() -> None:
    config = ObjectConfig(size_range_m=(0.1, 0.2), mass_law=((0.1, 0.5), (0.2, 1.0)))
    for seed in range(5):
        obj = prepare_object(resolve_objects("builtin:1")[0], seed=seed, config=config)
        longest = obj.extents.max()
        assert 0.1 <= longest <= 0.2
        assert obj.mass == pytest.approx(5.0 * longest)


def test_scale_and_translation_map_source_to_object() -> None:
    ref = resolve_objects("builtin:3")[2]
    raw = builtin_shape(2, longest_side=0.3).mesh  # a built-in is built at its size, never scaled
    obj = prepare_object(ref, longest_side=0.3)
    assert obj.scale == 1.0
    mapped = obj.scale * raw.vertices + np.array(obj.extra["translation"])
    assert np.allclose(mapped, obj.mesh_vertices, atol=1e-12)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="size_range_m must satisfy"):
        ObjectConfig(size_range_m=(0.5, 0.1))
    with pytest.raises(ValueError, match="mass_law needs two different sizes"):
        ObjectConfig(mass_law=((0.1, 0.1), (0.1, 0.2)))
    with pytest.raises(ValueError, match=r"unknown_field\s+Extra inputs are not permitted"):
        ObjectConfig(unknown_field=1)


def test_hull_hash_is_stable_and_sensitive() -> None:
    ref = resolve_objects("builtin:1")[0]
    a = prepare_object(ref, longest_side=0.2)
    assert a.hull_hash == prepare_object(ref, longest_side=0.2).hull_hash
    assert a.hull_hash != prepare_object(ref, longest_side=0.21).hull_hash
    h = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert hull_hash([h]) == hull_hash([np.where(h == 0, -0.0, h)])
    assert hull_hash([h]) == hull_hash([h + 1e-13])
    assert hull_hash([h]) != hull_hash([h[::-1]])


# --- ShapeNetSem ---------------------------------------------------------------------------------


def _write_shapenet(root: Path) -> None:
    """Two models present, one listed without a mesh. Model 'tall' is tall along its +y and has a
    bump on its front (+z in the model); model 'plain' uses the default orientation."""
    models = root / "models-OBJ" / "models"
    models.mkdir(parents=True)
    body = trimesh.creation.box((10.0, 40.0, 10.0))
    bump = trimesh.creation.box((2.0, 2.0, 4.0))
    bump.apply_translation((0.0, 0.0, 6.0))
    trimesh.util.concatenate([body, bump]).export(models / "tall.obj")
    trimesh.creation.box((0.3, 0.2, 0.1)).export(models / "plain.obj")
    (root / "metadata.csv").write_text(
        "fullId,category,up,front,unit,name\n"
        'wss.tall,Bottle,"0\\,1\\,0","0\\,0\\,1",0.01,a tall thing\n'
        "wss.plain,Box,,,,plain box\n"
        "wss.missing,Box,0\\,0\\,1,0\\,-1\\,0,1,no mesh on disk\n"
    )


def test_shapenet_catalogue_and_upright(tmp_path: Path) -> None:
    _write_shapenet(tmp_path)
    entries = read_catalogue(tmp_path)
    assert [e.model_id for e in entries] == ["plain", "tall"]
    tall = entries[1]
    assert tall.up == (0.0, 1.0, 0.0) and tall.front == (0.0, 0.0, 1.0) and tall.unit == 0.01
    assert entries[0].up == (0.0, 0.0, 1.0) and entries[0].unit == 1.0

    refs = resolve_objects(tmp_path)
    assert [(r.kind, r.name) for r in refs] == [("shapenet", "plain"), ("shapenet", "tall")]
    config = ObjectConfig(cache_dir=tmp_path / "cache", **FAST)
    obj = prepare_object(refs[1], longest_side=0.4, config=config)
    ext = obj.extents
    assert ext[2] == pytest.approx(0.4)  # the model's up (+y, its long side) is now world z
    assert ext[0] == pytest.approx(0.1) and ext[1] == pytest.approx(0.13)
    v = obj.mesh_vertices  # the bump (2 cm wide) is on the -y side, the 10 cm body on the +y side
    assert np.ptp(v[v[:, 1] < v[:, 1].min() + 0.01, 0]) == pytest.approx(0.02)
    assert np.ptp(v[v[:, 1] > v[:, 1].max() - 0.01, 0]) == pytest.approx(0.1)
    plain = prepare_object(refs[0], longest_side=0.3, config=config)
    assert np.allclose(plain.extents, [0.3, 0.2, 0.1])


def test_alignment_rotation_is_proper() -> None:
    r = alignment_rotation((0, 1, 0), (0, 0, 1))
    assert np.allclose(r @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(r @ [0, 0, 1], [0, -1, 0])
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(alignment_rotation((0, 0, 1), (0, -1, 0)), np.eye(3))
    r = alignment_rotation((0, 0, 2), (0, 0, 1))  # parallel front: any heading
    assert np.allclose(r @ [0, 0, 1], [0, 0, 1])


def test_shapenet_bad_metadata(tmp_path: Path) -> None:
    (tmp_path / "metadata.csv").write_text("id,up\nx,0\n")
    with pytest.raises(JacquardError, match="fullId"):
        read_catalogue(tmp_path)
    (tmp_path / "metadata.csv").write_text('fullId,up\nwss.a,"1\\,2"\n')
    with pytest.raises(JacquardError, match="bad vector"):
        read_catalogue(tmp_path)


# --- object sources ------------------------------------------------------------------------------


def test_folder_source_is_recursive_sorted_and_names_unique(tmp_path: Path) -> None:
    for rel in ["b/mug.obj", "a/mug.stl", "a/zz/cup.ply", "top.off", "notes.txt"]:
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".txt":
            path.write_text("not a mesh")
        else:
            trimesh.creation.box((0.1, 0.2, 0.3)).export(path)
    refs = resolve_objects(tmp_path)
    assert [r.path.relative_to(tmp_path).as_posix() for r in refs] == [
        "a/mug.stl",
        "a/zz/cup.ply",
        "b/mug.obj",
        "top.off",
    ]
    assert [r.name for r in refs] == ["a-mug", "cup", "b-mug", "top"]
    assert resolve_objects(tmp_path / "top.off")[0].name == "top"


def test_folder_source_follows_linked_folders_once(tmp_path: Path) -> None:
    """A set assembled from links to other sets' folders reads as the same folder of copies; a link
    back up the tree is not walked round and round."""
    elsewhere = tmp_path / "elsewhere"
    for rel in ["duck/duck.obj", "mug/mug.stl"]:
        (elsewhere / rel).parent.mkdir(parents=True, exist_ok=True)
        trimesh.creation.box((0.1, 0.2, 0.3)).export(elsewhere / rel)
    linked = tmp_path / "set"
    linked.mkdir()
    for name in ("duck", "mug"):
        (linked / name).symlink_to(elsewhere / name, target_is_directory=True)
    (linked / "mug" / "loop").symlink_to(linked, target_is_directory=True)  # inside elsewhere/mug
    refs = resolve_objects(linked)
    assert [r.path.relative_to(linked).as_posix() for r in refs] == ["duck/duck.obj", "mug/mug.stl"]
    assert [r.name for r in refs] == ["duck", "mug"]


@pytest.mark.parametrize("spec", ["builtin:0", "builtin:x", "no/such/place", "builtins"])
def test_bad_specs(spec: str) -> None:
    with pytest.raises(ObjectError):
        resolve_objects(spec)


def test_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(ObjectError, match="no usable mesh"):
        resolve_objects(tmp_path)


def test_ref_round_trips_through_a_dict(tmp_path: Path) -> None:
    _write_shapenet(tmp_path)
    for ref in resolve_objects("builtin:2", seed=5) + resolve_objects(tmp_path):
        assert ObjectRef.from_dict(ref.to_dict()) == ref
