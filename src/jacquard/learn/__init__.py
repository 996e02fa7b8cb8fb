"""Training and evaluating grasp detectors (the only place torch is imported)."""
