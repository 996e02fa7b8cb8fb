"""Generate a dataset: the library's entry point (``jacquard generate``).

It only orchestrates: the settings are :class:`jacquard.config.generate.GenerateConfig`, one scene's stages
are :mod:`jacquard.pipeline.stages`, planning, resuming and running the scenes on workers is
:func:`jacquard.pipeline.run.generate_dataset`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from jacquard.config.generate import GenerateConfig
from jacquard.pipeline.outcome import GenerateSummary, SceneOutcome
from jacquard.pipeline.run import generate_dataset


def generate(spec: str, out: str | Path, config: GenerateConfig | None = None,
             progress: Callable[[SceneOutcome], None] | None = None, **run_options) -> GenerateSummary:
    """Generate a dataset (or finish one): see :func:`jacquard.pipeline.run.generate_dataset`."""
    return generate_dataset(spec, out, config, progress, **run_options)
