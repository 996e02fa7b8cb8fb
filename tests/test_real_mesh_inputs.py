"""Meshes as users have them, through ``generate``: several bodies, open surfaces, broken topology,
textures named the way exporters name them, and broken files among good ones.

Every fixture is written by the test into its own folder (nothing binary is committed).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.config.objects import ObjectConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.generate import generate
from jacquard.objects.mesh import load_mesh
from jacquard.objects.source import ObjectRef, prepare_object
from jacquard.objects.visuals import TextureWarning, find_texture, map_file_name, visual_mesh
from jacquard.scene import SceneRecord

SIZE = 0.10  # every object is drawn 10 cm long: small enough for the gripper everywhere


def config(render: bool = False, **kw) -> GenerateConfig:
    settings = {"resolution": 96, "scenes_per_object": 1, "seed": 0,
                "objects": {"size_range_m": (SIZE, SIZE)},
                "annotation": AnnotationConfig(sampler=SamplerConfig(candidates=60)),
                "render": {"blender": {"samples": 2}} if render else {"enabled": False}, **kw}
    return GenerateConfig(**settings)


# --- writing the fixtures ------------------------------------------------------------------------


def obj_text(parts: list[tuple], mtllib: str | None = None) -> str:
    """OBJ text of ``(name, vertices, faces, uv or None, material or None)`` parts (0-based faces;
    a part with UVs has one UV per vertex)."""
    lines = [f"mtllib {mtllib}"] if mtllib else []
    base = 0
    for name, vertices, faces, uv, material in parts:
        lines.append(f"o {name}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
        if uv is not None:
            lines += [f"vt {a:.6f} {b:.6f}" for a, b in uv]
        if material:
            lines.append(f"usemtl {material}")
        for tri in faces:
            corners = (f"{base + i + 1}/{base + i + 1}" if uv is not None else str(base + i + 1) for i in tri)
            lines.append("f " + " ".join(corners))
        base += len(vertices)  # parts with UVs must come first or all have them (vt counted as v)
    return "\n".join(lines) + "\n"


def open_cup(radius: float = 0.04, height: float = 0.09, segments: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A cup as a bare surface: side wall and bottom, no top, no thickness."""
    t = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.column_stack([radius * np.cos(t), radius * np.sin(t)])
    vertices = np.vstack([np.column_stack([ring, np.zeros(segments)]),
                          np.column_stack([ring, np.full(segments, height)]), [[0.0, 0.0, 0.0]]])
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i], [2 * segments, j, i]]
    return vertices, np.array(faces)


def open_box(size, center, missing: int) -> tuple[np.ndarray, np.ndarray]:
    """A box surface with face pair ``missing`` (0–5) left out."""
    box = trimesh.creation.box(size)
    box.apply_translation(center)
    return np.asarray(box.vertices), np.delete(np.asarray(box.faces), [2 * missing, 2 * missing + 1], axis=0)


def write_mug(folder: Path) -> Path:
    """Two bodies, both open: a cup without a top and a handle block without its outer face."""
    folder.mkdir(parents=True, exist_ok=True)
    cup = open_cup()
    handle = open_box((0.03, 0.02, 0.05), (0.055, 0.0, 0.045), missing=1)
    path = folder / "mug.obj"
    path.write_text(obj_text([("cup", *cup, None, None), ("handle", *handle, None, None)]))
    return path


def write_messy_box(folder: Path) -> Path:
    """A good box plus a fin on one edge (three faces on it: non-manifold), zero-area faces (a repeated
    corner, a collinear triangle), a face given twice and a vertex no face uses."""
    folder.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box((0.08, 0.05, 0.04))
    faces = np.asarray(box.faces)
    a, b = faces[0][:2]
    c, d = faces[5][:2]
    vertices = np.vstack([box.vertices, [[0.0, 0.0, 0.07], [0.5, 0.5, 0.5],
                                         (box.vertices[c] + box.vertices[d]) / 2]])
    extra = [[a, b, 8], [0, 0, 1], [0, 1, 1], faces[3], faces[3], [c, d, 10]]
    path = folder / "messy.obj"
    path.write_text(obj_text([("box", vertices, np.vstack([faces, extra]), None, None)]))
    return path


def write_textured_box(folder: Path, color=(30, 60, 220), map_kd: str = "paint.png",
                       image: str = "paint.png", extra: list[tuple] = ()) -> Path:
    """A box with UVs and an MTL whose diffuse map ``map_kd`` is a solid ``color`` PNG at ``image``
    (and the ``extra`` parts of :func:`obj_text`, without UVs, after it)."""
    folder.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box((0.08, 0.06, 0.05))
    corners = np.asarray(box.vertices)[np.asarray(box.faces)].reshape(-1, 3)  # split at UV seams
    faces = np.arange(len(corners)).reshape(-1, 3)
    uv = np.tile([[0.1, 0.1], [0.9, 0.1], [0.9, 0.9]], (len(faces), 1))
    (folder / image).parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((16, 16, 3), color, np.uint8)).save(folder / image)
    (folder / "box.mtl").write_text(f"newmtl paint\nKd 0.8 0.8 0.8\nNs 50\nmap_Kd {map_kd}\n")
    path = folder / "box.obj"
    path.write_text(obj_text([("box", corners, faces, uv, "paint"), *extra], mtllib="box.mtl"))
    return path


def only_scene(out: Path):
    (scene,) = list(JacquardDataset(out))
    return scene


# --- messy geometry through generate --------------------------------------------------------------


def test_multi_body_open_mesh_generates_a_scene(tmp_path):
    path = write_mug(tmp_path / "in")
    mesh = load_mesh(path)
    assert not mesh.is_watertight and len(mesh.split(only_watertight=False)) == 2
    summary = generate(str(path), tmp_path / "out", config())
    (outcome,) = summary.scenes
    assert outcome.status == "ok", outcome.error
    scene = only_scene(tmp_path / "out")
    record = SceneRecord.from_dict(scene.scene_info)
    assert record.object["longest_side"] == pytest.approx(SIZE)
    assert scene.mask.any() and len(scene.grasps) > 0
    # Settled on the plane: the lowest point of the surface touches it.
    obj = record.rebuild_object(tmp_path / "out")
    lowest = (obj.mesh_vertices @ record.pose.rotation.T + record.pose.position)[:, 2].min()
    assert abs(lowest) < 2e-3


def test_non_manifold_and_degenerate_faces_load_and_generate(tmp_path):
    path = write_messy_box(tmp_path / "in")
    mesh = load_mesh(path)
    assert mesh.area_faces.min() > 0  # zero-area faces are gone
    assert len(np.unique(np.sort(mesh.faces, axis=1), axis=0)) == len(mesh.faces)  # and duplicates
    assert mesh.vertices.max() < 0.1  # the unused far vertex is dropped, not stretching the object
    summary = generate(str(path), tmp_path / "out", config())
    (outcome,) = summary.scenes
    assert outcome.status == "ok", outcome.error
    assert len(only_scene(tmp_path / "out").grasps) > 0


def test_flat_stray_part_far_away_is_dropped_from_geometry_and_visuals(tmp_path):
    """A lone triangle left a metre away in the export must not set the object's size."""
    stray = np.array([[1.0, 1.0, 1.0], [1.02, 1.0, 1.0], [1.0, 1.02, 1.0]])
    path = write_textured_box(tmp_path, extra=[("stray", stray, np.array([[0, 1, 2]]), None, "junk")])
    mesh = load_mesh(path)
    np.testing.assert_allclose(np.ptp(mesh.vertices, axis=0), [0.08, 0.06, 0.05], atol=1e-9)
    ref = ObjectRef("file", "box", path=path)
    obj = prepare_object(ref, 0, ObjectConfig(size_range_m=(SIZE, SIZE)))
    np.testing.assert_allclose(obj.extents, [SIZE, 0.075, 0.0625], atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TextureWarning)  # the visual surface still matches the geometry
        visual = visual_mesh(ref, obj)
    assert len(visual.faces) == 12 and visual.materials[0].image is not None
    # A flat part on the object (a label a tenth of a millimetre off its side) stays.
    box = trimesh.creation.box((0.08, 0.06, 0.05))
    label = np.array([[-0.02, -0.0301, 0.0], [0.02, -0.0301, 0.0], [0.0, -0.0301, 0.02]])
    labelled = tmp_path / "labelled.obj"
    labelled.write_text(obj_text([("box", box.vertices, box.faces, None, None),
                                  ("label", label, np.array([[0, 1, 2]]), None, None)]))
    mesh = load_mesh(labelled)
    assert len(mesh.faces) == 13 and np.ptp(mesh.vertices, axis=0)[1] == pytest.approx(0.0601)


def test_broken_files_fail_alone_naming_the_file(tmp_path):
    """Kinds of broken file that tests/test_generate_sgt.py does not write, beside good meshes."""
    folder = tmp_path / "in"
    write_messy_box(folder / "good")
    folder.joinpath("out-of-range.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 9\n")
    full = trimesh.creation.box((0.05, 0.04, 0.03)).export(file_type="stl")
    folder.joinpath("truncated.stl").write_bytes(full[: len(full) // 2])
    folder.joinpath("lines-only.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\n")
    folder.joinpath("text.ply").write_text("this is not a mesh\n")
    summary = generate(str(folder), tmp_path / "out", config())
    status = {s.object: s for s in summary.scenes}
    assert status.pop("messy").status == "ok"
    assert set(status) == {"out-of-range", "truncated", "lines-only", "text"}
    for name, outcome in status.items():
        assert outcome.status == "failed"
        assert str(next(folder.glob(f"{name}.*"))) in outcome.error, outcome.error


# --- textures -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("map_kd", "image"), [
    ("paint.png", "paint.png"),
    ("-s 1 1 1 -bm 0.5 -clamp on paint.png", "paint.png"),  # options before the name
    ("textures\\paint.png", "textures/paint.png"),  # a Windows path
    ("C:\\Users\\someone\\maps\\paint.png", "paint.png"),  # the exporting machine's absolute path
    ("../../textures/paint.png", "paint.png"),  # outside the folder, the file copied beside the MTL
    ("PAINT.PNG", "paint.png"),  # made on a case-insensitive file system
    ("my paint.png", "my paint.png"),  # a space in the name
])
def test_diffuse_map_is_found_where_exporters_put_it(tmp_path, map_kd: str, image: str):
    path = write_textured_box(tmp_path, map_kd=map_kd, image=image)
    ref = ObjectRef("file", "box", path=path)
    obj = prepare_object(ref, 0, ObjectConfig(size_range_m=(SIZE, SIZE)))
    with warnings.catch_warnings():
        warnings.simplefilter("error", TextureWarning)
        visual = visual_mesh(ref, obj)
    (material,) = visual.materials
    assert not material.fallback and material.image is not None
    assert material.image[0, 0].tolist() == [30, 60, 220, 255]
    assert material.base_color == (1.0, 1.0, 1.0, 1.0)  # the map replaces Kd


def test_sixteen_bit_grey_texture_keeps_its_tones(tmp_path):
    path = write_textured_box(tmp_path)
    Image.fromarray(np.full((4, 4), 20000, np.uint16)).save(tmp_path / "paint.png")  # 16-bit grey
    ref = ObjectRef("file", "box", path=path)
    visual = visual_mesh(ref, prepare_object(ref, 0, ObjectConfig(size_range_m=(SIZE, SIZE))))
    assert visual.materials[0].image[0, 0].tolist() == [78, 78, 78, 255]  # 20000/65535, not clipped to 255


def test_map_file_names_and_lookup(tmp_path):
    assert map_file_name("-o 0.5 0.5 -s 2 tex.png") == "tex.png"
    assert map_file_name("-imfchan r -mm 0 1 dir/my tex.tga") == "dir/my tex.tga"
    assert map_file_name('"quoted name.png"') == "quoted name.png"
    assert find_texture("nothing.png", [tmp_path]) is None
    (tmp_path / "Tex.Png").write_bytes(b"")
    assert find_texture("sub\\TEX.PNG", [tmp_path / "elsewhere", tmp_path]) == tmp_path / "Tex.Png"


def test_textured_obj_renders_its_texture(tmp_path):
    path = write_textured_box(tmp_path / "in", color=(30, 60, 220))  # a strong blue
    summary = generate(str(path), tmp_path / "out", config(render=True))
    (outcome,) = summary.scenes
    assert outcome.status == "ok", outcome.error
    scene = only_scene(tmp_path / "out")
    assert scene.rgb.shape == (96, 96, 3)
    inner = scene.mask & np.roll(scene.mask, 1, 0) & np.roll(scene.mask, -1, 0) \
        & np.roll(scene.mask, 1, 1) & np.roll(scene.mask, -1, 1)
    pixels = scene.rgb[inner].astype(float)
    assert len(pixels) > 20
    r, g, b = np.median(pixels, axis=0)
    assert b > r + 40 and b > g + 30, (r, g, b)  # the texture's blue, not the drawn grey-ish fallback
    table = np.median(scene.rgb[~scene.mask].astype(float), axis=0)
    assert table.max() - table.min() < 20  # and the table stays neutral
