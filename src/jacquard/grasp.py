"""Grasp rectangles in the Jacquard convention, and their 3D parallel-jaw poses.

A Jacquard grasp is ``(x, y, theta, opening, jaw)`` in pixels:

* ``(x, y)``: rectangle centre, ``x`` column, ``y`` row (y points down);
* ``theta``: degrees; the closing direction in pixels is ``(cos θ, sin θ)``, so positive θ turns
  clockwise on screen. A grasp is symmetric under θ → θ + 180°;
* ``opening``: rectangle length along the closing direction (jaw travel);
* ``jaw``: rectangle height, the size of a jaw, perpendicular to the closing direction.

GG-CNN and GR-ConvNet negate θ when they load Jacquard (they measure angles counter-clockwise);
jacquard never does: what is read is what is stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from jacquard.camera import Camera
from jacquard.config.sim import TrialConfig


def normalize_angle(theta_deg: float) -> float:
    """Angle of a symmetric grasp in (-90, 90]."""
    a = math.fmod(theta_deg, 180.0)
    if a <= -90.0:
        a += 180.0
    elif a > 90.0:
        a -= 180.0
    return a


def angle_difference(a_deg: float, b_deg: float) -> float:
    """Smallest difference between two grasp angles modulo 180°, in [0, 90]."""
    d = abs(math.fmod(a_deg - b_deg, 180.0))
    return min(d, 180.0 - d)


def angle_differences(a_deg: np.ndarray, b_deg: np.ndarray) -> np.ndarray:
    """:func:`angle_difference` of arrays, broadcast."""
    return np.abs((np.asarray(a_deg) - np.asarray(b_deg) + 90.0) % 180.0 - 90.0)


@dataclass(frozen=True)
class Grasp:
    """One grasp rectangle in pixels (see the module docstring for the convention)."""

    x: float
    y: float
    theta: float
    opening: float
    jaw: float

    # --- geometry --------------------------------------------------------------------------------
    @property
    def center(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def closing_direction(self) -> np.ndarray:
        t = math.radians(self.theta)
        return np.array([math.cos(t), math.sin(t)])

    @property
    def jaw_direction(self) -> np.ndarray:
        """Unit vector along the jaws (rectangle height), 90° clockwise on screen from closing."""
        t = math.radians(self.theta)
        return np.array([-math.sin(t), math.cos(t)])

    def corners(self) -> np.ndarray:
        """(4, 2) corners in order: the two corners of the first jaw, then those of the second.

        Edges 0→1 and 2→3 are the jaws (length ``jaw``); edges 1→2 and 3→0 run along the closing
        direction (length ``opening``).
        """
        c = self.center
        d = self.closing_direction * self.opening / 2.0
        p = self.jaw_direction * self.jaw / 2.0
        return np.array([c - d - p, c - d + p, c + d + p, c + d - p])

    def jaw_segments(self) -> tuple[np.ndarray, np.ndarray]:
        """The two jaw sides as (2, 2) segments, for drawing."""
        k = self.corners()
        return k[[0, 1]], k[[2, 3]]

    def polygon(self):
        """The rectangle as a shapely Polygon."""
        from shapely.geometry import Polygon

        return Polygon(self.corners())

    @property
    def area(self) -> float:
        return self.opening * self.jaw

    # --- transforms (for augmentation) -----------------------------------------------------------
    def normalized(self) -> Grasp:
        return replace(self, theta=normalize_angle(self.theta))

    def translated(self, dx: float, dy: float) -> Grasp:
        return replace(self, x=self.x + dx, y=self.y + dy)

    def rotated(self, angle_deg: float, center: tuple[float, float] = (0.0, 0.0)) -> Grasp:
        """Rotate about ``center`` by ``angle_deg``, positive clockwise on screen (as θ)."""
        a = math.radians(angle_deg)
        ca, sa = math.cos(a), math.sin(a)
        dx, dy = self.x - center[0], self.y - center[1]
        return replace(
            self,
            x=center[0] + ca * dx - sa * dy,
            y=center[1] + sa * dx + ca * dy,
            theta=self.theta + angle_deg,
        )

    def scaled(self, factor: float, center: tuple[float, float] = (0.0, 0.0)) -> Grasp:
        """Uniform scale about ``center`` (for example ``output_size / 1024`` about the origin)."""
        return Grasp(
            center[0] + (self.x - center[0]) * factor,
            center[1] + (self.y - center[1]) * factor,
            self.theta,
            self.opening * factor,
            self.jaw * factor,
        )

    def resized(self, factor: float) -> Grasp:
        """The same rectangle in the image resized by ``factor`` (pixel centres at integers:
        ``x' = (x + ½)·factor − ½``), e.g. ``dataset_px / predictions_px``."""
        return self.scaled(factor, (-0.5, -0.5))

    def flipped_horizontal(self, width: int) -> Grasp:
        """Mirror left-right in an image ``width`` pixels wide (pixel centres at integers)."""
        return replace(self, x=(width - 1) - self.x, theta=normalize_angle(180.0 - self.theta))

    def flipped_vertical(self, height: int) -> Grasp:
        return replace(self, y=(height - 1) - self.y, theta=normalize_angle(-self.theta))

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.x, self.y, self.theta, self.opening, self.jaw)

    # --- 3D --------------------------------------------------------------------------------------
    def to_3d(self, camera: Camera, depth: np.ndarray, window: int | None = None) -> GraspPose:
        """The parallel-jaw pose of this rectangle on the surface seen in ``depth``.

        The centre is the surface point under the rectangle centre; the approach is the inward
        surface normal there (fitted to the valid depth in a small window); the closing axis and
        the opening come from the rectangle's ends mapped onto the plane through the centre
        perpendicular to the approach. The jaw size is the rectangle height at the centre's
        pixel footprint (``jaw_px · z / f``), as in real Jacquard files, whose jaw heights are in
        exact 1:2:3:4:6 ratio for one position whatever the surface's tilt.

        Any opening converts, including one wider than the gripper (real Jacquard writes ~1.5× the
        object's width, often above 10 cm): the pose keeps it, and the simulation opens the jaws to
        ``GripperGeometry.pregrasp_half_opening`` of it, at most the gripper's maximum. Where an end
        of the rectangle lies beyond the grasp plane's horizon (its camera ray meets the plane
        behind the camera or never: a long rectangle on a surface seen edge-on), the closing axis
        and the metres per pixel come from the longest centred segment, halving the half-length
        from the rectangle's, whose ends both meet the plane in front of the camera.
        """
        window = window if window is not None else max(1, round(camera.width / 512))
        z, normal = surface_at(camera, depth, self.x, self.y, window)
        return self._pose_through(camera, camera.unproject(self.center, z), -normal, z)

    def _pose_through(self, camera: Camera, centre: np.ndarray, approach: np.ndarray, z: float
                      ) -> GraspPose:
        """The pose centred at ``centre`` (camera depth ``z``) whose grasp plane passes through it
        perpendicular to ``approach``: the closing axis and the opening from the rectangle's ends
        mapped onto that plane."""

        def on_grip_plane(uv: np.ndarray) -> np.ndarray | None:
            return ray_on_plane(camera, uv, centre, approach)

        d = self.closing_direction
        half_o = max(self.opening / 2.0, 0.5)
        while True:
            a, b = on_grip_plane(self.center - d * half_o), on_grip_plane(self.center + d * half_o)
            if a is not None and b is not None:
                break
            if half_o <= 0.5:
                raise ValueError("grasp plane is parallel to a camera ray")
            half_o = max(half_o / 2.0, 0.5)
        closing = (b - a) / np.linalg.norm(b - a)
        opening_m = float(np.linalg.norm(b - a)) * self.opening / (2 * half_o)
        jaw_m = self.jaw * z / camera.intrinsics.fx
        return GraspPose(centre, approach, closing, opening_m, jaw_m)


def ray_on_plane(camera: Camera, uv: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray | None:
    """Where the camera ray of pixel ``uv`` meets the plane through ``point`` perpendicular to
    ``normal`` (pointing away from the camera); None if not in front of the camera."""
    ray = camera.rays(uv) @ camera.rotation.T  # world direction with camera-z 1
    denom = ray @ normal
    if denom < 1e-9:
        return None
    origin = camera.position
    return origin + (((point - origin) @ normal) / denom) * ray


DOWN = np.array([0.0, 0.0, -1.0])


class DepthView:
    """A depth image seen through its camera: what turning rectangles into poses reads.

    The world points of its pixels are computed once, on first use: every candidate of a scene (and
    every prediction SGT judges on it) reads them.
    """

    def __init__(self, camera: Camera, depth: np.ndarray) -> None:
        self.camera = camera
        self.depth = depth
        self._points: np.ndarray | None = None
        self._heights: np.ndarray | None = None

    @property
    def points(self) -> np.ndarray:
        """World points (H, W, 3) of the pixels, NaN where the depth is invalid."""
        if self._points is None:
            self._points = self.camera.depth_to_points(self.depth)
        return self._points

    @property
    def heights(self) -> np.ndarray:
        """World z (H, W) of the pixels, NaN where the depth is invalid."""
        if self._heights is None:
            self._heights = np.ascontiguousarray(self.points[..., 2])
        return self._heights

    @property
    def window(self) -> int:
        """Half-size of the depth neighbourhood read at a rectangle's centre (2 px at 1024 px)."""
        return max(1, round(self.camera.width / 512))

    def has_surface(self, grasp: Grasp) -> bool:
        """Is the rectangle's centre in the image, on valid depth (:func:`depth_at`)?"""
        try:
            depth_at(self.depth, grasp.x, grasp.y, self.window)
        except ValueError:
            return False
        return True

    def highest_under(self, grasp: Grasp, up: np.ndarray) -> np.ndarray | None:
        """The valid world point farthest along ``up`` among the pixels whose centres lie inside the
        rectangle (at least its centre pixel's half-pixel neighbourhood); None if there is none."""
        h, w = self.depth.shape
        k = grasp.corners()
        lo = np.clip(np.floor(k.min(axis=0) - 0.5), 0, [w - 1, h - 1]).astype(int)
        hi = np.clip(np.ceil(k.max(axis=0) + 0.5), 0, [w - 1, h - 1]).astype(int)
        vv, uu = np.ogrid[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
        du, dv = uu - grasp.x, vv - grasp.y
        c, j = grasp.closing_direction, grasp.jaw_direction
        inside = (np.abs(du * c[0] + dv * c[1]) <= max(grasp.opening / 2, 0.5)) & (
            np.abs(du * j[0] + dv * j[1]) <= max(grasp.jaw / 2, 0.5))
        pts = self.points[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
        if up[0] == 0.0 and up[1] == 0.0 and up[2] > 0:  # straight up: the heights, contiguous
            score = self.heights[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
        else:
            score = pts[..., 0] * up[0] + pts[..., 1] * up[1] + pts[..., 2] * up[2]
        score = np.where(inside & np.isfinite(score), score, -np.inf)
        best = np.unravel_index(int(np.argmax(score)), score.shape)
        return None if score[best] == -np.inf else pts[best]


def trial_pose(view: DepthView, grasp: Grasp, trial: TrialConfig) -> GraspPose:
    """The gripper pose the trial tries for this rectangle: annotation and SGT both call this.

    ``trial.approach_axis`` gives the approach (straight down, or the inward surface normal at the
    centre); ``trial.grasp_height`` the grasp plane, perpendicular to it: through the surface point
    at the centre pixel, or through the highest point seen inside the rectangle along the approach
    (the top of what the fingers straddle, so a centre moved a pixel across an edge keeps its
    height). Raises ValueError where the rectangle has no pose (centre outside the image, no depth).
    """
    camera, depth = view.camera, view.depth
    if trial.approach_axis == "surface_normal" and trial.grasp_height == "centre_pixel":
        return grasp.to_3d(camera, depth)
    window = view.window
    if trial.approach_axis == "vertical":
        z, approach = depth_at(depth, grasp.x, grasp.y, window)[0], DOWN
    else:
        z, normal = surface_at(camera, depth, grasp.x, grasp.y, window)
        approach = -normal
    if trial.grasp_height == "centre_pixel":
        point = camera.unproject(grasp.center, z)
    else:
        point = view.highest_under(grasp, -approach)
        if point is None:
            raise ValueError(f"no valid depth inside the rectangle at ({grasp.x:.1f}, {grasp.y:.1f})")
    centre = ray_on_plane(camera, grasp.center, point, approach)
    if centre is None:
        raise ValueError("grasp plane is parallel to a camera ray")
    return grasp._pose_through(camera, centre, approach, float(camera.world_to_cam(centre[None])[0, 2]))


@dataclass(frozen=True)
class GraspPose:
    """A parallel-jaw grasp in world coordinates (metres).

    ``approach`` points from the gripper into the surface (the inward surface normal);
    ``closing`` is the unit axis along which the jaws close, orthogonal to ``approach``.
    """

    center: np.ndarray
    approach: np.ndarray
    closing: np.ndarray
    opening: float
    jaw: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", np.asarray(self.center, dtype=float))
        a = np.asarray(self.approach, dtype=float)
        a = a / np.linalg.norm(a)
        c = np.asarray(self.closing, dtype=float)
        c = c - (c @ a) * a
        object.__setattr__(self, "approach", a)
        object.__setattr__(self, "closing", c / np.linalg.norm(c))

    @property
    def jaw_axis(self) -> np.ndarray:
        return np.cross(self.approach, self.closing)

    @property
    def rotation(self) -> np.ndarray:
        """Gripper frame in world: columns = closing (x), jaw axis (y), approach (z)."""
        return np.stack([self.closing, self.jaw_axis, self.approach], axis=1)

    def to_image(self, camera: Camera) -> Grasp:
        """The rectangle this pose projects to (inverse of :meth:`Grasp.to_3d`)."""
        uv_c, z = camera.project(self.center)
        o = self.closing * max(self.opening / 2.0, 1e-4)
        ua, _ = camera.project(self.center - o)
        ub, _ = camera.project(self.center + o)
        dv = ub - ua
        theta = math.degrees(math.atan2(dv[1], dv[0]))
        opening_px = float(np.linalg.norm(dv)) * self.opening / (2 * max(self.opening / 2.0, 1e-4))
        jaw_px = self.jaw * camera.intrinsics.fx / float(z)
        return Grasp(float(uv_c[0]), float(uv_c[1]), theta, opening_px, jaw_px)

    def to_dict(self) -> dict:
        return {
            "center": self.center.tolist(),
            "approach": self.approach.tolist(),
            "closing": self.closing.tolist(),
            "opening": self.opening,
            "jaw": self.jaw,
        }

    @classmethod
    def from_dict(cls, d: dict) -> GraspPose:
        return cls(np.array(d["center"]), np.array(d["approach"]), np.array(d["closing"]),
                   d["opening"], d["jaw"])


def depth_at(depth: np.ndarray, x: float, y: float, window: int = 2
             ) -> tuple[float, np.ndarray, tuple[int, int]]:
    """Depth at pixel (x, y): its own where valid, else the median of the valid depth in its
    ``(2·window+1)²`` neighbourhood; with that neighbourhood (``patch``, its top-left pixel).
    Raises ValueError outside the image or with no valid depth near."""
    h, w = depth.shape
    if not (0 <= x <= w - 1 and 0 <= y <= h - 1):
        raise ValueError(f"pixel ({x:.1f}, {y:.1f}) is outside the {w}×{h} image")
    u0, v0 = round(x), round(y)
    lo_u, hi_u = max(0, u0 - window), min(w, u0 + window + 1)
    lo_v, hi_v = max(0, v0 - window), min(h, v0 + window + 1)
    patch = np.asarray(depth[lo_v:hi_v, lo_u:hi_u], dtype=float)
    valid = np.isfinite(patch) & (patch > 0)
    if not valid.any():
        raise ValueError(f"no valid depth near pixel ({x:.1f}, {y:.1f})")
    z = float(depth[v0, u0]) if valid[v0 - lo_v, u0 - lo_u] else float(np.median(patch[valid]))
    return z, np.where(valid, patch, np.nan), (lo_u, lo_v)


def surface_at(
    camera: Camera, depth: np.ndarray, x: float, y: float, window: int = 2
) -> tuple[float, np.ndarray]:
    """Depth at pixel (x, y) (:func:`depth_at`) and the unit world normal there, facing the camera.

    The normal is the least-squares plane through the valid back-projected pixels of a
    ``(2·window+1)²`` neighbourhood whose depth is close to the centre's (so that a rectangle
    centre beside an edge does not mix the object with the table).
    """
    z, patch, (lo_u, lo_v) = depth_at(depth, x, y, window)
    # Keep neighbours on the same surface: within a few pixel footprints of the centre depth.
    tol = max(0.004, 4 * window * z / camera.intrinsics.fx)
    with np.errstate(invalid="ignore"):
        keep = np.abs(patch - z) < tol
    vv, uu = np.mgrid[lo_v : lo_v + patch.shape[0], lo_u : lo_u + patch.shape[1]]
    pts = camera.unproject(np.stack([uu[keep], vv[keep]], axis=-1).astype(float), patch[keep])
    view = camera.position - camera.unproject(np.array([x, y]), z)
    view /= np.linalg.norm(view)
    if len(pts) < 3:
        return z, view
    centred = pts - pts.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if s[1] < 1e-12:  # collinear points: no plane
        return z, view
    n = vt[-1]
    if n @ view < 0:
        n = -n
    return z, n / np.linalg.norm(n)
