"""MuJoCo simulation: settling a dropped object, the parallel-jaw gripper, and grasp trials.

One job per module: ``config`` (every parameter), ``model`` (MJCF/MjModel per object and jaw size),
``gripper`` (geometry and actuation), ``settle`` (drop and rest), ``script`` (the trial's controls
and outcome rules), ``reject`` (kinematic pre-check), ``trial`` (running trials, one by one or batched),
``testing`` (analytic test objects). The ``settle`` function is not re-exported here, so that
``jacquard.sim.settle`` stays the module: ``from jacquard.sim.settle import settle``.
"""

from jacquard.config.sim import GripperConfig, PhysicsConfig, SettleConfig, TrialConfig
from jacquard.sim.gripper import GripperGeometry, snap_jaw
from jacquard.sim.model import ModelError, build_mjcf, build_model
from jacquard.sim.script import Outcome
from jacquard.sim.settle import ObjectPose, SettleError, SettleResult
from jacquard.sim.trial import GraspSimulator, SceneState, TrialResult, run_trials, simulator_for

__all__ = [
    "GraspSimulator",
    "GripperConfig",
    "GripperGeometry",
    "ModelError",
    "ObjectPose",
    "Outcome",
    "PhysicsConfig",
    "SceneState",
    "SettleConfig",
    "SettleError",
    "SettleResult",
    "TrialConfig",
    "TrialResult",
    "build_mjcf",
    "build_model",
    "run_trials",
    "simulator_for",
    "snap_jaw",
]
