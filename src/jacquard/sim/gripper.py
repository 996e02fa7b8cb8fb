"""The parallel-jaw gripper: geometry, MJCF, and the mapping from a grasp to finger/palm targets.

Gripper frame (the TCP): origin halfway between the two fingertips, axes ``x`` = closing axis,
``y`` = jaw axis, ``z`` = approach (pointing from the gripper into the object), i.e. exactly
``GraspPose.rotation``. With the defaults of ``GripperConfig``::

                 y (jaw axis)        palm: 12 cm (x) × max(jaw, 2 cm) (y) × 2 cm (z),
                 ^                         z from -7 cm to -5 cm, 0.5 kg
      +----------|----------+
      |        palm         |     fingers: 1 cm (x) × jaw (y) × 5 cm (z) boxes, 0.1 kg each,
      +--+---------------+--+              z from -5 cm to 0 (the tips), inner pad faces at
         |  |         |  |                 x = ±q where q is the half-opening, 0 <= q <= 5 cm
         |f1|  <-q->  |f2|   --> x (closing)
         |  |         |  |     jaw size = the pad's extent along y: 1, 2, 3, 4 or 6 cm
         +--+    ·    +--+     max opening (pad to pad) = 10 cm
               TCP (z = 0, approach points out of the page)

Actuation (why a mocap base plus servos rather than moving bodies kinematically): the base is a
mocap body placed once per trial at the grasp pose; the palm hangs from it on three slide joints
along the base's x, y, z, each driven by a stiff position servo (``arm_kp``, critically damped), so
the palm has real velocities and friction carries the object; the orientation is exactly rigid. Each
finger slides along ±x on its own position servo whose target goes past closed
(``close_overshoot``) with the force limited to ``grip_force``, so the steady grip force of each
finger is the limit itself. An equality constraint couples the fingers symmetrically (like the
linkage of a real parallel gripper): without it two force-limited fingers let the gripped object
float along the closing axis under any sideways load (inertia, gravity on a tilted grasp). Palm and
fingers are gravity-compensated. Actuators, in order:
``palm_x, palm_y, palm_z`` (palm offset from the base, gripper frame, m), ``finger_a, finger_b``
(half-opening targets, m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jacquard.config.sim import GripperConfig
from jacquard.errors import JacquardError

PALM_RANGE = 1.0  # slide-joint range of the palm around the base, m (a trial moves < 0.5 m)
N_ACTUATORS = 5


def snap_jaw(jaw: float, sizes: tuple[float, ...]) -> float:
    """The configured jaw size nearest to ``jaw`` (a rectangle's height is a noisy jaw size)."""
    if not sizes:
        raise JacquardError("no jaw sizes configured")
    return min(sizes, key=lambda s: (abs(s - jaw), s))


@dataclass(frozen=True)
class GripperGeometry:
    """Box half-sizes and placements (gripper frame) for one jaw size."""

    config: GripperConfig
    jaw: float

    @property
    def finger_half(self) -> np.ndarray:
        c = self.config
        return np.array([c.finger_thickness / 2, self.jaw / 2, c.finger_length / 2])

    @property
    def palm_half(self) -> np.ndarray:
        c = self.config
        width = max(self.jaw, c.palm_min_width)
        return np.array([c.max_opening / 2 + c.finger_thickness, width / 2, c.palm_depth / 2])

    @property
    def palm_center(self) -> np.ndarray:
        return np.array([0.0, 0.0, -self.config.finger_length - self.config.palm_depth / 2])

    @property
    def max_half_opening(self) -> float:
        return self.config.max_opening / 2

    def pregrasp_half_opening(self, opening: float) -> float:
        """Half of (grasp opening + margin), capped at the maximum opening.

        The one place a grasp's opening becomes the simulated jaw opening, for annotation and SGT
        alike (``TrialScript.plan``). A rectangle may be wider than the gripper (real Jacquard
        writes ~1.5× the object's width, so 29% of its openings exceed 10 cm; a prediction can be
        anything): every opening from ``max_opening - opening_margin`` up is simulated with the
        jaws at ``max_opening``.
        """
        return min(opening + self.config.opening_margin, self.config.max_opening) / 2

    def finger_center(self, sign: int, half_opening: float) -> np.ndarray:
        """Centre of finger ``sign`` (+1: finger_a at +x, -1: finger_b) in the gripper frame."""
        c = self.config
        return np.array([sign * (half_opening + c.finger_thickness / 2), 0.0, -c.finger_length / 2])

    def boxes(self, half_opening: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """(centre, half-sizes) in the gripper frame of finger_a, finger_b and the palm."""
        f = self.finger_half
        return [
            (self.finger_center(1, half_opening), f),
            (self.finger_center(-1, half_opening), f),
            (self.palm_center, self.palm_half),
        ]

    def lowest_z(self, tcp: np.ndarray, rotation: np.ndarray, half_opening: float) -> float:
        """World z of the lowest gripper point with the TCP at ``tcp`` (boxes are exact)."""
        spread = np.abs(rotation[2])
        return min(float(tcp[2] + rotation[2] @ c - spread @ h) for c, h in self.boxes(half_opening))

    def between_half(self, half_opening: float) -> np.ndarray:
        """Half-sizes of the region swept by the pads when closing from ``half_opening``."""
        return np.array([half_opening, self.jaw / 2, self.config.finger_length / 2])

    # --- MJCF ------------------------------------------------------------------------------------
    def mjcf_body(self, never_sleeps: bool = False) -> str:
        """The gripper subtree (to put inside <worldbody>); body and joint names are fixed.

        ``never_sleeps``: the gripper is marked never to sleep (for a model with sleeping on: it moves by
        its controls, which must never find it frozen)."""
        c = self.config
        f = mjcf_floats(self.finger_half)
        fz = -c.finger_length / 2
        pad = (
            f'type="box" size="{f}" mass="{c.finger_mass!r}" friction="{mjcf_floats(c.finger_friction)}" '
            'rgba="0.2 0.2 0.2 1"'
        )
        slide = f'type="slide" limited="true" range="{-PALM_RANGE!r} {PALM_RANGE!r}"'
        finger_range = f'range="0 {self.max_half_opening!r}"'
        return f"""
    <body name="gripper_base" mocap="true" pos="0 0 2">
      <body name="palm" gravcomp="1"{' sleep="never"' if never_sleeps else ''}>
        <joint name="palm_x" axis="1 0 0" {slide}/>
        <joint name="palm_y" axis="0 1 0" {slide}/>
        <joint name="palm_z" axis="0 0 1" {slide}/>
        <geom name="palm" type="box" size="{mjcf_floats(self.palm_half)}"
              pos="{mjcf_floats(self.palm_center)}" mass="{c.palm_mass!r}" rgba="0.5 0.5 0.5 1"/>
        <geom name="between" type="box" size="{mjcf_floats(self.between_half(self.max_half_opening))}"
              pos="0 0 {fz!r}" contype="0" conaffinity="0" mass="0" group="5" rgba="0 1 0 0.2"/>
        <body name="finger_a" gravcomp="1">
          <joint name="finger_a" type="slide" axis="1 0 0" limited="true" {finger_range}/>
          <geom name="finger_a" {pad} pos="{c.finger_thickness / 2!r} 0 {fz!r}"/>
        </body>
        <body name="finger_b" gravcomp="1">
          <joint name="finger_b" type="slide" axis="-1 0 0" limited="true" {finger_range}/>
          <geom name="finger_b" {pad} pos="{-c.finger_thickness / 2!r} 0 {fz!r}"/>
        </body>
      </body>
    </body>"""

    def mjcf_equality(self, solref: tuple[float, float]) -> str:
        """The fingers are coupled (q_b = q_a), as in a real parallel gripper's linkage."""
        return (
            f'\n    <joint name="coupling" joint1="finger_b" joint2="finger_a" polycoef="0 1 0 0 0" '
            f'solref="{mjcf_floats(solref)}"/>'
        )

    def mjcf_actuators(self) -> str:
        c = self.config
        arm = f'kp="{c.arm_kp!r}" dampratio="{c.arm_dampratio!r}"'
        fing = (
            f'kp="{c.finger_kp!r}" dampratio="{c.finger_dampratio!r}" forcelimited="true" '
            f'forcerange="{-c.grip_force!r} {c.grip_force!r}"'
        )
        return f"""
    <position name="palm_x" joint="palm_x" {arm}/>
    <position name="palm_y" joint="palm_y" {arm}/>
    <position name="palm_z" joint="palm_z" {arm}/>
    <position name="finger_a" joint="finger_a" {fing}/>
    <position name="finger_b" joint="finger_b" {fing}/>"""


def mjcf_floats(v) -> str:
    """Floats written with repr so that the MJCF (hence the model) is exact and reproducible."""
    return " ".join(repr(float(x)) for x in v)
