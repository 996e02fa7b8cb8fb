"""What a scene looks like: the drawn (seeded) object material and lighting, and the Blender node trees.

Drawing is pure numpy (:func:`draw_look`), so a scene's look is a function of its seed alone and can
be tested without Blender. The builders only fill the node trees of datablocks that
``render.blender`` creates and passes in, so this module never imports ``bpy`` itself.

Looks are chosen to resemble real Jacquard: a light-grey, mottled, plaster-like table
(:func:`jacquard.render.table.table_texture`, moved per scene by ``scene.json``'s
``plane_texture``), soft daylight from above with a uniform sky, and objects in plain or lightly
patterned paints.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from jacquard.objects.visuals import SurfaceMaterial, srgb_to_linear

IR_ALBEDO = 0.8  # every surface in the IR images is Lambertian with this albedo
PATTERNS = ("plain", "noise", "stripes")
PATTERN_WEIGHTS = (0.6, 0.2, 0.2)

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class DrawnMaterial:
    """A plausible object material: one colour, or two mixed by a procedural pattern."""

    base_color: RGB  # linear
    second_color: RGB
    pattern: str  # one of PATTERNS
    pattern_scale: float  # features per metre
    roughness: float
    metallic: float


@dataclass(frozen=True)
class Lighting:
    """A sun (direction towards it, strength, angular diameter) plus a uniform sky."""

    sun_direction: tuple[float, float, float]
    sun_strength: float
    sun_angle_deg: float
    sky_strength: float


@dataclass(frozen=True)
class SceneLook:
    material: DrawnMaterial
    lighting: Lighting


def draw_look(seed: int) -> SceneLook:
    """The object's fallback material and the lighting of one scene, from its seed alone."""
    rng = np.random.default_rng(seed)
    return SceneLook(_draw_material(rng), _draw_lighting(rng))


def _paint(rng: np.random.Generator) -> RGB:
    h, s, v = rng.uniform(0, 1), rng.uniform(0.05, 0.85), rng.uniform(0.15, 0.9)
    return tuple(float(c) for c in srgb_to_linear(np.array(colorsys.hsv_to_rgb(h, s, v))))  # type: ignore


def _draw_material(rng: np.random.Generator) -> DrawnMaterial:
    base = _paint(rng)
    second = _paint(rng)
    pattern = str(rng.choice(PATTERNS, p=PATTERN_WEIGHTS))
    return DrawnMaterial(
        base_color=base,
        second_color=second,
        pattern=pattern,
        pattern_scale=float(rng.uniform(8.0, 40.0)),
        roughness=float(rng.uniform(0.25, 0.8)),
        metallic=float(rng.uniform(0.0, 0.2)),
    )


def _draw_lighting(rng: np.random.Generator) -> Lighting:
    """Sun 45–85° high from any azimuth, soft; the table's brightness stays in a Jacquard-like band.

    Cycles units: a uniform sky of strength W lights an open white diffuse surface to radiance W, a
    sun of strength S (irradiance, W/m²) at elevation e to S sin(e) / π.
    """
    elevation = math.radians(rng.uniform(45.0, 85.0))
    azimuth = rng.uniform(0.0, 2 * math.pi)
    direction = (math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
                 math.sin(elevation))
    total = rng.uniform(0.75, 1.0)  # the table's radiance / its albedo
    sky = total * rng.uniform(0.2, 0.4)
    return Lighting(
        sun_direction=direction,
        sun_strength=float(math.pi * (total - sky) / math.sin(elevation)),
        sun_angle_deg=float(rng.uniform(5.0, 20.0)),
        sky_strength=float(sky),
    )


# --- node trees ------------------------------------------------------------------------------------


class _Graph:
    """A node tree emptied and filled in a few lines: ``add`` sets inputs and properties, ``link``."""

    def __init__(self, tree: Any) -> None:
        self.tree = tree
        tree.nodes.clear()

    def add(self, kind: str, inputs: dict[Any, Any] | None = None, **props: Any) -> Any:
        node = self.tree.nodes.new(kind)
        for key, value in props.items():
            setattr(node, key, value)
        for key, value in (inputs or {}).items():
            node.inputs[key].default_value = value
        return node

    def link(self, output: Any, input_: Any) -> None:
        self.tree.links.new(output, input_)

    def mix_color(self, factor: Any, a: Any, b: Any, blend: str = "MIX") -> Any:
        """A colour Mix node (its colour sockets are the 7th and 8th inputs, the 3rd output)."""
        node = self.add("ShaderNodeMix", data_type="RGBA", blend_type=blend)
        for socket, value in ((node.inputs[0], factor), (node.inputs[6], a), (node.inputs[7], b)):
            if isinstance(value, tuple | float | int):
                socket.default_value = value if not isinstance(value, tuple) else (*value[:3], 1.0)
            else:
                self.link(value, socket)
        return node.outputs[2]


PLANE_MAPPING = "plane_texture_mapping"


def build_plane_material(material: Any, image: Any, tile_m: float) -> None:
    """The table: ``image`` (its albedo, a tile ``tile_m`` metres wide) in the plane's coordinates.

    Plaster is close to Lambertian, and a diffuse BSDF costs ~40% less render time than a
    Principled one on a surface that fills most pixels. The mapping node named
    :data:`PLANE_MAPPING` moves the texture per scene (:func:`set_plane_texture`).
    """
    g = _Graph(material.node_tree)
    out = g.add("ShaderNodeOutputMaterial")
    bsdf = g.add("ShaderNodeBsdfDiffuse")
    coords = g.add("ShaderNodeTexCoord")
    mapping = g.add("ShaderNodeMapping", {"Scale": (tile_m, tile_m, 1.0)}, vector_type="TEXTURE",
                    name=PLANE_MAPPING)
    g.link(coords.outputs["Object"], mapping.inputs["Vector"])
    tex = g.add("ShaderNodeTexImage", image=image, interpolation="Linear", extension="REPEAT")
    g.link(mapping.outputs["Vector"], tex.inputs["Vector"])
    g.link(tex.outputs["Color"], bsdf.inputs["Color"])
    g.link(bsdf.outputs["BSDF"], out.inputs["Surface"])


def set_plane_texture(material: Any, plane_texture: dict[str, Any]) -> None:
    """Rotate (degrees, about z) and translate (metres, x y) the table texture, as ``scene.json`` says."""
    mapping = material.node_tree.nodes[PLANE_MAPPING]
    ox, oy = (float(v) for v in plane_texture.get("offset_m", (0.0, 0.0)))
    mapping.inputs["Location"].default_value = (ox, oy, 0.0)
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(float(plane_texture.get(
        "rotation_deg", 0.0))))


def build_drawn_material(material: Any, drawn: DrawnMaterial) -> None:
    """A paint in the object's own coordinates, so the pattern moves with the object."""
    g = _Graph(material.node_tree)
    out = g.add("ShaderNodeOutputMaterial")
    bsdf = g.add("ShaderNodeBsdfPrincipled", {"Roughness": drawn.roughness, "Metallic": drawn.metallic})
    if drawn.pattern == "plain":
        bsdf.inputs["Base Color"].default_value = (*drawn.base_color, 1.0)
    else:
        coords = g.add("ShaderNodeTexCoord")
        if drawn.pattern == "noise":
            tex = g.add("ShaderNodeTexNoise", {"Scale": drawn.pattern_scale, "Detail": 3.0})
            factor = g.add("ShaderNodeMapRange", {"From Min": 0.45, "From Max": 0.55})
        else:
            tex = g.add("ShaderNodeTexWave", {"Scale": drawn.pattern_scale / 4, "Distortion": 1.5},
                        wave_type="BANDS")
            factor = g.add("ShaderNodeMapRange", {"From Min": 0.4, "From Max": 0.6})
        g.link(coords.outputs["Object"], tex.inputs["Vector"])
        g.link(tex.outputs["Factor"], factor.inputs["Value"])
        g.link(g.mix_color(factor.outputs["Result"], drawn.base_color, drawn.second_color),
               bsdf.inputs["Base Color"])
    g.link(bsdf.outputs["BSDF"], out.inputs["Surface"])


def build_surface_material(material: Any, surface: SurfaceMaterial, image: Any | None,
                           uv_layer: str, color_layer: str) -> None:
    """The source mesh's own material: its texture (``image``, a Blender image) or colours."""
    g = _Graph(material.node_tree)
    out = g.add("ShaderNodeOutputMaterial")
    bsdf = g.add("ShaderNodeBsdfPrincipled", {"Roughness": surface.roughness,
                                              "Metallic": surface.metallic})
    if image is not None:
        uv = g.add("ShaderNodeUVMap", uv_map=uv_layer)
        tex = g.add("ShaderNodeTexImage", image=image, interpolation="Linear", extension="REPEAT")
        g.link(uv.outputs["UV"], tex.inputs["Vector"])
        color = tex.outputs["Color"]
        if tuple(surface.base_color[:3]) != (1.0, 1.0, 1.0):
            color = g.mix_color(1.0, color, tuple(surface.base_color[:3]), blend="MULTIPLY")
        g.link(color, bsdf.inputs["Base Color"])
    elif surface.use_colors:
        attr = g.add("ShaderNodeVertexColor", layer_name=color_layer)
        g.link(attr.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = surface.base_color
    g.link(bsdf.outputs["BSDF"], out.inputs["Surface"])


def build_ir_material(material: Any) -> None:
    """What every surface is in IR: a grey Lambertian (the override of IR renders)."""
    g = _Graph(material.node_tree)
    out = g.add("ShaderNodeOutputMaterial")
    bsdf = g.add("ShaderNodeBsdfDiffuse", {"Color": (IR_ALBEDO, IR_ALBEDO, IR_ALBEDO, 1.0)})
    g.link(bsdf.outputs["BSDF"], out.inputs["Surface"])


def build_world(world: Any) -> Any:
    """A uniform sky; returns the Background node whose strength the renderer sets per scene."""
    g = _Graph(world.node_tree)
    out = g.add("ShaderNodeOutputWorld")
    background = g.add("ShaderNodeBackground", {"Color": (1.0, 1.0, 1.0, 1.0), "Strength": 0.0})
    g.link(background.outputs["Background"], out.inputs["Surface"])
    return background


PROJECTOR_GAIN = "projector_gain"
PROJECTOR_IMAGE = "projector_image"


def build_projector(light: Any) -> None:
    """A spot light whose colour is an image (:func:`set_projector_image`) seen through a pinhole.

    Blender lights look along their local −Z with +Y up; for a ray leaving the light in local
    direction (X, Y, Z), the pattern's normalised coordinates are ``a = −X/Z`` (right) and
    ``b = Y/Z`` (down), as an OpenCV camera at the light's pose would see them. The image holds the
    pattern with its top row last (Blender's v goes up), so ``u = 0.5 + k a``, ``v = 0.5 − k b``
    with ``k = 1 / (2 tan(fov / 2))``, set by :func:`set_projector_fov`. Outside the pattern the
    texture is black (``CLIP``).
    """
    light.use_nodes = True
    g = _Graph(light.node_tree)
    out = g.add("ShaderNodeOutputLight")
    emission = g.add("ShaderNodeEmission", {"Strength": 1.0})
    coords = g.add("ShaderNodeTexCoord")
    xyz = g.add("ShaderNodeSeparateXYZ")
    g.link(coords.outputs["Normal"], xyz.inputs["Vector"])
    gain = g.add("ShaderNodeValue", name=PROJECTOR_GAIN)
    uv = g.add("ShaderNodeCombineXYZ")
    for axis in ("X", "Y"):
        ratio = g.add("ShaderNodeMath", operation="DIVIDE")
        g.link(xyz.outputs[axis], ratio.inputs[0])
        g.link(xyz.outputs["Z"], ratio.inputs[1])
        scaled = g.add("ShaderNodeMath", operation="MULTIPLY")
        g.link(ratio.outputs[0], scaled.inputs[0])
        g.link(gain.outputs[0], scaled.inputs[1])
        # u = 0.5 − k X/Z and v = 0.5 − k Y/Z (see the docstring)
        shifted = g.add("ShaderNodeMath", {1: -1.0, 2: 0.5}, operation="MULTIPLY_ADD")
        g.link(scaled.outputs[0], shifted.inputs[0])
        g.link(shifted.outputs[0], uv.inputs[axis])
    tex = g.add("ShaderNodeTexImage", interpolation="Linear", extension="CLIP", name=PROJECTOR_IMAGE)
    g.link(uv.outputs["Vector"], tex.inputs["Vector"])
    g.link(tex.outputs["Color"], emission.inputs["Color"])
    g.link(emission.outputs["Emission"], out.inputs["Surface"])


def set_projector_image(light: Any, image: Any) -> None:
    """Project ``image``. A new image datablock, not new pixels: Cycles' persistent data only
    notices the pattern changed when the node's image does."""
    light.node_tree.nodes[PROJECTOR_IMAGE].image = image


def set_projector_fov(light: Any, fov_deg: float) -> None:
    """Square pattern of full field of view ``fov_deg``; the spot cone just covers its corners."""
    half = math.radians(fov_deg) / 2
    light.node_tree.nodes[PROJECTOR_GAIN].outputs[0].default_value = 1.0 / (2.0 * math.tan(half))
    light.spot_size = min(math.pi, 2.0 * math.atan(math.sqrt(2.0) * math.tan(half)) + 1e-3)
