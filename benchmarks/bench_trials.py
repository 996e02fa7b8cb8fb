"""Benchmark: grasp trials per second per core, MuJoCo vs a PyBullet reference; candidates per second.

Run: ``python benchmarks/bench_trials.py [--trials 8] [--candidates 200] [--seed 0]``

* **trials/s/core**: fully simulated trials (good top-down grasps with small random jitter, none
  rejected by the pre-check) on a few boxes and cylinders, in MuJoCo (step loop and
  ``mujoco.rollout``) and in the PyBullet reference (``pybullet_reference.py``: same gripper, same
  controls, same outcome rules). Two trials: the **default** (kinematic approach, shorter close and
  hold) and the **reference**, the trial as specified (``bench_trial_agreement.REFERENCE_TRIAL``:
  the approach simulated, longer phases). Printed: the engine ratio (PyBullet / MuJoCo, each running
  the same trial) and the ratio of MuJoCo's default trial against PyBullet's reference trial
  (target >= 8x: the speed of the engine and of the trial together; ``bench_trial_agreement.py``
  measures that the default trial keeps the reference's outcomes). Times are CPU seconds of this
  process (``time.process_time``), i.e. per core, which is robust to other jobs sharing the machine.
* **candidates/s/core**: random candidates around each object (centre on the surface under a random
  point of the object's footprint + 2 cm, approach tilted up to 20° from vertical, random closing
  angle, opening 1-10 cm, 2 cm jaws) through ``GraspSimulator.run_batch``, kinematic rejections
  included. Target >= 200/s. The cost of one kinematic check alone is reported in µs.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from bench_trial_agreement import REFERENCE_PHYSICS, REFERENCE_TRIAL

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.sim_shapes import box, cylinder  # the analytic test objects

from jacquard.config.sim import PhysicsConfig, TrialConfig
from jacquard.grasp import GraspPose
from jacquard.objects.types import PreparedObject
from jacquard.sim.settle import ObjectPose, settle
from jacquard.sim.trial import GraspSimulator
from pybullet_reference import BulletTrial

JAW = 0.02


def test_objects() -> list[PreparedObject]:
    return [
        box(0.05, 0.05, 0.05),
        box(0.08, 0.04, 0.03),
        box(0.15, 0.07, 0.05, density=300),
        cylinder(0.025, 0.12),
        cylinder(0.035, 0.08),
    ]


def world_hull(obj: PreparedObject, pose: ObjectPose) -> np.ndarray:
    return np.concatenate([h @ pose.rotation.T + pose.position for h in obj.hulls])


def good_grasps(obj: PreparedObject, pose: ObjectPose, n: int, rng: np.random.Generator) -> list[GraspPose]:
    """Top-down grasps at the top centre, closing across the footprint's narrow axis, jittered."""
    pts = world_hull(obj, pose)
    xy = pts[:, :2] - pts[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    narrow = vt[1]
    width = float(np.ptp(xy @ narrow))
    base = np.arctan2(narrow[1], narrow[0])
    out = []
    for _ in range(n):
        a = base + rng.uniform(-0.15, 0.15)
        centre = np.r_[pts[:, :2].mean(axis=0) + rng.uniform(-0.003, 0.003, 2), pts[:, 2].max()]
        out.append(GraspPose(centre, [0, 0, -1], [np.cos(a), np.sin(a), 0], width, JAW))
    return out


def random_candidates(
    sim: GraspSimulator, obj: PreparedObject, pose: ObjectPose, n: int, rng: np.random.Generator
) -> list[GraspPose]:
    """Candidates as an image sampler would give them: centres on the surface seen from above."""
    d = mujoco.MjData(sim.model)
    d.qpos[:7] = pose.qpos
    mujoco.mj_kinematics(sim.model, d)
    pts = world_hull(obj, pose)
    lo, hi = pts[:, :2].min(axis=0) - 0.02, pts[:, :2].max(axis=0) + 0.02
    geomid = np.zeros(1, dtype=np.int32)
    out = []
    for _ in range(n):
        xy = rng.uniform(lo, hi)
        dist = mujoco.mj_ray(sim.model, d, np.r_[xy, 1.0], np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
        tilt, azim, theta = np.deg2rad(rng.uniform(0, 20)), rng.uniform(0, 2 * np.pi), rng.uniform(0, np.pi)
        approach = np.array([np.sin(tilt) * np.cos(azim), np.sin(tilt) * np.sin(azim), -np.cos(tilt)])
        out.append(
            GraspPose(
                np.r_[xy, 1.0 - dist],
                approach,
                [np.cos(theta), np.sin(theta), 0.0],
                rng.uniform(0.01, 0.10),
                JAW,
            )
        )
    return out


@dataclass
class Row:
    name: str
    trials: int
    mj_loop: float  # CPU s, default trial
    mj_rollout: float
    mj_threads_wall: float  # wall s, rollout on 2 threads
    mj_ref: float  # CPU s, rollout of the reference trial
    pb: float  # CPU s, PyBullet on the default trial
    pb_ref: float  # CPU s, PyBullet on the reference trial
    mj_steps: int
    pb_steps: int
    mj_success: int
    pb_success: int
    candidates: int = 0
    cand_time: float = 0.0
    check_us: float = 0.0
    outcomes: Counter | None = None


def cpu(fn):
    t = time.process_time()
    out = fn()
    return out, time.process_time() - t


def bullet(obj: PreparedObject, pose: ObjectPose, grasps: list[GraspPose], trial: TrialConfig):
    ref = BulletTrial(obj, JAW, trial=trial)
    out, seconds = cpu(lambda: [ref.run(pose, g) for g in grasps])
    ref.close()
    return out, seconds


def bench_object(obj: PreparedObject, args: argparse.Namespace, rng: np.random.Generator) -> Row:
    pose = settle(obj, args.seed).require().pose
    sim = GraspSimulator(obj, JAW)
    reference = TrialConfig(**REFERENCE_TRIAL)
    ref_sim = GraspSimulator(obj, JAW, physics=PhysicsConfig(**REFERENCE_PHYSICS), trial=reference)
    grasps = [
        g
        for g in good_grasps(obj, pose, 4 * args.trials, rng)
        if sim.reject(pose, g) is None and ref_sim.reject(pose, g) is None
    ][: args.trials]
    loop, t_loop = cpu(lambda: [sim.run(pose, g) for g in grasps])
    batch, t_roll = cpu(lambda: sim.run_batch(pose, grasps))
    wall = time.perf_counter()
    threaded = sim.run_batch(pose, grasps, nthread=2)
    wall = time.perf_counter() - wall
    assert all(a.same_as(b) for a, b in zip(threaded, batch, strict=True)), "threads change the results"
    assert all(a.same_as(b) for a, b in zip(loop, batch, strict=True)), "rollout differs from the loop"
    _, t_ref = cpu(lambda: ref_sim.run_batch(pose, grasps))
    pb_default, t_pb = bullet(obj, pose, grasps, sim.trial)
    _, t_pb_ref = bullet(obj, pose, grasps, reference)
    row = Row(
        obj.name,
        len(grasps),
        t_loop,
        t_roll,
        wall,
        t_ref,
        t_pb,
        t_pb_ref,
        sum(r.steps for r in batch),
        sum(s for _, s in pb_default),
        sum(r.success for r in batch),
        sum(o.value == "success" for o, _ in pb_default),
    )
    cands = random_candidates(sim, obj, pose, args.candidates, rng)
    results, row.cand_time = cpu(lambda: sim.run_batch(pose, cands))
    row.candidates = len(cands)
    row.outcomes = Counter(r.reason.value for r in results)
    plans = [sim.plan(g) for g in cands]
    _, t_check = cpu(lambda: [sim.precheck(pose, p) for p in plans for _ in range(5)])
    row.check_us = t_check / (5 * len(plans)) * 1e6
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8, help="fully simulated trials per object and engine")
    ap.add_argument("--candidates", type=int, default=200, help="random candidates per object")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = [bench_object(o, args, rng) for o in test_objects()]

    print(
        f"\nMuJoCo {mujoco.__version__} vs PyBullet, trials per CPU second of one core; "
        "trial = approach, close, lift, move, hold, release\n"
        "default: this version's trial (kinematic approach); reference: the trial as specified\n"
    )
    head = (
        f"{'object':<22}{'n':>3} {'MJ loop':>8}{'MJ rollout':>11}{'PB':>7}{'engine':>7}"
        f"{'MJ ref':>8}{'PB ref':>8}{'engine':>7}{'default/PB ref':>15}{'succ MJ/PB':>11}"
    )
    print(f"{'':<26}{'--- default trial ----------------':<34}{'--- reference trial --':<23}")
    print(head)
    print("-" * len(head))

    def line(name: str, n: int, loop: float, roll: float, pb: float, ref: float, pb_ref: float) -> str:
        return (
            f"{name:<22}{n:>3} {n / loop:>8.1f}{n / roll:>11.1f}{n / pb:>7.1f}{pb / roll:>6.2f}×"
            f"{n / ref:>8.1f}{n / pb_ref:>8.1f}{pb_ref / ref:>6.2f}×{pb_ref / roll:>14.2f}×"
        )

    for r in rows:
        print(line(r.name, r.trials, r.mj_loop, r.mj_rollout, r.pb, r.mj_ref, r.pb_ref)
              + f"{r.mj_success:>6}/{r.pb_success}")
    n = sum(r.trials for r in rows)
    totals = [sum(getattr(r, k) for r in rows) for k in ("mj_loop", "mj_rollout", "pb", "mj_ref", "pb_ref")]
    print("-" * len(head))
    print(line("all", n, *totals))
    t_roll, t_pb_ref = totals[1], totals[4]
    steps = sum(r.mj_steps for r in rows) / n
    print(
        f"\nMuJoCo default trial against PyBullet reference trial: {t_pb_ref / t_roll:.2f}× "
        f"(target 8×); {steps:.0f} steps per default trial"
    )

    wall = sum(r.mj_threads_wall for r in rows)
    print(f"MuJoCo rollout on 2 threads: {n / wall:.1f} trials/s wall clock (same results as 1 thread)")

    print(f"\n{'object':<22}{'candidates':>11}{'cand/s':>9}{'rejected':>10}{'check µs':>10}  outcomes")
    for r in rows:
        rejected = sum(v for k, v in r.outcomes.items() if k.startswith("rejected"))
        print(
            f"{r.name:<22}{r.candidates:>11}{r.candidates / r.cand_time:>9.0f}"
            f"{rejected / r.candidates:>10.0%}{r.check_us:>10.1f}  {dict(r.outcomes.most_common())}"
        )
    nc = sum(r.candidates for r in rows)
    print(f"{'all':<22}{nc:>11}{nc / sum(r.cand_time for r in rows):>9.0f}")


if __name__ == "__main__":
    main()
