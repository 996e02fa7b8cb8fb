"""Test-only: ``python tests/inject_faults.py ARGS...`` runs ``jacquard ARGS...`` with faults injected.

Scenes named in ``JACQUARD_TEST_SEGFAULT`` (comma-separated ``<k>_<object>``) make their worker
process kill itself with SIGSEGV, as a segfault in native code would; scenes named in
``JACQUARD_TEST_BUG`` raise a TypeError, as a programming error would; the scene named in
``JACQUARD_TEST_SIGTERM_ONCE`` (``<k>_<object>:<marker file>``) has its worker sent SIGTERM the first
time (when the marker file does not exist yet), as ``scancel`` would. The patch is made at import,
outside the main guard, so the local pool's workers make it too: the spawn start method runs the
parent's main script (as ``__mp_main__``) in each worker before it takes work. Nothing in the package
reads these variables; only this script does.
"""

from __future__ import annotations

import os
import resource
import signal
import sys

import jacquard.pipeline.worker as worker

_real_generate_scene = worker.generate_scene


def _named(variable: str, scene: str) -> bool:
    return scene in os.environ.get(variable, "").split(",")


def faulty_generate_scene(obj, k, out, config):
    scene = f"{k}_{obj.name}"
    if _named("JACQUARD_TEST_SEGFAULT", scene):
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))  # no core file
        os.kill(os.getpid(), signal.SIGSEGV)
    once, _, marker = os.environ.get("JACQUARD_TEST_SIGTERM_ONCE", "").partition(":")
    if once == scene and not os.path.exists(marker):
        open(marker, "w").close()
        os.kill(os.getpid(), signal.SIGTERM)
    if _named("JACQUARD_TEST_BUG", scene):
        raise TypeError(f"injected bug in scene {scene}")
    return _real_generate_scene(obj, k, out, config)


worker.generate_scene = faulty_generate_scene

if __name__ == "__main__":
    from jacquard.cli import main

    sys.argv = ["jacquard", *sys.argv[1:]]
    main()
