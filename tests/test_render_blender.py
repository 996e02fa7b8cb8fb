"""Blender Cycles rendering: depth and mask against analytic and ray-cast truth, looks, IR pairs.

Everything renders at 64–128 px with 1–4 samples. One renderer serves the module (Blender starts
once); a test that needs a fresh Blender makes one, which then serves the tests after it.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import multiprocessing
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy import ndimage

if importlib.util.find_spec("bpy") is None:  # not imported here: the renderer sets up its user folder first
    pytest.skip("needs Blender as a Python module (bpy)", allow_module_level=True)

from jacquard.camera import Camera, Intrinsics
from jacquard.config.annotate import AnnotationConfig, SamplerConfig
from jacquard.config.generate import GenerateConfig
from jacquard.config.render import RenderConfig, StereoConfig
from jacquard.cpus import process_cpu_count
from jacquard.generate import generate
from jacquard.objects.source import ObjectRef, prepare_object, resolve_objects
from jacquard.objects.types import PreparedObject
from jacquard.objects.visuals import TextureWarning, corner_normals, visual_mesh
from jacquard.raycast import MeshRaycaster
from jacquard.render.blender import BlenderRenderer, RenderError, blender_camera, blender_user_dir
from jacquard.render.materials import IR_ALBEDO, draw_look
from jacquard.render.rig import ir_cameras, projector_pose
from jacquard.scene import SceneRecord
from jacquard.sim.settle import ObjectPose

RES = 128
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
_live: list[BlenderRenderer] = []


def shared_renderer() -> BlenderRenderer:
    """The module's renderer, remade if a test replaced it with a fresh one."""
    if not _live or _live[-1]._closed:
        _live.append(BlenderRenderer(RenderConfig()))
    return _live[-1]


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> list[tuple[SceneRecord, PreparedObject]]:
    """Generated scenes read back from their scene.json (box, cylinder), with their objects."""
    out = tmp_path_factory.mktemp("render") / "data"
    config = GenerateConfig(resolution=64, scenes_per_object=1,
                            annotation=AnnotationConfig(sampler=SamplerConfig(candidates=30)))
    generate("builtin:2", out, config)
    found = []
    for path in sorted(out.glob("*/0_*_scene.json")):
        record = SceneRecord.from_dict(json.loads(path.read_text()), str(path))
        found.append((record, record.rebuild_object(out)))
    assert found, "no scene was generated"
    return found


def _erode(mask: np.ndarray, px: int = 1) -> np.ndarray:
    return ndimage.binary_erosion(mask, iterations=px, border_value=1)


def _away_from_edges(mask: np.ndarray) -> np.ndarray:
    """Pixels at least one pixel away from the silhouette, on either side."""
    return _erode(mask) | _erode(~mask)


def box_scene(base: SceneRecord, size=(0.10, 0.16, 0.06), xy=(0.02, -0.03)):
    """A known axis-aligned box standing on the table, as a scene and its object."""
    box = trimesh.creation.box(size)
    obj = PreparedObject(
        name="known-box", source="test:box", mesh_vertices=np.asarray(box.vertices),
        mesh_faces=np.asarray(box.faces), hulls=[np.asarray(box.vertices)], scale=1.0, mass=0.1,
        com=np.zeros(3), inertia=np.eye(3) * 1e-4, hull_hash="known-box",
        extra={"ref": ObjectRef("builtin", "known-box").to_dict(), "longest_side": max(size)})
    pose = ObjectPose(np.array([xy[0], xy[1], size[2] / 2]), IDENTITY)
    record = dataclasses.replace(base, name="0_known-box", poses=[pose],
                                 objects=[{**base.object, "ref": obj.extra["ref"]}])
    return record, obj


def analytic_box_depth(camera: Camera, lo, hi) -> np.ndarray:
    """Planar depth of an axis-aligned box per pixel centre (slab test; inf where missed)."""
    d = camera.rays(camera.pixel_grid()) @ camera.rotation.T  # world directions with z_cam = 1
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (np.asarray(lo) - camera.position) / d, (np.asarray(hi) - camera.position) / d
    near, far = np.minimum(t1, t2).max(axis=-1), np.maximum(t1, t2).min(axis=-1)
    return np.where((near <= far) & (near > 0), near, np.inf)


# --- depth and mask ------------------------------------------------------------------------------


def test_depth_of_a_known_box_on_the_plane_is_analytic(scenes) -> None:
    record, obj = box_scene(scenes[0][0])
    out = shared_renderer().render(record, obj, resolution=RES, samples=2)
    camera = record.camera.with_resolution(RES)
    assert out.depth.dtype == np.float32 and out.depth.shape == (RES, RES)
    lo = record.pose.position - np.array([0.05, 0.08, 0.03])
    box = analytic_box_depth(camera, lo, lo + np.array([0.10, 0.16, 0.06]))
    plane = camera.plane_depth()
    truth_mask = box < plane
    truth = np.where(truth_mask, box, plane)
    inner = _away_from_edges(truth_mask)
    assert np.abs(out.depth - truth)[inner].max() < 1e-3
    on_plane = _erode(~truth_mask) & _erode(~out.mask)
    assert np.abs(out.depth - plane)[on_plane].max() < 1e-3
    assert (out.mask & truth_mask).sum() / (out.mask | truth_mask).sum() >= 0.99
    # Planar, not radial: at the image corners the two differ by centimetres.
    radial = plane * np.linalg.norm(camera.rays(camera.pixel_grid()), axis=-1)
    assert (radial - plane)[0, 0] > 0.01
    assert abs(out.depth[0, 0] - plane[0, 0]) < 1e-3


@pytest.mark.parametrize("camera_kind", ["scene", "off-centre 96x64", "off-centre 64x96"])
def test_depth_and_mask_agree_with_the_raycaster(scenes, camera_kind: str) -> None:
    renderer = shared_renderer()
    for record, obj in scenes:
        camera = record.camera.with_resolution(RES)
        if camera_kind != "scene":  # non-square, principal point off the centre: the lens shift
            k = camera.intrinsics
            w, h = map(int, camera_kind.split()[-1].split("x"))
            camera = Camera(Intrinsics(w, h, k.fx, k.fy, (w - 1) / 2 + 6.0, (h - 1) / 2 - 4.0),
                            camera.rotation, camera.position)
        record = dataclasses.replace(record, camera=camera)
        out = renderer.render(record, obj, samples=1)
        depth, mask = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces).render(
            camera, (record.pose.position, record.pose.quaternion))
        assert out.mask.shape == mask.shape and mask.any()
        iou = (out.mask & mask).sum() / (out.mask | mask).sum()
        inner = _away_from_edges(mask)
        error = np.abs(out.depth - depth)
        print(f"{record.name} {camera_kind}: IoU {iou:.4f}, depth error max (mm) "
              f"object {error[inner & mask].max() * 1e3:.4f}, plane {error[inner & ~mask].max() * 1e3:.4f}")
        assert iou >= 0.99
        assert error[inner & mask].max() < 1e-3 and error[inner & ~mask].max() < 1e-3


def test_blender_camera_conversion() -> None:
    camera = Camera(Intrinsics(200, 100, 250.0, 250.0, 99.5, 49.5), np.eye(3), np.zeros(3))
    b = blender_camera(camera)
    assert b.sensor_fit == "HORIZONTAL" and b.shift_x == 0 and b.shift_y == 0
    assert b.lens_mm == pytest.approx(250.0 * b.sensor_mm / 200)
    np.testing.assert_allclose(b.matrix_world[:3, :3], np.diag([1.0, -1.0, -1.0]))
    off = Camera(Intrinsics(200, 100, 250.0, 250.0, 89.5, 59.5), np.eye(3), np.zeros(3))
    b = blender_camera(off)
    assert b.shift_x == pytest.approx(10 / 200) and b.shift_y == pytest.approx(10 / 200)
    with pytest.raises(ValueError, match="square pixels"):
        blender_camera(Camera(Intrinsics(64, 64, 100.0, 120.0, 31.5, 31.5), np.eye(3), np.zeros(3)))


# --- RGB, swapping, determinism --------------------------------------------------------------------


def test_rgb_shows_the_object_on_a_white_textured_table(scenes) -> None:
    record, obj = scenes[-1]
    out = shared_renderer().render(record, obj, resolution=RES, samples=4)
    assert out.rgb.dtype == np.uint8 and out.rgb.shape == (RES, RES, 3)
    table = out.rgb[_erode(~out.mask, 3)].astype(float)
    thing = out.rgb[_erode(out.mask)].astype(float)
    assert 140 < table.mean() < 235  # light grey, as real Jacquard's table (~183)
    assert table.std(axis=0).mean() > 1.0  # textured, not flat
    assert np.abs(thing.mean(axis=0) - table.mean(axis=0)).max() > 15  # the object stands out


def test_swapping_objects_matches_fresh_renderers_and_is_deterministic(scenes) -> None:
    (a, obj_a), (b, obj_b) = scenes[0], scenes[-1]
    if a.name == b.name:  # only one scene generated: swap to a known box instead
        b, obj_b = box_scene(a)
    renderer = shared_renderer()
    first = renderer.render(a, obj_a, resolution=64, samples=2)
    swapped = renderer.render(b, obj_b, resolution=64, samples=2)
    again = renderer.render(a, obj_a, resolution=64, samples=2)
    assert first.rgb.tobytes() == again.rgb.tobytes()
    assert np.array_equal(first.depth, again.depth) and np.array_equal(first.mask, again.mask)
    _live.append(BlenderRenderer(RenderConfig()))
    fresh = _live[-1].render(b, obj_b, resolution=64, samples=2)
    assert renderer._closed  # one Blender per process: the fresh one replaced it
    assert fresh.rgb.tobytes() == swapped.rgb.tobytes()
    assert np.array_equal(fresh.depth, swapped.depth) and np.array_equal(fresh.mask, swapped.mask)


def _render_on_one_thread(record: SceneRecord, obj: PreparedObject) -> tuple[bytes, float]:
    """In a fresh process (as a worker given one core): an RGB render, then the CPU seconds the
    process uses in half a second of sleep."""
    rgb = BlenderRenderer(RenderConfig(threads=1)).render(record, obj, resolution=96, samples=2).rgb
    cpu = time.process_time()
    time.sleep(0.5)
    return rgb.tobytes(), time.process_time() - cpu


@pytest.fixture(scope="module")
def one_thread_render(scenes) -> tuple[bytes, float]:
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(_render_on_one_thread, scenes[0])


def test_render_threads_do_not_change_the_pixels(scenes, one_thread_render) -> None:
    """Workers pick their Cycles thread count at run time, so it must not be part of the result."""
    record, obj = scenes[0]
    all_cores = shared_renderer().render(record, obj, resolution=96, samples=2).rgb
    assert one_thread_render[0] == all_cores.tobytes()


@pytest.mark.skipif(process_cpu_count() < 2, reason="on one CPU every render uses all of them")
def test_a_one_thread_renderer_leaves_no_blender_thread_spinning(one_thread_render) -> None:
    """Blender's task pool must be sized for the render threads: a bigger pool keeps a thread
    spinning for good (a core per worker, measured), which starves the other workers."""
    assert one_thread_render[1] < 0.2


def test_the_table_texture_moves_as_the_scene_says(scenes) -> None:
    record, obj = scenes[0]
    renderer = shared_renderer()

    def table(rotation_deg: float, offset_m: tuple[float, float]):
        moved = dataclasses.replace(record, plane_texture={"rotation_deg": rotation_deg,
                                                           "offset_m": list(offset_m)})
        return renderer.render(moved, obj, resolution=64, samples=2)

    base = table(0.0, (0.0, 0.0))
    shifted, turned = table(0.0, (0.05, 0.0)), table(90.0, (0.0, 0.0))
    one_tile = table(360.0, (1.0, -1.0))  # the texture repeats every metre and every full turn
    plane = _erode(~base.mask, 2)
    for other in (shifted, turned):
        assert np.array_equal(other.depth, base.depth)
        assert np.abs(other.rgb.astype(int) - base.rgb)[plane].mean() > 1.0
    assert np.abs(one_tile.rgb.astype(int) - base.rgb)[plane].mean() < 0.5


def test_looks_are_seeded_and_within_bounds() -> None:
    assert draw_look(3) == draw_look(3) and draw_look(3) != draw_look(4)
    for seed in range(50):
        look = draw_look(seed)
        assert 0 <= look.material.metallic <= 0.2 and 0 < look.material.roughness < 1
        assert 45 <= math.degrees(math.asin(look.lighting.sun_direction[2])) <= 85
        assert 0 < look.lighting.sky_strength < 1


def test_render_failure_names_the_scene(scenes) -> None:
    record, obj = scenes[0]
    bad = dataclasses.replace(record, camera=Camera(Intrinsics(64, 64, 100.0, 130.0, 31.5, 31.5),
                                                    record.camera.rotation, record.camera.position))
    with pytest.raises(RenderError, match=record.name):
        shared_renderer().render(bad, obj)


def test_a_bug_while_rendering_is_not_a_render_failure(scenes, monkeypatch) -> None:
    """Our own programming errors propagate as themselves (the run stops on a bug) instead of being
    reported as a scene that cannot be rendered; Blender's own failures are RenderErrors."""
    record, obj = scenes[0]
    renderer = shared_renderer()

    def broken(*args, **kwargs):
        raise TypeError("a bug in our code")

    monkeypatch.setattr(renderer, "_set_camera", broken)
    with pytest.raises(TypeError, match="a bug in our code"):
        renderer.render(record, obj)

    def blender_failure(*args, **kwargs):
        raise RuntimeError("Error: Cycles failed")

    monkeypatch.setattr(renderer, "_set_camera", blender_failure)
    with pytest.raises(RenderError, match=record.name):
        renderer.render(record, obj)


def test_blender_keeps_its_files_in_the_project_cache() -> None:
    shared_renderer()
    assert os.environ["BLENDER_USER_RESOURCES"] == str(blender_user_dir())


def _blender_version_in_child() -> str:
    from jacquard.render.blender import import_bpy

    return import_bpy().app.version_string


def test_a_spawned_worker_imports_blender_after_the_parent_did() -> None:
    """A spawned child inherits the parent's sys.path, Blender's script folders included."""
    shared_renderer()  # bpy is imported here
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        assert pool.apply(_blender_version_in_child) == sys.modules["bpy"].app.version_string


# --- the object's own textures ----------------------------------------------------------------------


def _textured_box(folder: Path, color=(20, 200, 40), suffix: str = ".obj") -> Path:
    """A box whose material is a solid-colour PNG texture (UVs per corner)."""
    folder.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box((0.12, 0.08, 0.05))
    mesh = trimesh.Trimesh(box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(-1, 3),
                           process=False)
    image = Image.fromarray(np.full((8, 8, 3), color, np.uint8))
    material = trimesh.visual.material.SimpleMaterial(image=image, diffuse=(255, 255, 255, 255))
    uv = np.random.default_rng(0).random((36, 2))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    mesh.export(folder / f"box{suffix}")
    return folder / f"box{suffix}"


def _coloured_ball(folder: Path, color=(200, 30, 30)) -> Path:
    """A PLY sphere with per-vertex colours."""
    folder.mkdir(parents=True, exist_ok=True)
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    ball.visual.vertex_colors = np.tile([*color, 255], (len(ball.vertices), 1))
    ball.export(folder / "ball.ply")
    return folder / "ball.ply"


def _file_scene(base: SceneRecord, path: Path):
    ref = ObjectRef("file", path.stem, path=path)
    obj = prepare_object(ref, longest_side=0.12)
    lowest = obj.mesh_vertices[:, 2].min()
    record = dataclasses.replace(base, name=f"0_{path.stem}",
                                 poses=[ObjectPose(np.array([0.0, 0.0, -lowest]), IDENTITY)],
                                 objects=[{**base.object, "ref": ref.to_dict()}])
    return record, obj


@pytest.mark.parametrize(("kind", "channel"), [("obj", 1), ("glb", 1), ("ply", 0)])
def test_the_meshs_own_look_is_rendered(scenes, tmp_path, kind: str, channel: int) -> None:
    path = _coloured_ball(tmp_path) if kind == "ply" else _textured_box(tmp_path, suffix=f".{kind}")
    record, obj = _file_scene(scenes[0][0], path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TextureWarning)
        visual = visual_mesh(ObjectRef.from_dict(record.object["ref"]), obj)
        out = shared_renderer().render(record, obj, resolution=RES, samples=2)
    assert visual.has_own_look
    assert (visual.corner_color is not None) if kind == "ply" else (visual.materials[0].image is not None)
    np.testing.assert_allclose(visual.vertices.min(axis=0), obj.mesh_vertices.min(axis=0), atol=1e-9)
    mean = out.rgb[_erode(out.mask)].astype(float).mean(axis=0)
    others = np.delete(mean, channel)
    assert (mean[channel] > others + 30).all(), mean  # the mesh's green texture / red colours


def test_each_object_in_turn_is_drawn_with_its_own_texture(scenes, tmp_path) -> None:
    # One renderer, textured objects one after the other (as a worker renders them): Cycles'
    # persistent data must never draw an object with the texture of the one before it.
    colours = [(220, 30, 30), (30, 200, 40), (30, 40, 220), (230, 220, 30)] * 2
    renderer = shared_renderer()
    for i, colour in enumerate(colours):
        path = _textured_box(tmp_path / f"box-{i}", color=colour)
        record, obj = _file_scene(scenes[0][0], path)
        record = dataclasses.replace(record, name=f"0_box-{i}")
        obj = dataclasses.replace(obj, name=f"box-{i}", hull_hash=f"box-{i}")
        out = renderer.render(record, obj, resolution=64, samples=1)
        mean = out.rgb[_erode(out.mask)].astype(float).mean(axis=0)
        strong = np.array(colour) > 128  # red, green, blue, yellow (red and green)
        assert mean[strong].min() > mean[~strong].max() + 30, (i, colour, mean)


def test_shapenet_visuals_land_in_the_prepared_frame(tmp_path) -> None:
    """Unit and up/front alignment are applied to the visual mesh as to the geometry."""
    models = tmp_path / "models-OBJ" / "models"
    source = _textured_box(models)
    for f in source.parent.iterdir():  # ShapeNetSem names models by id
        f.rename(f.with_name(f.name.replace("box", "tall")))
    (tmp_path / "metadata.csv").write_text('fullId,up,front,unit\nwss.tall,"0\\,1\\,0","0\\,0\\,1",0.01\n')
    (ref,) = resolve_objects(tmp_path)
    obj = prepare_object(ref, longest_side=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TextureWarning)
        visual = visual_mesh(ref, obj)
    assert visual.materials[0].image is not None
    np.testing.assert_allclose(np.sort(visual.vertices, axis=0)[[0, -1]],
                               np.sort(obj.mesh_vertices, axis=0)[[0, -1]], atol=1e-9)


@pytest.mark.parametrize("damage", ["missing", "broken"])
def test_missing_or_broken_texture_falls_back_with_a_warning(scenes, tmp_path, damage: str) -> None:
    path = _textured_box(tmp_path / damage)
    texture = next(path.parent.glob("*.png"))
    if damage == "missing":
        texture.unlink()
    else:
        texture.write_bytes(b"not a png")
    record, obj = _file_scene(scenes[0][0], path)
    with pytest.warns(TextureWarning, match=texture.name):
        out = shared_renderer().render(record, obj, resolution=64, samples=1)
    assert out.mask.any()
    with pytest.warns(TextureWarning):
        visual = visual_mesh(ObjectRef.from_dict(record.object["ref"]), obj)
    assert visual.materials[0].fallback and not visual.has_own_look


def test_corner_normals_are_smooth_on_curves_and_sharp_on_edges() -> None:
    box = trimesh.creation.box((1, 1, 1))
    normals = corner_normals(box.vertices, box.faces)
    np.testing.assert_allclose(normals, np.repeat(box.face_normals[:, None], 3, axis=1), atol=1e-9)
    cylinder = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=32)
    normals = corner_normals(cylinder.vertices, cylinder.faces)
    side = np.abs(cylinder.face_normals[:, 2]) < 0.1
    radial = cylinder.vertices[cylinder.faces[side]] * [1, 1, 0]
    radial /= np.linalg.norm(radial, axis=-1, keepdims=True)
    assert np.einsum("fci,fci->fc", normals[side], radial).min() > 0.999


# --- IR pairs ------------------------------------------------------------------------------------


def _stereo() -> StereoConfig:
    return StereoConfig(pattern_resolution=256, dots=1500, dot_radius_px=1.0)


def test_projected_pattern_lands_where_the_rig_says(scenes) -> None:
    record, obj = scenes[0]
    camera = record.camera.with_resolution(RES)
    stereo = _stereo()
    left, right = ir_cameras(camera, stereo)
    position, rotation = projector_pose(camera, stereo)
    n, fov, (col, row) = 256, 45.0, (60, 90)  # one bright square, up and left of the centre
    pattern = np.zeros((n, n), np.float32)
    pattern[row - 3 : row + 4, col - 3 : col + 4] = 1.0
    images = shared_renderer().render_ir(record, obj, (left, right), position, rotation, pattern, fov,
                                         power=30.0, samples=2, ambient=0.0)
    f = (n / 2) / math.tan(math.radians(fov) / 2)
    ray = rotation @ np.array([(col - (n - 1) / 2) / f, (row - (n - 1) / 2) / f, 1.0])
    spot = position + ray * (-position[2] / ray[2])
    v, u = np.mgrid[0:RES, 0:RES]
    for image, camera_ in zip(images, (left, right), strict=True):
        assert image.dtype == np.float32 and image.min() >= 0 and image.max() <= 1
        (expected_u, expected_v), _ = camera_.project(spot)
        w = image / image.sum()
        assert abs((w * u).sum() - expected_u) < 0.3 and abs((w * v).sum() - expected_v) < 0.3


def test_ir_brightness_follows_the_documented_formula(scenes) -> None:
    record, obj = scenes[0]
    camera = record.camera.with_resolution(64)
    left, right = ir_cameras(camera, _stereo())
    position, rotation = projector_pose(camera, _stereo())
    power, ambient = 30.0, 0.1
    lit, _ = shared_renderer().render_ir(record, obj, (left, right), position, rotation,
                                         np.ones((32, 32), np.float32), 45.0, power, 4, ambient)
    centre = left.unproject(np.array([31.5, 31.5]), left.plane_depth()[32, 32])
    d = np.linalg.norm(centre - position)
    cos = abs(centre[2] - position[2]) / d
    expected = IR_ALBEDO * (power * cos / (4 * math.pi**2 * d**2) + ambient)
    assert lit[28:36, 28:36].mean() == pytest.approx(expected, rel=0.05)


def test_ir_pair_shows_the_dots_shifted_by_the_plane_disparity(scenes) -> None:
    record, obj = scenes[0]
    stereo = _stereo()
    renderer = shared_renderer()
    left, right = renderer.render_ir_pair(record, obj, stereo, resolution=RES)
    assert left.shape == right.shape == (RES, RES) and left.dtype == np.float32
    cam_l, _ = ir_cameras(record.camera.with_resolution(RES), stereo)
    _, object_mask = MeshRaycaster(obj.mesh_vertices, obj.mesh_faces).render(
        cam_l, (record.pose.position, record.pose.quaternion))
    # Dots: strong local contrast on the table.
    high_pass = left - ndimage.uniform_filter(left, 5)
    table = ndimage.binary_erosion(~object_mask, iterations=6)
    assert high_pass[table].std() > 0.25 * left[table].mean()
    # Disparity on the table rows: right(u - d) = left(u), d = f b / z.
    f = cam_l.intrinsics.fx
    z = cam_l.plane_depth()
    for row in (20, 64, 108):
        cols = np.flatnonzero(table[row - 4 : row + 5].all(axis=0))
        cols = cols[(cols > 30) & (cols < RES - 30)]
        if len(cols) < 20:
            continue
        patch_l = left[row - 4 : row + 5, cols]
        scores = [np.corrcoef(patch_l.ravel(), right[row - 4 : row + 5, cols - d].ravel())[0, 1]
                  for d in range(0, 20)]
        best = int(np.argmax(scores))
        expected = f * stereo.baseline_m / z[row, cols].mean()
        assert abs(best - expected) <= 1.0, (row, best, expected, np.round(scores, 2))
