"""Written files are readable by others on a shared folder, and the CLI says its version."""

from __future__ import annotations

import stat
from pathlib import Path

from typer.testing import CliRunner

from jacquard.cli import app
from jacquard.formats.jacquard import write_scene
from jacquard.io import write_text_atomic
from tests.conftest import make_scene_arrays


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_written_files_get_the_mode_open_would_give(tmp_path: Path) -> None:
    """Under the usual umask 022 that is 0644, not mkstemp's 0600: others on a shared folder can read."""
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    write_text_atomic(tmp_path / "atomic.txt", "x")
    write_scene(tmp_path / "data", "obj", 0, **make_scene_arrays(32, seed=0))
    written = sorted((tmp_path / "data" / "obj").iterdir())
    assert len(written) == 5  # nothing hidden left behind
    assert {mode(p) for p in [tmp_path / "atomic.txt", *written]} == {mode(plain)}
    assert mode(plain) & stat.S_IRGRP or mode(plain) == 0o600  # a umask of 077 would make 0600 anyway


def test_version() -> None:
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.startswith("jacquard ")
