"""Every setting of every stage, as pydantic models: what scene.json and the dataset card record.

One module per stage (``sim``, ``objects``, ``annotate``, ``render``) and ``generate`` for all of
them together; each choice a setting offers is one tuple beside it (``objects.SIZE_LAWS``,
``render.IR_MODES``, ``generate.EXECUTORS``), which the settings, the CLI and its help all use.
Settings are data: the maths that follows from them lives in the stage that uses them.

This package is the bottom of the package: it imports only pydantic and the standard library
(never MuJoCo, Blender, OpenCV, trimesh or CoACD; ``tests/test_architecture.py`` checks it), so
reading, validating and comparing settings costs no heavy import. Nothing is imported here: the
stages import the module of their settings.
"""
