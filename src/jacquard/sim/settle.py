"""Drop an object on the plane and simulate until it rests: the physics of a scene.

The drop is drawn from ``seed`` alone (numpy ``default_rng``): a uniformly random orientation, a
position uniform in a disc of ``drop_xy_radius`` around the origin, the lowest hull point a gap drawn
from ``drop_gap`` above the plane, zero velocity. The object is at rest once its com speed and
angular speed stay below the thresholds for ``rest_time`` of simulated time; only simulated time
(``max_sim_time``, i.e. a number of steps) bounds the search, never the clock, so a busy machine
and an idle one settle every scene identically (``tests/test_settle_clock.py``). The model is plane +
object only (the gripper does not exist yet); the trial model has the same contacts, so the recorded
pose is at rest there too.

Several objects (a cluttered scene, :func:`settle_objects`) are dropped one after another, each
from its own seed, its lowest point a gap above the top of those already down; each drop runs the
same search over every object down so far, and all of them must be at rest to go on.

Some objects never meet the velocity thresholds. A rounded bottom or a wobbling toy keeps rocking
(rolling friction even holds it tilted, where the trial physics lets it roll on); a heavy hull lying
on a facet can chatter: MuJoCo's contact set flickers between one and four points at micrometre
penetrations and kicks the body every few steps while it stays in place. Those objects are settled
with damping. Once ``damping_after`` simulated seconds have passed, or ``damping_after_failures``
confirmations have failed, the search goes on in the trial physics itself (no rolling friction)
with *kinetic damping*, the dynamic-relaxation rule: whenever the object's kinetic energy falls from
one step to the next, its velocity is set to zero. A rocking body is stopped as it swings through
the bottom of its well, so it is left there with almost no energy; the forces are never changed, so
only a pose the trial physics holds can stay put. While damped, "at rest" means the object stayed
within ``confirm_distance`` and ``confirm_angle`` of one pose for ``rest_time`` (chatter of
micrometres passes, rocking does not), and the usual undamped confirmation follows. (Viscous
damping on the free joint was tried first: strong enough to stop a slow rocker, it also turns the
swing into a creep that takes longer than the time limit, and no one damping suits all sizes.)
An object that settles before either trigger is simulated exactly as without this stage;
``SettleResult.damping_start`` says whether and when damping began.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from jacquard.config.sim import PhysicsConfig, SettleConfig
from jacquard.errors import JacquardError
from jacquard.objects.types import PreparedObject
from jacquard.sim.model import build_model, usable_hulls


class SettleError(JacquardError):
    """The object did not come to rest within the limits."""


@dataclass(frozen=True)
class ObjectPose:
    """Pose of the object body (its com) in the world: position (m) and quaternion (w, x, y, z)."""

    position: np.ndarray
    quaternion: np.ndarray

    def __post_init__(self) -> None:
        q = np.asarray(self.quaternion, dtype=float)
        q = q / np.linalg.norm(q)
        object.__setattr__(self, "position", np.asarray(self.position, dtype=float).reshape(3))
        object.__setattr__(self, "quaternion", -q if q[0] < 0 else q)  # one sign per rotation

    @property
    def rotation(self) -> np.ndarray:
        m = np.empty(9)
        mujoco.mju_quat2Mat(m, self.quaternion)
        return m.reshape(3, 3)

    @property
    def qpos(self) -> np.ndarray:
        return np.concatenate([self.position, self.quaternion])

    def to_dict(self) -> dict:
        return {"position": self.position.tolist(), "quaternion": self.quaternion.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> ObjectPose:
        return cls(np.array(d["position"]), np.array(d["quaternion"]))


ScenePoses = ObjectPose | Sequence[ObjectPose]  # one object's pose, or each object's of a scene


def as_poses(poses: ScenePoses) -> tuple[ObjectPose, ...]:
    """One pose or several, as the tuple of a scene's object poses."""
    return (poses,) if isinstance(poses, ObjectPose) else tuple(poses)


def poses_qpos(poses: ScenePoses) -> np.ndarray:
    """The objects' part of a model's ``qpos`` (7 numbers per object, in the scene's order)."""
    return np.concatenate([p.qpos for p in as_poses(poses)])


@dataclass(frozen=True)
class SettleResult:
    """Where the object came to rest, or where it was when a limit stopped the search."""

    drop: ObjectPose
    pose: ObjectPose
    settled: bool
    reason: str  # "settled" or "sim_time_limit"
    sim_time: float
    steps: int
    damping_start: float | None = None  # simulated s at which damping began; None: it was not needed
    failed_confirmations: int = 0

    @property
    def damped(self) -> bool:
        """True when the object needed damping to come to rest."""
        return self.damping_start is not None

    def to_dict(self) -> dict:
        """What a scene file records (deterministic: nothing here depends on the clock)."""
        return {
            "settled": self.settled,
            "reason": self.reason,
            "sim_time": self.sim_time,
            "steps": self.steps,
            "damped": self.damped,
            "damping_start": self.damping_start,
            "failed_confirmations": self.failed_confirmations,
            "drop": self.drop.to_dict(),
        }

    def require(self) -> SettleResult:
        """Self if settled, else a :class:`SettleError` saying which limit stopped it."""
        if not self.settled:
            raise SettleError(
                f"object did not come to rest ({self.reason}) after {self.sim_time:.2f} s simulated "
                f"({self.steps} steps{', damped' if self.damped else ''}); "
                f"last position {np.round(self.pose.position, 4).tolist()}"
            )
        return self


def random_quaternion(rng: np.random.Generator) -> np.ndarray:
    """Uniform over rotations (a normalised 4D Gaussian)."""
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q)


def drop_pose(obj: PreparedObject, config: SettleConfig, seed: int, xy_radius: float | None = None,
              floor: float = 0.0) -> ObjectPose:
    """The seeded random drop pose: the lowest hull point ``drop_gap`` above ``floor`` (the plane, or
    the top of a pile), the position in a disc of ``xy_radius`` (default ``drop_xy_radius``)."""
    rng = np.random.default_rng(seed)
    quat = random_quaternion(rng)
    radius = config.drop_xy_radius if xy_radius is None else xy_radius
    r, angle = radius * np.sqrt(rng.random()), 2 * np.pi * rng.random()
    gap = rng.uniform(*config.drop_gap)
    pose = ObjectPose(np.zeros(3), quat)
    lowest = min(float((h @ pose.rotation.T)[:, 2].min()) for h in usable_hulls(obj.hulls))
    return ObjectPose(np.array([r * np.cos(angle), r * np.sin(angle), floor + gap - lowest]), quat)


def hull_heights(obj: PreparedObject, pose: ObjectPose) -> tuple[float, float]:
    """The lowest and highest points of the object's hulls at ``pose`` (world z, m)."""
    z = np.concatenate([(h @ pose.rotation.T)[:, 2] for h in usable_hulls(obj.hulls)]) + pose.position[2]
    return float(z.min()), float(z.max())


def settle_physics(physics: PhysicsConfig, config: SettleConfig) -> PhysicsConfig:
    """The trial physics plus rolling friction on the plane, which damps rolling modes."""
    f = physics.plane_friction
    return physics.model_copy(update={"condim": 6, "plane_friction": (f[0], f[1], config.rolling_friction)})


def settle(
    obj: PreparedObject,
    seed: int,
    physics: PhysicsConfig | None = None,
    config: SettleConfig | None = None,
    drop: ObjectPose | None = None,
) -> SettleResult:
    """Drop ``obj`` from the pose drawn from ``seed`` and simulate until it rests or a limit is hit.

    ``drop`` overrides the seeded drop pose (for tests and hand-made scenes).

    Two phases, repeated until both agree: (A) simulate with rolling friction on the plane until
    the velocity thresholds hold for ``rest_time``; (B) restart from that pose at zero velocity in
    the trial physics (``physics`` itself) for ``confirm_time`` and require the object to stay put,
    so a pose balanced only by rolling friction (a cylinder on its rim) is not taken for rest.
    Once a damping trigger fires (see the module docstring), (A) goes on in the damped trial physics.
    The recorded pose is the one at the end of (B).
    """
    physics = physics or PhysicsConfig()
    config = config or SettleConfig()
    drop = drop if drop is not None else drop_pose(obj, config, seed)
    rest = _come_to_rest((obj,), (drop,), physics, config)
    return SettleResult(drop, rest.poses[0], rest.settled, rest.reason, rest.sim_time, rest.steps,
                        rest.damping_start, rest.failures)


@dataclass(frozen=True)
class PileResult:
    """Where a scene's objects came to rest, dropped one after another, or where they were when a
    limit stopped the search (``stages``: each drop's own search, the last one holding them all)."""

    drops: tuple[ObjectPose, ...]
    poses: tuple[ObjectPose, ...]
    settled: bool
    reason: str
    sim_time: float
    steps: int
    stages: tuple[dict, ...]

    def to_dict(self) -> dict:
        """What a scene file records (deterministic: nothing here depends on the clock)."""
        return {"settled": self.settled, "reason": self.reason, "sim_time": self.sim_time,
                "steps": self.steps, "drops": [d.to_dict() for d in self.drops], "stages": list(self.stages)}

    def require(self) -> PileResult:
        """Self if settled, else a :class:`SettleError` saying which drop did not come to rest."""
        if not self.settled:
            raise SettleError(f"the objects did not come to rest ({self.reason}) after drop "
                              f"{len(self.stages)} of {len(self.drops)}, {self.sim_time:.2f} s simulated")
        return self


def settle_objects(
    objects: Sequence[PreparedObject],
    seeds: Sequence[int],
    physics: PhysicsConfig | None = None,
    config: SettleConfig | None = None,
    xy_radius: float | None = None,
) -> PileResult:
    """Drop ``objects`` one after another, each from the pose its seed draws (in a disc of
    ``xy_radius``, its lowest point ``drop_gap`` above the highest point of those already down), and
    let all that are down come to rest before the next falls: a cluttered scene's physics.

    Each stage is :func:`settle`'s search over every object down so far (all calm, still and
    confirmed), so the result is at rest as a whole. The first stage of one object is exactly
    :func:`settle` of it.
    """
    physics = physics or PhysicsConfig()
    config = config or SettleConfig()
    if len(objects) != len(seeds) or not objects:
        raise ValueError(f"one seed per object is needed ({len(objects)} objects, {len(seeds)} seeds)")
    drops: list[ObjectPose] = []
    poses: tuple[ObjectPose, ...] = ()
    stages: list[dict] = []
    sim_time, steps = 0.0, 0
    for i, (obj, seed) in enumerate(zip(objects, seeds, strict=True)):
        floor = max((hull_heights(o, p)[1] for o, p in zip(objects[:i], poses, strict=True)), default=0.0)
        drops.append(drop_pose(obj, config, seed, xy_radius, floor))
        rest = _come_to_rest(objects[: i + 1], (*poses, drops[-1]), physics, config)
        poses, sim_time, steps = rest.poses, sim_time + rest.sim_time, steps + rest.steps
        stages.append({"sim_time": rest.sim_time, "steps": rest.steps, "damping_start": rest.damping_start,
                       "failed_confirmations": rest.failures})
        if not rest.settled:
            return PileResult(tuple(drops), poses, False, rest.reason, sim_time, steps, tuple(stages))
    return PileResult(tuple(drops), poses, True, "settled", sim_time, steps, tuple(stages))


@dataclass(frozen=True)
class _Rest:
    """Where a scene's objects came to rest together (or were when a limit stopped the search)."""

    poses: tuple[ObjectPose, ...]
    settled: bool
    reason: str
    sim_time: float
    steps: int
    damping_start: float | None
    failures: int


def _come_to_rest(objects: Sequence[PreparedObject], start: Sequence[ObjectPose], physics: PhysicsConfig,
                  config: SettleConfig) -> _Rest:
    """Simulate ``objects`` from ``start`` (at zero velocity) until all of them rest: :func:`settle`'s
    search, for one object or a pile of them (every object must be calm, still and confirmed)."""
    sim = _Sim(build_model(objects, settle_physics(physics, config)), objects)
    trial = _Sim(build_model(objects, physics), objects)
    sim.data.qpos[:] = poses_qpos(start)
    dt = physics.timestep
    rest_steps = int(np.ceil(config.rest_time / dt))
    confirm_steps = int(np.ceil(config.confirm_time / dt))
    max_steps = int(np.ceil(config.max_sim_time / dt))
    damping_after = int(np.ceil(config.damping_after / dt))
    steps, reason = 0, "sim_time_limit"
    damping_start: int | None = None  # the step at which damping began
    failures = 0

    def result(poses: tuple[ObjectPose, ...], settled: bool, why: str) -> _Rest:
        return _Rest(poses, settled, why, steps * dt, steps,
                     None if damping_start is None else damping_start * dt, failures)

    while steps < max_steps:
        if damping_start is None and (steps >= damping_after or failures >= config.damping_after_failures):
            damping_start = steps
            damped = _Sim(trial.model, objects)  # the trial physics, its own state
            damped.take_state(sim)
            sim = damped
        if damping_start is None:
            until = min(max_steps, damping_after)  # stop at the damping trigger
            n, reason = sim.run_until_calm(config, rest_steps, until - steps)
        else:
            n, reason = sim.run_until_still(config, rest_steps, max_steps - steps)
        steps += n
        if reason == "interrupted":  # the damping trigger (or the limit): go on damped
            reason = "sim_time_limit"
            continue
        if reason != "settled" or steps + confirm_steps > max_steps:
            reason = "sim_time_limit" if reason == "settled" else reason
            break
        before = sim.poses()
        trial.data.qpos[:] = poses_qpos(before)
        trial.data.qvel[:] = 0.0
        trial.step(confirm_steps)
        steps += confirm_steps
        after = trial.poses()
        if all(_still(a, b, config) for a, b in zip(before, after, strict=True)):
            return result(after, True, "settled")
        failures += 1
        sim.take_state(trial)
        reason = "sim_time_limit"
    return result(sim.poses(), False, reason)


def _still(a: ObjectPose, b: ObjectPose, config: SettleConfig) -> bool:
    moved = float(np.linalg.norm(a.position - b.position))
    turned = 2 * float(np.arccos(min(1.0, abs(float(a.quaternion @ b.quaternion)))))
    return moved <= config.confirm_distance and turned <= config.confirm_angle


class _Sim:
    """A model with its data; the scene's objects are its only free bodies."""

    def __init__(self, model: mujoco.MjModel, objects: Sequence[PreparedObject]) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.bodies = len(objects)
        # Per object: its mass and inertia (object = body axes), for the kinetic energy.
        self.masses = [float(o.mass) for o in objects]
        self.inertias = [np.asarray(o.inertia, dtype=float) for o in objects]

    def poses(self) -> tuple[ObjectPose, ...]:
        q = self.data.qpos
        return tuple(ObjectPose(q[k : k + 3].copy(), q[k + 3 : k + 7].copy())
                     for k in range(0, 7 * self.bodies, 7))

    def take_state(self, other: _Sim) -> None:
        """Continue from ``other``'s object positions and velocities."""
        self.data.qpos[:] = other.data.qpos
        self.data.qvel[:] = other.data.qvel

    def step(self, n: int) -> None:
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)

    def run_until_calm(self, config: SettleConfig, rest_steps: int, max_steps: int) -> tuple[int, str]:
        """Step until the velocity thresholds held ``rest_steps`` steps for every object: (steps
        taken, reason).

        The reason is "settled" or "interrupted" (``max_steps`` taken).
        """
        m, d = self.model, self.data
        lin2, ang2 = config.linear_velocity**2, config.angular_velocity**2
        starts = range(0, 6 * self.bodies, 6)
        calm = 0
        for step in range(1, max_steps + 1):
            mujoco.mj_step(m, d)
            v = d.qvel
            slow = all(v[k] ** 2 + v[k + 1] ** 2 + v[k + 2] ** 2 < lin2
                       and v[k + 3] ** 2 + v[k + 4] ** 2 + v[k + 5] ** 2 < ang2 for k in starts)
            calm = calm + 1 if slow else 0
            if calm >= rest_steps:
                return step, "settled"
        return max_steps, "interrupted"

    def run_until_still(self, config: SettleConfig, rest_steps: int, max_steps: int) -> tuple[int, str]:
        """Step with kinetic damping (each object on its own) until every object stayed within
        ``confirm_distance`` and ``confirm_angle`` of one pose for ``rest_steps`` steps: (steps
        taken, reason as above)."""
        m, d = self.model, self.data
        reach2 = config.confirm_distance**2
        cos_half = np.cos(config.confirm_angle / 2)  # |q · q_anchor| below this: turned too far
        bodies = list(zip(range(0, 6 * self.bodies, 6), range(0, 7 * self.bodies, 7), self.masses,
                          self.inertias, strict=True))
        anchor, held = d.qpos[: 7 * self.bodies].copy(), 0
        energy = [np.inf] * self.bodies
        for step in range(1, max_steps + 1):
            mujoco.mj_step(m, d)
            v, q = d.qvel, d.qpos
            near = True
            for b, (k, j, mass, inertia) in enumerate(bodies):
                w = v[k + 3 : k + 6]  # angular velocity in the body frame
                e = mass * (v[k] ** 2 + v[k + 1] ** 2 + v[k + 2] ** 2) + float(w @ inertia @ w)  # 2 × kinetic
                if e < energy[b]:  # past a peak of kinetic energy: take it all out
                    v[k : k + 6] = 0.0
                    e = 0.0
                energy[b] = e
                moved2 = ((q[j] - anchor[j]) ** 2 + (q[j + 1] - anchor[j + 1]) ** 2
                          + (q[j + 2] - anchor[j + 2]) ** 2)
                dot = abs(q[j + 3] * anchor[j + 3] + q[j + 4] * anchor[j + 4] + q[j + 5] * anchor[j + 5]
                          + q[j + 6] * anchor[j + 6])
                near = near and moved2 <= reach2 and dot >= cos_half
            if near:
                held += 1
                if held >= rest_steps:
                    return step, "settled"
            else:
                anchor[:], held = q[: 7 * self.bodies], 0
        return max_steps, "interrupted"
