"""Cycles rendering of a scene record: RGB, planar depth and object mask; IR pairs under a dot projector.

One Blender (``bpy`` as a module) lives per process and is reused from scene to scene: the factory
scene is reset once, the table, sun, sky, camera and projector are built once, and each scene only
swaps the object's mesh (when the object changes), its materials, the lights' values and the camera.
Persistent data keeps Cycles' scene between renders, so a swap costs a resync, not a restart.

Everything comes from the :class:`~jacquard.scene.SceneRecord` (and the prepared object it rebuilds):
camera, object pose, table texture transform and a seed that draws the object's fallback material
and the lighting (:func:`jacquard.render.materials.draw_look`), so a scene re-renders identically.

Passes are read from a multi-layer OpenEXR that Cycles writes into a private temporary folder:
``Combined`` (denoised RGB, linear, encoded to sRGB here exactly as Blender's *Standard* view
transform does), ``Depth`` (Cycles' camera-space z: planar depth, as Jacquard stores) and
``Object Index``. Cycles writes depth and index from the first sample of each pixel, which it sends
through the pixel centre (measured: depth within 1 µm of the ray caster, identical masks), so they
come free with the RGB render and agree with the ray caster and annotation.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import hashlib
import logging
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from jacquard.camera import Camera
from jacquard.config.render import RenderConfig, StereoConfig
from jacquard.cpus import cpus_limited, process_cpu_count
from jacquard.errors import JacquardError
from jacquard.objects.source import ObjectRef
from jacquard.objects.types import PreparedObject, as_objects
from jacquard.objects.visuals import VisualMesh, visual_mesh
from jacquard.raycast import pose_matrix
from jacquard.render import materials as looks
from jacquard.render.rig import dot_pattern, ir_cameras, projector_pose
from jacquard.render.table import TABLE_TILE_M, linear_to_srgb8, table_texture
from jacquard.scene import SceneRecord
from jacquard.seeds import derive_seed, recorded_seed

log = logging.getLogger(__name__)

OBJECT_PASS_INDEX = 1
PLANE_SIZE_M = 20.0  # the table: far larger than any view of it
SENSOR_MM = 36.0  # Blender sensor size along the fitted image side; any value gives the same image
GPU_BACKENDS = ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI")  # tried in this order
_CV_TO_BLENDER = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes → Blender's (−Z forward, +Y up)


class UnrenderableScene(ValueError):
    """What a scene asks for that Blender cannot render (raised inside rendering, reported as
    :class:`RenderError` naming the scene)."""


# Failures of rendering itself: Blender's (RuntimeError from bpy, Cycles, OpenImageIO), the file
# system's, and scenes Blender cannot render. Anything else raised while rendering is a bug in our
# code and propagates as itself, so the run stops on it (``pipeline.failures``) instead of failing
# every scene with a RenderError.
RENDER_FAILURES = (RuntimeError, OSError, UnrenderableScene)


@dataclass
class _Slot:
    """One object of the Blender scene: its Blender object, the materials and images made for it,
    and which prepared object (``key``) and drawn fallback material it shows now."""

    object: Any
    materials: list[Any] = field(default_factory=list)
    images: list[Any] = field(default_factory=list)
    key: tuple | None = None
    visual: VisualMesh | None = None
    drawn: Any = None


class RenderError(JacquardError):
    """A scene could not be rendered; the message names the scene."""

    def __init__(self, scene: str, message: str) -> None:
        self.scene = scene
        self.reason = message
        super().__init__(f"{scene}: rendering failed: {message}")


@dataclass
class RenderResult:
    rgb: np.ndarray  # uint8 (H, W, 3), sRGB
    depth: np.ndarray  # float32 (H, W), planar z-depth in metres
    mask: np.ndarray  # bool (H, W), the object
    seconds: dict[str, float] = field(default_factory=dict)


# --- pure conversions (no Blender needed) --------------------------------------------------------


@dataclass(frozen=True)
class BlenderCamera:
    """A jacquard camera in Blender's terms (see :func:`blender_camera`)."""

    matrix_world: np.ndarray  # 4×4
    lens_mm: float
    sensor_mm: float
    sensor_fit: Literal["HORIZONTAL", "VERTICAL"]
    shift_x: float
    shift_y: float
    width: int
    height: int


def blender_camera(camera: Camera) -> BlenderCamera:
    """Pose, focal length and principal point of a pinhole camera as a Blender camera.

    Blender cameras look along their −Z with +Y up, so their rotation is ``R_cv · diag(1, −1, −1)``.
    The focal length is set through the sensor size along the longer image side (``fx`` pixels =
    ``lens / sensor · size``), and the principal point through the lens shift, which Blender counts in
    units of that side. Pixel centres: jacquard's pixel ``u`` is Blender's ``u + 0.5``.
    """
    k = camera.intrinsics
    if abs(k.fx - k.fy) > 1e-6 * k.fx:
        raise UnrenderableScene(f"Blender cameras have square pixels; this camera has fx={k.fx}, fy={k.fy}")
    horizontal = k.width >= k.height
    size = k.width if horizontal else k.height
    matrix = np.eye(4)
    matrix[:3, :3] = camera.rotation @ _CV_TO_BLENDER
    matrix[:3, 3] = camera.position
    return BlenderCamera(
        matrix_world=matrix,
        lens_mm=k.fx * SENSOR_MM / size,
        sensor_mm=SENSOR_MM,
        sensor_fit="HORIZONTAL" if horizontal else "VERTICAL",
        shift_x=((k.width - 1) / 2.0 - k.cx) / size,
        shift_y=(k.cy - (k.height - 1) / 2.0) / size,
        width=k.width,
        height=k.height,
    )


def render_seed(record: SceneRecord) -> int:
    """The seed of a scene's look: ``seeds["render"]`` when recorded, else derived from its name."""
    return recorded_seed(record.seeds, record.name, "render")


# --- Blender and its files -----------------------------------------------------------------------


def blender_user_dir() -> Path:
    """Where Blender keeps its user files: the project cache, not ``~/.config/blender``."""
    from jacquard.objects.decompose import default_cache_dir

    return default_cache_dir().parent / "blender"


def _drop_inherited_blender_paths() -> None:
    """Remove Blender's script folders from ``sys.path`` before a first import of ``bpy``.

    A spawned process starts with its parent's ``sys.path``; once the parent imported ``bpy``, that
    holds Blender's script folders, whose inner ``bpy`` package shadows the real module
    ("No module named '_bpy'"). Importing ``bpy`` puts them back.
    """
    user = str(blender_user_dir())

    def blender_owned(entry: str) -> bool:
        parts = Path(entry).parts
        inside_bpy = any(parts[i] == "bpy" and parts[i + 2] == "scripts" for i in range(len(parts) - 2))
        return inside_bpy or entry.startswith(user)

    sys.path[:] = [p for p in sys.path if not blender_owned(p)]


_task_pool_cpus: int | None = None  # the CPUs Blender's task pool was sized for, when we imported it


def import_bpy(threads: int = 0) -> Any:
    """``bpy``, with its user folder in the project cache when this is its first import.

    ``threads`` (0: all the process's CPUs) sizes Blender's task pool on a first import. Blender
    sizes that pool once, from the CPUs the process may use at import; when Cycles then renders on
    fewer threads than the pool has, one pool thread spins for the rest of the process (a whole
    core, measured here), and N workers sharing a machine lose that core to each other. So a worker
    given fewer cores imports Blender with the process briefly restricted to that many CPUs.
    """
    global _task_pool_cpus
    first = "bpy" not in sys.modules
    if first:
        _drop_inherited_blender_paths()
        os.environ.setdefault("BLENDER_USER_RESOURCES", str(blender_user_dir()))
    elif "BLENDER_USER_RESOURCES" not in os.environ:
        log.debug("bpy was imported before jacquard: Blender keeps its user files in ~/.config/blender")
    try:
        with cpus_limited(threads if first else 0):
            import bpy
    except ImportError as exc:
        raise JacquardError("rendering needs Blender as a Python module: pip install 'bpy==5.0.*'") from exc
    if first:
        _task_pool_cpus = min(threads or process_cpu_count(), process_cpu_count())
    elif threads and _task_pool_cpus and threads < _task_pool_cpus:
        log.warning("Blender's task pool was sized for %d CPUs when it was imported; rendering on %d "
                    "threads keeps one of its threads spinning on a core", _task_pool_cpus, threads)
    return bpy


def _openimageio() -> Any:
    """OpenImageIO, which the bpy wheel ships in its own Python folder (not on ``sys.path``)."""
    try:
        import OpenImageIO
    except ImportError:
        bpy = import_bpy()
        sites = sorted((Path(bpy.__file__).resolve().parents[3] / "python" / "lib").glob(
            "python3*/site-packages"))
        sys.path.extend(str(p) for p in sites)
        try:
            import OpenImageIO
        except ImportError as exc:
            raise JacquardError("cannot find OpenImageIO (shipped with bpy) to read Cycles' passes") from exc
        finally:
            for p in sites:
                with contextlib.suppress(ValueError):
                    sys.path.remove(str(p))
    return OpenImageIO


def read_exr_layers(path: Path) -> dict[str, np.ndarray]:
    """Every channel of a (multi-part) OpenEXR as float32 (H, W) arrays, keyed ``"Pass.Channel"``."""
    oiio = _openimageio()
    image = oiio.ImageInput.open(str(path))
    if image is None:
        raise RuntimeError(f"cannot read {path}: {oiio.geterror()}")
    layers: dict[str, np.ndarray] = {}
    try:
        part = 0
        while image.seek_subimage(part, 0):
            spec = image.spec()
            pixels = np.asarray(image.read_image(part, 0, 0, spec.nchannels, "float"), dtype=np.float32)
            pixels = pixels.reshape(spec.height, spec.width, spec.nchannels)
            for i, name in enumerate(spec.channelnames):
                layers[name.split(".", 1)[1] if name.count(".") >= 2 else name] = pixels[..., i]
            part += 1
    finally:
        image.close()
    return layers


def _fast_tmp() -> str | None:
    shm = Path("/dev/shm")
    return str(shm) if shm.is_dir() and os.access(shm, os.W_OK) else None


_ACTIVE: BlenderRenderer | None = None


class BlenderRenderer:
    """The process's Blender, set up once and reused for every scene (see the module docstring).

    Blender is one per process: creating a renderer resets it, and an older renderer is closed.
    """

    def __init__(self, config: RenderConfig | None = None) -> None:
        global _ACTIVE
        self.config = config or RenderConfig()
        self._bpy = import_bpy(self.config.threads)
        if _ACTIVE is not None:
            _ACTIVE.close()
        self._tmp = Path(tempfile.mkdtemp(prefix="jacquard-blender-", dir=_fast_tmp()))
        self._log = self._tmp / "blender.log"
        self._closed = False
        self._slots: list[_Slot] = []
        self._pattern_key: str | None = None
        atexit.register(self.close)
        with self._blender_output():
            self._build_scene()
            self.device = self._select_device()
        log.info("Cycles renders on %s", self.device)
        _ACTIVE = self

    # --- lifetime ---------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """True once closed, by :meth:`close` or by a newer renderer of this process."""
        return self._closed

    def close(self) -> None:
        global _ACTIVE
        if self._closed:
            return
        self._closed = True
        shutil.rmtree(self._tmp, ignore_errors=True)
        if _ACTIVE is self:
            _ACTIVE = None

    def __enter__(self) -> BlenderRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self, scene: str) -> None:
        if self._closed:
            raise RenderError(scene, "this BlenderRenderer is closed (a newer one replaced it?)")

    # --- public rendering -------------------------------------------------------------------------
    def render(self, record: SceneRecord, obj: PreparedObject | Sequence[PreparedObject],
               resolution: int | None = None, samples: int | None = None) -> RenderResult:
        """RGB (denoised), planar depth and object mask (all objects) of a scene, at ``resolution`` px
        if given. ``obj``: the scene's object, or its objects in the record's order."""
        self._check_open(record.name)
        seconds: dict[str, float] = {}
        try:
            t0 = time.perf_counter()
            camera = _camera_at(record.camera, resolution)
            look = looks.draw_look(render_seed(record))
            self._set_objects(record, obj, look)
            self._set_camera(camera)
            self._set_rgb_state(record, look, samples or self.config.samples)
            seconds["sync"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            layers = self._render_layers()
            seconds["rgb"] = time.perf_counter() - t0
        except RENDER_FAILURES as exc:
            raise RenderError(record.name, f"{type(exc).__name__}: {exc}") from exc
        rgb = np.stack([layers[f"Combined.{c}"] for c in "RGB"], axis=-1)
        return RenderResult(
            rgb=linear_to_srgb8(rgb),
            depth=layers["Depth.Z"].astype(np.float32),
            mask=np.rint(layers["Object Index.X"]) == OBJECT_PASS_INDEX,
            seconds=seconds,
        )

    def render_ir(self, record: SceneRecord, obj: PreparedObject | Sequence[PreparedObject],
                  cameras: tuple[Camera, Camera], projector_position: np.ndarray,
                  projector_rotation: np.ndarray, pattern: np.ndarray, fov_deg: float, power: float,
                  samples: int = 4, ambient: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
        """Left and right IR images (float32 (H, W) in [0, 1], not denoised) under the dot projector.

        The projector is a spot light (radius 0, hard edge, shadows) at ``projector_position`` with
        ``projector_rotation`` (columns: x right, y down, z forward, as cameras) that projects
        ``pattern`` (float (H, W) in [0, 1], row 0 at the top; kept to 8 bits) over a square of
        ``fov_deg`` full angle with ``power`` Blender watts. Every surface is Lambertian with albedo
        ρ = :data:`~jacquard.render.materials.IR_ALBEDO`; a uniform sky of radiance ``ambient``
        stands for ambient IR. Image values are Cycles' linear radiance, clipped to [0, 1]: a
        surface at distance d from the projector, lit at incidence θ by pattern value p, reads
        ``ρ (p · power · cos θ / (4π² d²) + ambient · sky visibility)`` plus interreflections
        (with the defaults, 30 W at 1.5 m: about 0.27 on a full dot).
        """
        self._check_open(record.name)
        try:
            look = looks.draw_look(render_seed(record))
            self._set_objects(record, obj, look)
            self._set_ir_state(record, projector_position, projector_rotation, pattern, fov_deg, power,
                               samples, ambient)
            images = []
            for camera in cameras:
                self._set_camera(camera)
                layers = self._render_layers()
                gray = (layers["Combined.R"] + layers["Combined.G"] + layers["Combined.B"]) / 3.0
                images.append(np.clip(gray, 0.0, 1.0).astype(np.float32))
        except RENDER_FAILURES as exc:
            raise RenderError(record.name, f"IR: {type(exc).__name__}: {exc}") from exc
        return images[0], images[1]

    def render_ir_pair(self, record: SceneRecord, obj: PreparedObject | Sequence[PreparedObject],
                       stereo: StereoConfig | None = None, pattern: np.ndarray | None = None,
                       resolution: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`render_ir` with the rig of ``stereo`` around the scene camera (pattern seed 0)."""
        stereo = stereo or StereoConfig()
        camera = _camera_at(record.camera, resolution)
        position, rotation = projector_pose(camera, stereo)
        pattern = dot_pattern(stereo, 0) if pattern is None else pattern
        return self.render_ir(record, obj, ir_cameras(camera, stereo), position, rotation, pattern,
                              stereo.projector_fov_deg, stereo.projector_power_w, stereo.samples,
                              stereo.ambient)

    # --- the fixed scene --------------------------------------------------------------------------
    def _build_scene(self) -> None:
        bpy = self._bpy
        bpy.context.preferences.use_preferences_save = False
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        self._scene = scene
        scene.render.engine = "CYCLES"
        render = scene.render
        render.resolution_percentage = 100
        render.pixel_aspect_x = render.pixel_aspect_y = 1.0
        render.use_persistent_data = True
        render.use_compositing = False
        render.use_sequencer = False
        render.film_transparent = False
        render.threads_mode = "FIXED" if self.config.threads else "AUTO"
        if self.config.threads:
            render.threads = self.config.threads
        settings = render.image_settings
        settings.media_type = "MULTI_LAYER_IMAGE"
        settings.color_depth = "32"
        settings.exr_codec = "NONE"  # the file lives a moment in memory; compressing it costs time
        scene.view_settings.view_transform = "Standard"
        scene.view_settings.look = "None"
        cycles = scene.cycles
        cycles.use_adaptive_sampling = False
        cycles.use_animated_seed = False
        bounces = self.config.max_bounces
        cycles.max_bounces = bounces
        cycles.diffuse_bounces = cycles.glossy_bounces = bounces
        cycles.transmission_bounces = cycles.transparent_max_bounces = bounces
        cycles.volume_bounces = 0
        cycles.denoiser = "OPENIMAGEDENOISE"
        cycles.denoising_prefilter = self.config.denoise_prefilter
        cycles.denoising_quality = self.config.denoise_quality
        layer = scene.view_layers[0]
        layer.use_pass_z = True
        layer.use_pass_object_index = True
        layer.cycles.denoising_store_passes = False
        self._layer = layer
        scene.render.filepath = str(self._tmp / "passes.exr")

        world = bpy.data.worlds.new("sky")
        scene.world = world
        self._sky = looks.build_world(world)

        plane_mesh = bpy.data.meshes.new("table")
        h = PLANE_SIZE_M / 2
        plane_mesh.from_pydata([(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)], [], [(0, 1, 2, 3)])
        self._plane_material = bpy.data.materials.new("table")
        grey = table_texture(blender_user_dir().parent / "textures")
        table_image = _make_image(bpy, "table", np.dstack([grey, grey, grey, np.full_like(grey, 255)]))
        looks.build_plane_material(self._plane_material, table_image, TABLE_TILE_M)
        plane_mesh.materials.append(self._plane_material)
        self._plane = self._link(bpy.data.objects.new("table", plane_mesh))

        self._add_slot()

        cam = bpy.data.cameras.new("camera")
        cam.clip_start, cam.clip_end = 0.01, 100.0
        self._camera = self._link(bpy.data.objects.new("camera", cam))
        scene.camera = self._camera

        self._sun = self._link(bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN")))

        spot = bpy.data.lights.new("projector", "SPOT")
        spot.shadow_soft_size = 0.0
        spot.spot_blend = 0.0
        spot.use_shadow = True
        spot.use_soft_falloff = False
        spot.show_cone = False
        self._pattern_image: Any = None
        looks.build_projector(spot)
        self._projector = self._link(bpy.data.objects.new("projector", spot))
        self._projector.hide_render = True

        self._ir_material = bpy.data.materials.new("ir")
        looks.build_ir_material(self._ir_material)

    def _link(self, obj: Any) -> Any:
        self._scene.collection.objects.link(obj)
        return obj

    def _select_device(self) -> str:
        """A GPU backend when Cycles finds a device for one, else the CPU; returns its description."""
        cycles = self._scene.cycles
        cycles.device = "CPU"
        cycles.denoising_use_gpu = False
        if self.config.device == "cpu":
            return "CPU"
        prefs = self._bpy.context.preferences.addons["cycles"].preferences
        for backend in GPU_BACKENDS:
            try:
                prefs.compute_device_type = backend
                prefs.refresh_devices()
            except (TypeError, RuntimeError, AttributeError):
                continue  # a backend this build or platform does not have
            gpus = [d for d in prefs.devices if d.type == backend]
            if gpus:
                for device in prefs.devices:
                    device.use = device.type == backend
                cycles.device = "GPU"
                cycles.denoising_use_gpu = True
                return f"{backend} ({', '.join(d.name for d in gpus)})"
        prefs.compute_device_type = "NONE"
        return "CPU"

    # --- per scene --------------------------------------------------------------------------------
    def _add_slot(self) -> _Slot:
        """A new (empty) object of the scene; every object has the mask's pass index."""
        bpy = self._bpy
        name = "object" if not self._slots else f"object-{len(self._slots)}"
        slot = _Slot(self._link(bpy.data.objects.new(name, bpy.data.meshes.new(name))))
        slot.object.pass_index = OBJECT_PASS_INDEX
        self._slots.append(slot)
        return slot

    def _set_objects(self, record: SceneRecord, objects: PreparedObject | Sequence[PreparedObject],
                     look: looks.SceneLook) -> None:
        """The scene's objects at their recorded poses, one slot each (slots left over are hidden).
        The first object's fallback material is the scene look's; another's is drawn from the
        scene's render seed and its index."""
        objects = as_objects(objects)
        while len(self._slots) < len(objects):
            self._add_slot()
        for i, (slot, obj, entry, pose) in enumerate(zip(self._slots, objects, record.objects, record.poses,
                                                         strict=False)):
            drawn = look.material if i == 0 else looks.draw_look(
                derive_seed(render_seed(record), "object", i)).material
            self._set_object(slot, entry, obj, drawn)
            slot.object.matrix_world = _matrix(pose_matrix((pose.position, pose.quaternion)))
            slot.object.hide_render = False
        for slot in self._slots[len(objects):]:
            slot.object.hide_render = True

    def _set_object(self, slot: _Slot, entry: dict, obj: PreparedObject, drawn: Any) -> None:
        """Swap the object's mesh into its slot when the slot showed another; its fallback
        material when that changed."""
        key = (obj.name, obj.source, obj.hull_hash, float(obj.extra.get("longest_side", 0.0)))
        if key != slot.key:
            slot.key = None
            ref = ObjectRef.from_dict(obj.extra.get("ref") or entry["ref"])
            slot.visual = visual_mesh(ref, obj)
            slot.drawn = None
            self._load_object(slot, slot.visual)
            slot.key = key
        assert slot.visual is not None
        if drawn != slot.drawn:  # rebuilt shaders cost a recompile: only when they change
            for material, surface in zip(slot.materials, slot.visual.materials, strict=True):
                if surface.fallback:
                    looks.build_drawn_material(material, drawn)
            slot.drawn = drawn

    def _load_object(self, slot: _Slot, visual: VisualMesh) -> None:
        """The new object's mesh, materials and textures, in place of the slot's old one's.

        Cycles' persistent data knows an image by its datablock's address, and a new texture is
        often allocated where an earlier object's was freed: it would be taken for that one and the
        object drawn with an earlier object's texture. So the persistent data is dropped here (the
        property's update frees it), once per object; the object's other scenes keep it."""
        bpy = self._bpy
        self._scene.render.use_persistent_data = False
        self._scene.render.use_persistent_data = True
        for old in slot.materials:
            bpy.data.materials.remove(old)
        for old in slot.images:
            bpy.data.images.remove(old)
        slot.materials, slot.images = [], []
        old_mesh = slot.object.data
        slot.object.data = _make_mesh(bpy, visual)
        bpy.data.meshes.remove(old_mesh)
        prefix = slot.object.name
        for i, surface in enumerate(visual.materials):
            material = bpy.data.materials.new(f"{prefix}-{i}")
            if not surface.fallback:
                image = None
                if surface.image is not None:
                    image = _make_image(bpy, f"{prefix}-{i}", surface.image)
                    slot.images.append(image)
                looks.build_surface_material(material, surface, image, "UVMap", "Col")
            slot.object.data.materials.append(material)
            slot.materials.append(material)

    def _set_camera(self, camera: Camera) -> None:
        b = blender_camera(camera)
        render = self._scene.render
        render.resolution_x, render.resolution_y = b.width, b.height
        data = self._camera.data
        data.type = "PERSP"
        data.sensor_fit = b.sensor_fit
        data.sensor_width = data.sensor_height = b.sensor_mm
        data.lens = b.lens_mm
        data.shift_x, data.shift_y = b.shift_x, b.shift_y
        self._camera.matrix_world = _matrix(b.matrix_world)

    def _set_rgb_state(self, record: SceneRecord, look: looks.SceneLook, samples: int) -> None:
        cycles = self._scene.cycles
        cycles.samples = samples
        cycles.seed = render_seed(record) % 2**31
        cycles.use_denoising = self.config.denoise
        cycles.filter_width = self.config.filter_width_px
        self._layer.material_override = None
        self._projector.hide_render = True
        light = look.lighting
        self._sun.hide_render = False
        self._sun.data.energy = light.sun_strength
        self._sun.data.angle = np.radians(light.sun_angle_deg)
        self._sun.matrix_world = _matrix(_aim_minus_z(-np.asarray(light.sun_direction)))
        self._sky.inputs["Strength"].default_value = light.sky_strength
        looks.set_plane_texture(self._plane_material, record.plane_texture)

    def _set_ir_state(self, record: SceneRecord, position: np.ndarray, rotation: np.ndarray,
                      pattern: np.ndarray, fov_deg: float, power: float, samples: int,
                      ambient: float) -> None:
        cycles = self._scene.cycles
        cycles.samples = samples
        cycles.seed = render_seed(record) % 2**31
        cycles.use_denoising = False
        cycles.filter_width = self.config.filter_width_px
        self._layer.material_override = self._ir_material
        self._sun.hide_render = True
        self._sky.inputs["Strength"].default_value = float(ambient)
        self._set_pattern(pattern)
        spot = self._projector.data
        spot.energy = float(power)
        looks.set_projector_fov(spot, fov_deg)
        pose = np.eye(4)
        pose[:3, :3] = np.asarray(rotation, dtype=float) @ _CV_TO_BLENDER
        pose[:3, 3] = np.asarray(position, dtype=float)
        self._projector.matrix_world = _matrix(pose)
        self._projector.hide_render = False

    def _set_pattern(self, pattern: np.ndarray) -> None:
        pattern = np.ascontiguousarray(pattern, dtype=np.float32)
        if pattern.ndim != 2:
            raise UnrenderableScene(f"the projector pattern must be a 2-D grey image, not {pattern.shape}")
        key = hashlib.blake2b(pattern.tobytes(), digest_size=16).hexdigest() + str(pattern.shape)
        if key == self._pattern_key:
            return
        self._pattern_key = None
        h, w = pattern.shape
        # 8-bit: the pattern is drawn in 8 bits anyway, and a quarter of the memory of a float image
        image = self._bpy.data.images.new("pattern", w, h, float_buffer=False)
        image.colorspace_settings.name = "Non-Color"
        rgba = np.repeat(np.flipud(pattern)[..., None], 4, axis=-1)
        rgba[..., 3] = 1.0
        image.pixels.foreach_set(rgba.ravel())
        image.update()
        looks.set_projector_image(self._projector.data, image)
        if self._pattern_image is not None:
            self._bpy.data.images.remove(self._pattern_image)
        self._pattern_image = image
        self._pattern_key = key

    # --- rendering --------------------------------------------------------------------------------
    def _render_layers(self) -> dict[str, np.ndarray]:
        path = Path(self._scene.render.filepath)
        path.unlink(missing_ok=True)
        with self._blender_output():
            result = self._bpy.ops.render.render(write_still=True)
        if "FINISHED" not in result or not path.is_file():
            raise RuntimeError(f"Cycles did not finish ({result}); Blender said: {self._log_tail()}")
        return read_exr_layers(path)

    @contextlib.contextmanager
    def _blender_output(self) -> Iterator[None]:
        """Blender's own prints (progress lines, warnings) go to a log file, not the terminal.

        The log holds the last operation only, so a failure can quote what Blender said about it.
        """
        sys.stdout.flush()
        saved = os.dup(1)
        try:
            with open(self._log, "wb") as f:
                os.dup2(f.fileno(), 1)
            yield
        finally:
            _flush_c_stdio()
            os.dup2(saved, 1)
            os.close(saved)

    def _log_tail(self, lines: int = 5) -> str:
        try:
            text = self._log.read_text(errors="replace").strip().splitlines()
        except OSError:
            return "(no log)"
        return " | ".join(text[-lines:]) or "(nothing)"


# --- helpers -------------------------------------------------------------------------------------


def _flush_c_stdio() -> None:
    """Flush C-level stdout (Blender prints through it) before fd 1 is switched back."""
    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


def _camera_at(camera: Camera, resolution: int | None) -> Camera:
    if resolution is None or resolution == camera.width:
        return camera
    return camera.with_resolution(resolution, round(resolution * camera.height / camera.width))


def _matrix(m: np.ndarray) -> Any:
    from mathutils import Matrix

    return Matrix([list(map(float, row)) for row in np.asarray(m, dtype=float)])


def _aim_minus_z(direction: np.ndarray) -> np.ndarray:
    """A 4×4 rotation whose −Z axis points along ``direction`` (how Blender lights shine)."""
    forward = np.asarray(direction, dtype=float)
    forward = forward / np.linalg.norm(forward)
    helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, -forward)
    x /= np.linalg.norm(x)
    y = np.cross(-forward, x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, y, -forward])
    return t


def _make_mesh(bpy: Any, visual: VisualMesh) -> Any:
    """A Blender mesh with the visual's triangles, UVs, colours, material slots and shading normals."""
    faces = np.asarray(visual.faces, dtype=np.int64)
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[keep]
    m = len(faces)
    mesh = bpy.data.meshes.new("object")
    mesh.vertices.add(len(visual.vertices))
    mesh.vertices.foreach_set("co", np.asarray(visual.vertices, dtype=np.float32).ravel())
    mesh.loops.add(3 * m)
    mesh.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
    mesh.polygons.add(m)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * m, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    if visual.face_material is not None:
        mesh.polygons.foreach_set("material_index", np.asarray(visual.face_material)[keep].astype(np.int32))
    if visual.corner_uv is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        layer.uv.foreach_set("vector", np.asarray(visual.corner_uv[keep], dtype=np.float32).ravel())
    if visual.corner_color is not None:
        colors = mesh.color_attributes.new("Col", "FLOAT_COLOR", "CORNER")
        colors.data.foreach_set("color", np.asarray(visual.corner_color[keep], dtype=np.float32).ravel())
    mesh.shade_smooth()
    if visual.corner_normals is not None:
        mesh.normals_split_custom_set(np.asarray(visual.corner_normals[keep]).reshape(-1, 3))
    return mesh


def _make_image(bpy: Any, name: str, rgba: np.ndarray) -> Any:
    """A Blender (sRGB, 8-bit) image from an (H, W, 4) uint8 array whose row 0 is the top."""
    h, w = rgba.shape[:2]
    image = bpy.data.images.new(name, w, h, alpha=True)
    image.pixels.foreach_set((np.flipud(rgba).astype(np.float32) / 255.0).ravel())
    image.update()
    return image
