"""Learning: datasets, augmentation, splits, grasp detectors, training and evaluation (issue #12).

The only part of jacquard that imports torch, and only in its submodules: importing this package
loads nothing heavy, so the CLI imports ``jacquard.learn.*`` inside its learning commands.
"""
