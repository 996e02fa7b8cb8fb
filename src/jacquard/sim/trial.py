"""Running grasp trials: one model per (scene objects, jaw size), reset by state, batched with rollout.

A scene may hold several objects (clutter): the model has them all, a trial may move any of them,
and its result names the object it lifted. The script and the outcome rules are in ``sim.script``,
the kinematic rejection in ``sim.reject``, the gripper in ``sim.gripper``. This module executes
them, in two interchangeable ways that give bit-identical results:

* :meth:`GraspSimulator.run`: a plain ``mj_step`` loop, one trial at a time (with an optional
  per-step callback, e.g. to measure finger penetration);
* :meth:`GraspSimulator.run_batch`: ``mujoco.rollout`` over all the trials of one scene, in chunks
  between the early-stop checkpoints (optionally on several threads); trials decided at a
  checkpoint leave the batch.

Why they agree bit for bit: each trial starts from a full physics state set with ``mj_setState``
(objects at their settled poses, at rest, time 0), the controls are a pure function of the step index,
and the solver warm start (the one piece of data a step reads besides the state) is zeroed at the
start and at every checkpoint, where a rollout chunk starts cold. So a trial depends only on its
inputs — which is also what makes results identical across runs, processes and thread counts.
(Disabling the warm start altogether would do too, but costs ~30% more solver iterations.)

A model where objects sleep (several objects, ``PhysicsConfig.sleep``: ``sim.model.sleeps``) is the
exception: which trees sleep is data MuJoCo keeps outside the physics state, and rollout, which
reuses one ``MjData`` for trial after trial, would start a trial with the last one's sleep counters.
So such a model's batch runs the step loop, trial by trial, each from a reset ``MjData`` (every
object awake at time 0): as fast as rollout on one thread, and again a function of its inputs alone.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from jacquard.config.sim import GripperConfig, PhysicsConfig, TrialConfig
from jacquard.grasp import GraspPose
from jacquard.objects.types import PreparedObject, as_objects
from jacquard.sim.gripper import GripperGeometry, snap_jaw
from jacquard.sim.model import Layout, build_model
from jacquard.sim.reject import Precheck
from jacquard.sim.script import Monitor, Outcome, Plan, TrialScript
from jacquard.sim.settle import ObjectPose, ScenePoses, as_poses

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
CONTROL_SPEC = int(
    mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
)
SIMULATOR_CACHE_SIZE = 8
ROLLOUT_GROUP = 256  # trials per rollout batch: 256 × 500 steps × nstate floats ≈ 25 MB


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one grasp trial.

    ``lift``: object com rise over its settled height at the end of hold (or at the early stop), m;
    ``steps``: simulated steps (0 when rejected kinematically); ``final_state``: the full physics
    state (``mjSTATE_FULLPHYSICS``) where the trial stopped, None when rejected; ``lifted``: in a
    scene of several objects, the index of the object the gripper took off the table (risen
    ``min_lift``), None when it lifted none, and always None in a one-object scene.
    """

    success: bool
    reason: Outcome
    lift: float
    steps: int
    final_state: np.ndarray | None = None
    lifted: int | None = None

    def to_dict(self) -> dict:
        """JSON-ready summary (the final state is left out; ``lifted`` only where it names one)."""
        out = {"success": self.success, "reason": self.reason.value, "lift": self.lift, "steps": self.steps}
        return out if self.lifted is None else {**out, "lifted": self.lifted}

    def same_as(self, other: TrialResult) -> bool:
        """Equal outcome and bit-identical final state."""
        if (self.success, self.reason, self.lift, self.steps, self.lifted) != (
            other.success,
            other.reason,
            other.lift,
            other.steps,
            other.lifted,
        ):
            return False
        if self.final_state is None or other.final_state is None:
            return self.final_state is other.final_state
        return np.array_equal(self.final_state, other.final_state)


@dataclass(frozen=True, init=False)
class SceneState:
    """What a trial needs from a scene: its objects and the poses they settled in (one object, or
    several in the same order)."""

    objects: tuple[PreparedObject, ...]
    poses: tuple[ObjectPose, ...]

    def __init__(self, objects: PreparedObject | Sequence[PreparedObject], poses: ScenePoses) -> None:
        objects, poses = as_objects(objects), as_poses(poses)
        if len(objects) != len(poses) or not objects:
            raise ValueError(f"a scene needs one pose per object ({len(objects)} objects, "
                             f"{len(poses)} poses)")
        object.__setattr__(self, "objects", objects)
        object.__setattr__(self, "poses", poses)

    @property
    def obj(self) -> PreparedObject:
        """The object of a one-object scene."""
        return self._only(self.objects)

    @property
    def pose(self) -> ObjectPose:
        """The pose of a one-object scene's object."""
        return self._only(self.poses)

    def _only(self, items: tuple):
        if len(items) != 1:
            raise ValueError(f"the scene has {len(items)} objects, not one")
        return items[0]


class GraspSimulator:
    """The trial model of a scene's objects with one jaw size, reused for every trial on them."""

    def __init__(
        self,
        obj: PreparedObject | Sequence[PreparedObject],
        jaw: float,
        physics: PhysicsConfig | None = None,
        gripper: GripperConfig | None = None,
        trial: TrialConfig | None = None,
    ) -> None:
        self.physics = physics or PhysicsConfig()
        self.gripper = gripper or GripperConfig()
        self.trial = trial or TrialConfig()
        self.jaw = jaw
        objects = as_objects(obj)
        self.model = build_model(objects, self.physics, self.gripper, jaw)
        self.layout = Layout.of(self.model)
        self.geometry = GripperGeometry(self.gripper, jaw)
        self.script = TrialScript(self.geometry, self.trial, self.physics.timestep, [o.com for o in objects])
        self.precheck = Precheck(self.model, self.layout, self.geometry, self.trial)
        self.data = mujoco.MjData(self.model)
        self.nstate = mujoco.mj_stateSize(self.model, FULL)
        self.sleeps = bool(self.model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP)
        self._pools: dict[int, tuple[mujoco.rollout.Rollout, list[mujoco.MjData]]] = {}

    # --- shared pieces ---------------------------------------------------------------------------
    def plan(self, grasp: GraspPose) -> Plan:
        return self.script.plan(grasp)

    def reject(self, scene: ScenePoses, grasp: GraspPose) -> Outcome | None:
        """Kinematic pre-check alone (tens of µs): the rejection outcome, or None."""
        return self.precheck(scene, self.plan(grasp))

    def initial_state(self, scene: ScenePoses, plan: Plan) -> np.ndarray:
        """The full physics state a trial starts from (time 0, at rest)."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = self.script.initial_qpos(scene, plan, self.layout, self.model.nq)
        state = np.empty(self.nstate)
        mujoco.mj_getState(self.model, d, state, FULL)
        return state

    def _result(self, outcome: Outcome, monitor: Monitor, steps: int, state: np.ndarray) -> TrialResult:
        lifted = None
        if self.layout.objects > 1 and monitor.max_rise >= self.trial.min_lift:
            lifted = monitor.carried
        return TrialResult(outcome is Outcome.SUCCESS, outcome, float(monitor.rise), steps, state.copy(),
                           lifted)

    # --- one trial, step loop --------------------------------------------------------------------
    def run(
        self,
        scene: ScenePoses,
        grasp: GraspPose,
        callback: Callable[[int, mujoco.MjData], None] | None = None,
    ) -> TrialResult:
        """One trial with a plain ``mj_step`` loop; ``callback(step, data)`` runs after every step."""
        rejected, plan = self.precheck.admit(scene, self.plan(grasp))
        if rejected is not None:
            return TrialResult(False, rejected, 0.0, 0)
        m, d, lay = self.model, self.data, self.layout
        state = self.initial_state(scene, plan)
        mujoco.mj_setState(m, d, state, FULL)
        d.qacc_warmstart[:] = 0.0
        d.mocap_pos[lay.mocap] = plan.mocap_pos
        d.mocap_quat[lay.mocap] = plan.mocap_quat
        ctrl = self.script.controls([plan], 0, self.script.schedule.total)[0, :, : m.nu]
        monitor = self.script.monitor(scene, plan, lay)
        step = 0
        outcome = None
        for checkpoint in self.script.schedule.checkpoints(self.trial.check_every):
            while step < checkpoint:
                d.ctrl[:] = ctrl[step]
                mujoco.mj_step(m, d)
                step += 1
                if callback is not None:
                    callback(step, d)
            decided = monitor.observe(step, d.qpos)
            if decided is not None:
                outcome = decided
                break
            d.qacc_warmstart[:] = 0.0  # as a rollout chunk starts cold
        if outcome is None:
            raise RuntimeError("trial script ended undecided")  # the last checkpoint always decides
        mujoco.mj_getState(m, d, state, FULL)
        return self._result(outcome, monitor, step, state)

    # --- many trials, rollout --------------------------------------------------------------------
    def _pool(self, nthread: int) -> tuple[mujoco.rollout.Rollout, list[mujoco.MjData]]:
        if nthread not in self._pools:
            datas = [mujoco.MjData(self.model) for _ in range(max(1, nthread))]
            self._pools[nthread] = (mujoco.rollout.Rollout(nthread=nthread if nthread > 1 else 0), datas)
        return self._pools[nthread]

    def run_batch(
        self, scene: ScenePoses, grasps: Sequence[GraspPose], nthread: int = 0
    ) -> list[TrialResult]:
        """All trials of one scene; the same results as :meth:`run` on each, in the same order
        (which is what it runs, on one thread, where objects sleep: see the module docstring)."""
        if self.sleeps:
            return [self.run(scene, g) for g in grasps]
        results: list[TrialResult | None] = [None] * len(grasps)
        plans = [self.plan(g) for g in grasps]
        active = []
        for i, plan in enumerate(plans):
            rejected, plans[i] = self.precheck.admit(scene, plan)
            if rejected is not None:
                results[i] = TrialResult(False, rejected, 0.0, 0)
            else:
                active.append(i)
        for k in range(0, len(active), ROLLOUT_GROUP):  # bounds the trajectory buffers rollout returns
            self._rollout(scene, plans, active[k : k + ROLLOUT_GROUP], results, nthread)
        return results  # type: ignore[return-value]

    def _rollout(
        self,
        scene: ScenePoses,
        plans: list[Plan],
        active: list[int],
        results: list[TrialResult | None],
        nthread: int,
    ) -> None:
        roller, datas = self._pool(nthread)
        nq = self.model.nq
        monitors = {i: self.script.monitor(scene, plans[i], self.layout) for i in active}
        states = np.stack([self.initial_state(scene, plans[i]) for i in active])
        start = 0
        for checkpoint in self.script.schedule.checkpoints(self.trial.check_every):
            control = self.script.controls([plans[i] for i in active], start, checkpoint)
            traj, _ = roller.rollout(
                self.model,
                datas,
                states,
                control,
                control_spec=CONTROL_SPEC,
                nstep=checkpoint - start,
                initial_warmstart=np.zeros((len(active), self.model.nv)),
            )
            states = traj[:, -1, :]
            start = checkpoint
            keep = []
            for row, i in enumerate(active):
                decided = monitors[i].observe(checkpoint, states[row, 1 : 1 + nq])
                if decided is None:
                    keep.append(row)
                else:
                    results[i] = self._result(decided, monitors[i], checkpoint, states[row])
            active = [active[r] for r in keep]
            states = np.ascontiguousarray(states[keep])
            if not active:
                return
        raise RuntimeError("trial script ended undecided")  # the last checkpoint always decides

    def close(self) -> None:
        for roller, _ in self._pools.values():
            roller.close()
        self._pools.clear()


_cache: OrderedDict[tuple, GraspSimulator] = OrderedDict()


def simulator_for(
    obj: PreparedObject | Sequence[PreparedObject],
    jaw: float,
    physics: PhysicsConfig,
    gripper: GripperConfig,
    trial: TrialConfig,
) -> GraspSimulator:
    """A cached :class:`GraspSimulator` (model building costs milliseconds; trials reuse it)."""
    key = (
        *((o.hull_hash, float(o.mass), np.asarray(o.com, dtype=float).tobytes(),
           np.asarray(o.inertia, dtype=float).tobytes()) for o in as_objects(obj)),
        jaw,
        physics.model_dump_json(),
        gripper.model_dump_json(),
        trial.model_dump_json(),
    )
    if key in _cache:
        _cache.move_to_end(key)
        return _cache[key]
    sim = GraspSimulator(obj, jaw, physics, gripper, trial)
    _cache[key] = sim
    while len(_cache) > SIMULATOR_CACHE_SIZE:
        _cache.popitem(last=False)[1].close()
    return sim


def run_trials(
    scene: SceneState,
    poses: Sequence[GraspPose],
    *,
    physics: PhysicsConfig | None = None,
    gripper: GripperConfig | None = None,
    trial: TrialConfig | None = None,
    jaw: float | None = None,
    nthread: int = 0,
    batched: bool = True,
) -> list[TrialResult]:
    """Grasp trials of many poses on one scene, in input order.

    Each pose is tried with the configured jaw size nearest to ``pose.jaw`` (or with ``jaw`` for all).
    ``batched`` selects ``mujoco.rollout`` (on ``nthread`` threads) or the step loop; both give the
    same results.
    """
    physics, gripper, trial = physics or PhysicsConfig(), gripper or GripperConfig(), trial or TrialConfig()
    results: list[TrialResult | None] = [None] * len(poses)
    by_jaw: dict[float, list[int]] = {}
    for i, p in enumerate(poses):
        by_jaw.setdefault(snap_jaw(jaw if jaw is not None else p.jaw, gripper.jaw_sizes), []).append(i)
    for size, idx in sorted(by_jaw.items()):
        sim = simulator_for(scene.objects, size, physics, gripper, trial)
        chosen = [poses[i] for i in idx]
        if batched:
            out = sim.run_batch(scene.poses, chosen, nthread=nthread)
        else:
            out = [sim.run(scene.poses, p) for p in chosen]
        for i, r in zip(idx, out, strict=True):
            results[i] = r
    return results  # type: ignore[return-value]
