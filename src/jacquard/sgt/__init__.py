"""Simulated grasp trials (SGT): judge predicted rectangles by running them in their scene.

One package for everything SGT, which ``jacquard sgt``, ``jacquard evaluate`` (``learn``) and the
service all call:

* :mod:`~jacquard.sgt.predictions`: prediction files (the peers' ``--jacquard-output``, CSV, JSON),
  the top-1 rule, and the one resolution rule (from the size predictions were made at to a scene's);
* :mod:`~jacquard.sgt.judge`: the per-scene step (rebuild a scene from the dataset folder alone, turn
  rectangles into grasps on its depth, run them) and :class:`~jacquard.sgt.judge.GraspOutcome`;
* :mod:`~jacquard.sgt.report`: :func:`~jacquard.sgt.report.evaluate_sgt` over many scenes and
  its :class:`~jacquard.sgt.report.SGTReport`.

Nothing is imported here, so reading a prediction file loads no simulator.
"""
