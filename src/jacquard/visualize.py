"""Pictures of scenes: grasp rectangles drawn on the RGB image beside depth and mask panels."""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from jacquard.errors import DataError
from jacquard.formats.jacquard import (
    STEREO_INVALID,
    JacquardDataset,
    JacquardScene,
    dataset_camera,
    group_grasps,
    open_scene,
)
from jacquard.grasp import Grasp

# Anchor colours of a perceptually ordered dark-blue → yellow map (viridis' published endpoints).
_DEPTH_ANCHORS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float
)
_INVALID_COLOUR = (0, 0, 0)

# Grasps drawn by outcome: `jacquard evaluate --show` pictures and the service's scene images.
SUCCESS_COLOUR = (40, 220, 40)  # a correct rectangle, a successful trial
FAILURE_COLOUR = (230, 30, 30)
UNKNOWN_COLOUR = (250, 200, 0)  # not judged, or no outcome yet
OUTCOME_COLOURS = {"ok": SUCCESS_COLOUR, "fail": FAILURE_COLOUR}
OUTLINE_COLOUR = (0, 0, 0)


def colorize(values: np.ndarray, valid: np.ndarray | None = None, lo: float | None = None,
             hi: float | None = None) -> np.ndarray:
    """Map a float image to RGB uint8 (near = yellow, far = blue); invalid pixels black."""
    values = np.asarray(values, dtype=float)
    valid = np.isfinite(values) if valid is None else valid & np.isfinite(values)
    if not valid.any():
        return np.zeros((*values.shape, 3), np.uint8)
    lo = float(np.percentile(values[valid], 0.5)) if lo is None else lo
    hi = float(np.percentile(values[valid], 99.5)) if hi is None else hi
    t = np.clip((hi - values) / max(hi - lo, 1e-9), 0, 1)  # near → 1
    pos = t * (len(_DEPTH_ANCHORS) - 1)
    i = np.clip(np.floor(pos).astype(int), 0, len(_DEPTH_ANCHORS) - 2)
    frac = (pos - i)[..., None]
    rgb = _DEPTH_ANCHORS[i] * (1 - frac) + _DEPTH_ANCHORS[i + 1] * frac
    rgb[~valid] = _INVALID_COLOUR
    return rgb.astype(np.uint8)


def grasp_colour(index: int) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """A bright colour for the opening sides and a darker one for the jaw sides (as in the paper)."""
    h = (index * 0.618033988749895) % 1.0
    bright = tuple(int(255 * c) for c in colorsys.hsv_to_rgb(h, 0.85, 1.0))
    dark = tuple(int(255 * c) for c in colorsys.hsv_to_rgb(h, 1.0, 0.45))
    return bright, dark  # type: ignore[return-value]


def object_colour(object_id: int) -> tuple[int, int, int]:
    """The colour of a cluttered scene's object (its id in ``_instances.png``), for its grasps and
    its pixels alike."""
    return grasp_colour(object_id)[0]


def instances_image(instances: np.ndarray) -> np.ndarray:
    """The instance mask in colour: each object in :func:`object_colour`, the table black."""
    out = np.zeros((*instances.shape, 3), np.uint8)
    for i in np.unique(instances[instances > 0]):
        out[instances == i] = object_colour(int(i))
    return out


def outcome_colour(word: str) -> tuple[int, int, int]:
    """The colour of a grasp by its outcome word: ``ok`` green, ``fail`` red, anything else yellow."""
    return OUTCOME_COLOURS.get(word, UNKNOWN_COLOUR)


def draw_grasps(image: np.ndarray, grasps: Sequence[Grasp], width: int | None = None,
                colours: Sequence[tuple[int, int, int]] | None = None,
                outline: tuple[int, int, int] | None = None) -> np.ndarray:
    """Draw rectangles on a copy of ``image``: thin bright opening sides, thick dark jaw sides.

    ``colours``: one RGB colour per grasp for both sides (for example green / red for correct /
    wrong); default: a distinct colour per grasp, darker on the jaw sides. ``outline``: a colour
    drawn one pixel wider under every side first, so that the rectangles stand out on any picture.
    """
    im = Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).convert("RGB")
    draw = ImageDraw.Draw(im)
    lw = width or max(1, round(im.width / 400))
    sides = []
    for i, g in enumerate(grasps):
        bright, dark = grasp_colour(i) if colours is None else (colours[i], colours[i])
        c = [tuple(p) for p in g.corners().tolist()]
        sides += [([c[1], c[2]], bright, lw), ([c[3], c[0]], bright, lw),
                  ([c[0], c[1]], dark, 2 * lw), ([c[2], c[3]], dark, 2 * lw)]
    if outline is not None:
        for points, _, w in sides:
            draw.line(points, fill=outline, width=w + 2)
    for points, colour, w in sides:
        draw.line(points, fill=colour, width=w)
    return np.asarray(im)


def png_bytes(image: np.ndarray) -> bytes:
    """An RGB or grey uint8 image as PNG bytes (level 3: fast, a few percent larger)."""
    import io

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buffer, format="PNG", compress_level=3)
    return buffer.getvalue()


def label(panel: Image.Image, text: str) -> Image.Image:
    draw = ImageDraw.Draw(panel)
    draw.rectangle([0, 0, 8 + 7 * len(text), 16], fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return panel


def panel(image: np.ndarray | None, size: int, text: str) -> Image.Image:
    if image is None:
        p = Image.new("RGB", (size, size), (90, 90, 90))
        return label(p, f"{text}: missing")
    p = Image.fromarray(image).convert("RGB").resize((size, size), Image.Resampling.BILINEAR)
    return label(p, text)


def base_image(scene: JacquardScene) -> tuple[np.ndarray | None, str]:
    """The picture to draw grasps on, and its name: the RGB image, else (a geometry-only scene) the
    height above the table shaded from the perfect depth, where the object stands out."""
    if scene.has("rgb"):
        return scene.rgb, "RGB"
    if not scene.has("perfect_depth"):
        return None, "RGB"
    from jacquard.annotate.sampler import height_field

    depth = scene.perfect_depth
    height = height_field(dataset_camera(scene.folder.parent, depth.shape[1]), depth)
    return colorize(-height, lo=-max(float(height.max()), 1e-3), hi=0.0), "height"


def lifted_objects(scene: JacquardScene) -> list[int] | None:
    """Per row of ``grasps.txt``, the id of the object it lifted (a cluttered scene), else None."""
    if not (scene.has("instances") and scene.has("scene")):
        return None
    records = scene.scene_info.get("grasps", [])
    return [int(r.get("object", 0)) for r in records] if len(records) == len(scene.grasps) else None


def scene_panels(scene: JacquardScene, size: int = 512, all_jaws: bool = False) -> Image.Image:
    """One row: RGB + grasps | perfect depth | stereo depth | mask (missing parts greyed).

    A cluttered scene's grasps are drawn in the colour of the object each lifted, and its mask panel
    shows the instances in the same colours."""
    depth = scene.perfect_depth if scene.has("perfect_depth") else None
    grasps = scene.grasps if scene.has("grasps") else []
    lifted = lifted_objects(scene)
    if not all_jaws:  # the 2 cm row of each position (the first row of its group)
        firsts = np.cumsum([0, *(len(grp.jaws) for grp in group_grasps(grasps))])[:-1]
        grasps = [grasps[i] for i in firsts]
        lifted = None if lifted is None else [lifted[i] for i in firsts]
    colours = None if lifted is None else [object_colour(o) for o in lifted]
    base, base_name = base_image(scene)
    lo = hi = None
    if depth is not None:
        lo, hi = float(depth.min()), float(depth.max())
    panels = [
        panel(draw_grasps(base, grasps, colours=colours, outline=None if colours is None else (0, 0, 0))
              if base is not None else None, size,
               f"{scene.name}  {base_name} + {len(grasps)} grasps"),
        panel(colorize(depth, lo=lo, hi=hi) if depth is not None else None, size, "perfect depth"),
    ]
    if scene.has("stereo_depth"):
        stereo = scene.stereo_depth
        panels.append(panel(colorize(stereo, stereo != STEREO_INVALID, lo, hi), size,
                             "stereo depth (black: invalid)"))
    else:
        panels.append(panel(None, size, "stereo depth"))
    if scene.has("instances"):
        panels.append(panel(instances_image(scene.instances), size, "objects (instances)"))
    else:
        mask = (scene.mask.astype(np.uint8) * 255) if scene.has("mask") else None
        panels.append(panel(mask, size, "mask"))
    row = Image.new("RGB", (size * len(panels), size))
    for i, p in enumerate(panels):
        row.paste(p, (i * size, 0))
    return row


def show(path: str | Path, out: str | Path, size: int = 512, all_jaws: bool = False) -> Path:
    """Draw a scene (given by its prefix or a file) or every scene of an object folder to ``out``."""
    path = Path(path)
    if path.is_dir():

        scenes = list(JacquardDataset(path.parent).scenes(path.name))
        if not scenes:
            raise DataError(path, "no Jacquard scenes in this folder")
    else:
        scenes = [open_scene(path)]
    rows = [scene_panels(s, size, all_jaws) for s in scenes]
    sheet = Image.new("RGB", (rows[0].width, sum(r.height for r in rows)))
    y = 0
    for r in rows:
        sheet.paste(r, (0, y))
        y += r.height
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out
