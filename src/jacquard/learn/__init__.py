"""Learning: train and evaluate grasp detectors (torch is imported only inside this package)."""
