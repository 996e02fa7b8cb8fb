"""Benchmark: do faster trial settings give the same labels? Outcome agreement on the same candidates.

Run: ``python benchmarks/bench_trial_agreement.py --from DATASET [--scenes 20] [--candidates 200]
[--reference NAME] [--variant NAME=JSON ...] [--seed 0]``

For each scene of a generated dataset (its ``scene.json``: the object rebuilt, its pose, its own
physics, gripper and trial), the same rectangles are run through every setting: ``--candidates``
drawn by the annotation sampler on the scene's depth (seeded per scene; the first-pass 2 cm jaw) and
the scene's written grasps (every row of ``grasps.txt``, with its own jaw). A setting is a JSON
object of overrides of the scene's ``physics`` / ``trial`` / ``gripper``, named on the command line;
``--reference`` (default ``reference``) is the one the others are compared with.

Printed per setting: CPU seconds of the trials (``time.process_time``: per core), the speed-up
over the reference in the same run, simulated steps per trial, and

* **agreement**: the share of the candidate trials the reference simulated (not rejected by its
  kinematic pre-check) whose success agrees with the reference's; target ≥ 97%;
* the confusion (successes gained and lost);
* **old labels kept**: the share of the dataset's written grasps that still succeed under the
  setting. Not a target: written grasps are the reference's successes, so the marginal ones among
  them fail under any change at all (regression to the mean). The labels a setting writes itself
  are re-simulated by SGT under that same setting, bit for bit, so their self-consistency stays
  what ``bench_labels.py`` measures (100% so far).

Built-in settings (``SETTINGS``), each the reference with one change so that it means the same on
any dataset: ``reference`` (the trial as specified: 10 cm approach simulated in 0.5 s, 0.5 s close,
0.6 s lift and move, 0.2 s hold), ``default`` (the scene's own settings), ``defaults`` (this
version's default trial and physics), shorter phases one by one and together, the kinematic
approach alone and with shorter phases, and engine settings (contact islands off, a 3 ms step, one
contact per pair, a pyramidal cone, the early-stop check every 50 steps).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from jacquard.annotate.annotate import grasp_pose
from jacquard.annotate.sampler import draw_candidates
from jacquard.config.annotate import AnnotationConfig
from jacquard.config.sim import PhysicsConfig, TrialConfig
from jacquard.formats.jacquard import JacquardDataset
from jacquard.grasp import GraspPose
from jacquard.seeds import derive_seed
from jacquard.sgt.judge import load_scene
from jacquard.sim.trial import run_trials

# The trial as specified (simulated 10 cm approach in 0.5 s, 0.5 s close, 0.6 s lift and move, 0.2 s
# hold, contact islands): what the other settings are compared with, and what bench_trials runs
# PyBullet on. Every built-in setting is the reference with one change, whatever the dataset's own.
REFERENCE_TRIAL = {"approach_distance": 0.10, "approach_time": 0.5, "close_time": 0.5,
                   "lift_time": 0.6, "move_time": 0.6, "hold_time": 0.2}
REFERENCE_PHYSICS = {"islands": True}


def changed(trial: dict | None = None, physics: dict | None = None) -> dict:
    """The reference with ``trial`` and ``physics`` overrides."""
    return {
        "trial": {**REFERENCE_TRIAL, **(trial or {})},
        "physics": {**REFERENCE_PHYSICS, **(physics or {})},
    }


SHORT = {"approach_distance": 0.05, "approach_time": 0.25, "close_time": 0.3, "hold_time": 0.1}
KINEMATIC_SHORT = {"approach_time": 0.0, "close_time": 0.3, "hold_time": 0.1}
SETTINGS: dict[str, dict] = {
    "reference": changed(),
    "default": {},  # the scene's own settings
    "defaults": {"trial": TrialConfig().to_dict(), "physics": PhysicsConfig().to_dict()},  # this version's
    # shorter phases
    "approach-5cm": changed({"approach_distance": 0.05, "approach_time": 0.25}),
    "approach-2cm": changed({"approach_distance": 0.02, "approach_time": 0.1}),
    "close-0.4s": changed({"close_time": 0.4}),
    "hold-0.1s": changed({"hold_time": 0.1}),
    "short": changed(SHORT),
    "short+fast-lift": changed({**SHORT, "lift_time": 0.45, "move_time": 0.45}),
    # a kinematic approach (the path swept, not simulated), alone and with shorter phases
    "kinematic": changed({"approach_time": 0.0}),
    "kinematic+short": changed(KINEMATIC_SHORT),
    "kinematic+short+lift-0.5s": changed({**KINEMATIC_SHORT, "lift_time": 0.5, "move_time": 0.5}),
    # the engine
    "no-islands": changed(physics={"islands": False}),
    "step-3ms": changed(physics={"timestep": 0.003, "solref": [0.006, 1.0]}),
    "no-multiccd": changed(physics={"multiccd": False}),
    "pyramidal-cone": changed(physics={"cone": "pyramidal"}),
    "check-every-50": changed({"check_every": 50}),
}


@dataclass
class Tally:
    seconds: float = 0.0
    steps: int = 0
    simulated: int = 0
    outcomes: list[bool | None] = field(default_factory=list)  # candidate successes (None: rejected)
    written_ok: int = 0
    written: int = 0


def apply(scene, overrides: dict):
    """The scene's simulation with ``overrides`` (``physics`` / ``trial`` / ``gripper`` dicts)."""
    parts = {}
    for key in ("physics", "trial", "gripper"):
        current = getattr(scene, key)
        parts[key] = current.model_validate({**current.model_dump(), **overrides.get(key, {})})
    return replace(scene, **parts)


def run(scene, poses: list[GraspPose], overrides: dict, jaw: float | None):
    s = apply(scene, overrides)
    t = time.process_time()
    out = run_trials(s.state, poses, physics=s.physics, gripper=s.gripper, trial=s.trial, jaw=jaw)
    return out, time.process_time() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--from", dest="dataset", type=Path, required=True, help="a generated dataset")
    ap.add_argument("--scenes", type=int, default=20, help="at most this many scenes (spread over the set)")
    ap.add_argument("--candidates", type=int, default=200, help="sampler candidates per scene")
    ap.add_argument("--reference", default="reference")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME=JSON",
                    help='a setting, e.g. fast=\'{"physics": {"timestep": 0.003, "solref": [0.006, 1]}}\'')
    ap.add_argument("--only", nargs="*", help="run only these named settings (and the reference)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    settings = dict(SETTINGS)
    for v in args.variant:
        name, _, spec = v.partition("=")
        settings[name] = json.loads(spec)
    if args.only:
        settings = {k: settings[k] for k in settings if k in args.only or k == args.reference}
    names = [args.reference, *[n for n in settings if n != args.reference]]

    dataset = JacquardDataset(args.dataset)
    scenes = [s for s in dataset if s.has("scene")]
    step = max(1, len(scenes) // args.scenes)
    scenes = scenes[::step][: args.scenes]
    sampler = AnnotationConfig().sampler.model_copy(update={"candidates": args.candidates})
    tallies = {n: Tally() for n in names}
    for js in scenes:
        loaded = load_scene(dataset.root, js)
        scene, camera, depth = loaded.scene, loaded.record.camera, loaded.depth
        rng = np.random.default_rng(derive_seed(args.seed, js.name))
        candidates = draw_candidates(camera, depth, scene.mask, sampler, rng)
        poses = [p for g in candidates if (p := grasp_pose(loaded.view, g, scene.trial)) is not None]
        written = [p for g in js.grasps if (p := grasp_pose(loaded.view, g, scene.trial)) is not None]
        line = f"  {js.name:28s} {len(poses):4d} candidates {len(written):4d} written |"
        for n in names:
            t = tallies[n]
            out, sec = run(scene, poses, settings[n], jaw=sampler.jaw_m)
            out_w, sec_w = run(scene, written, settings[n], jaw=None)
            t.seconds += sec + sec_w
            t.steps += sum(r.steps for r in out) + sum(r.steps for r in out_w)
            t.simulated += sum(r.steps > 0 for r in out) + sum(r.steps > 0 for r in out_w)
            t.outcomes += [None if r.reason.rejected else r.success for r in out]
            t.written += len(out_w)
            t.written_ok += sum(r.success for r in out_w)
            line += f" {n} {sum(r.success for r in out)}/{sum(r.steps > 0 for r in out)}"
        print(line, flush=True)

    ref = tallies[args.reference]
    print(f"\n{len(scenes)} scenes of {args.dataset}; reference: {args.reference}\n")
    print(f"{'setting':14s} {'CPU s':>7s} {'speed-up':>8s} {'steps/trial':>11s} {'agreement':>10s} "
          f"{'gained':>7s} {'lost':>5s} {'old labels kept':>16s}")
    for n in names:
        t = tallies[n]
        # A candidate the setting rejects kinematically but the reference simulated counts as a failure.
        pairs = [(a, bool(b)) for a, b in zip(ref.outcomes, t.outcomes, strict=True) if a is not None]
        agree = np.mean([a == b for a, b in pairs]) if pairs else float("nan")
        gained = sum(b and not a for a, b in pairs)
        lost = sum(a and not b for a, b in pairs)
        kept = t.written_ok / t.written if t.written else float("nan")
        ok = "ok" if agree >= 0.97 else "!!"
        steps = t.steps / max(t.simulated, 1)
        print(f"{n:14s} {t.seconds:7.1f} {ref.seconds / t.seconds:7.2f}× {steps:11.0f} "
              f"{agree:10.2%} {gained:7d} {lost:5d} {kept:15.2%}  {ok}")
    print(f"\nsimulated candidate trials compared: {sum(o is not None for o in ref.outcomes)} "
          f"(reference successes {sum(bool(o) for o in ref.outcomes)}); written grasps: {ref.written}")
    print(json.dumps({n: settings[n] for n in names}))


if __name__ == "__main__":
    main()
