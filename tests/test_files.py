"""Written files are readable by others on a shared folder, and the CLI says its version."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from jacquard import io as io_module
from jacquard.cli import app
from jacquard.formats.jacquard import write_scene
from jacquard.io import FILE_MODE, write_text_atomic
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


@pytest.mark.parametrize(("umask", "expected"), [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600)])
def test_atomic_writes_follow_the_process_umask(tmp_path: Path, umask: int, expected: int) -> None:
    """In a process started under ``umask``, an atomic write gets what open() would give there."""
    code = (f"import os; os.umask({umask}); from jacquard.io import write_text_atomic; "
            f"write_text_atomic({str(tmp_path / 'f.txt')!r}, 'x')")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert mode(tmp_path / "f.txt") == expected


def test_version() -> None:
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0 and result.output.startswith("jacquard ")


def test_atomic_write_syncs_the_file_before_the_rename_and_the_folder_after(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What makes "a scene is visible only when complete" survive a power loss (real calls, recorded)."""
    events: list[tuple[str, str]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        real_fsync(fd)

    def replace(src: str, dst: str) -> None:
        events.append(("rename", str(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(io_module.os, "fsync", fsync)
    monkeypatch.setattr(io_module.os, "replace", replace)
    target = tmp_path / "grasps.txt"
    write_text_atomic(target, "1;2;3;4;5\r\n")
    assert [kind for kind, _ in events] == ["fsync", "rename", "fsync"]
    assert Path(events[0][1]).parent == tmp_path and Path(events[0][1]).name.endswith(".tmp")  # the file
    assert events[1][1] == str(target) and events[2][1] == str(tmp_path)  # then its folder
    assert target.read_bytes() == b"1;2;3;4;5\r\n" and mode(target) == FILE_MODE


def test_exclusive_write_never_replaces(tmp_path: Path) -> None:
    target = tmp_path / "dataset.json"
    write_text_atomic(target, "first", exclusive=True)
    with pytest.raises(FileExistsError):
        write_text_atomic(target, "second", exclusive=True)
    assert target.read_text() == "first" and mode(target) == FILE_MODE
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dataset.json"]  # no temporary left
