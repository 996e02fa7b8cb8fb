"""jacquard: generate, evaluate and learn from robotic grasp datasets in the Jacquard format."""

__version__ = "0.1.0"
