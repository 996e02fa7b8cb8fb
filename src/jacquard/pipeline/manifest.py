"""The manifest: one JSON line per finished scene (status, seconds per stage, counts, error).

Appended by the main process as results arrive, flushed and synced per line, so a killed run keeps
every record it printed. A line cut short by a kill is ignored when read back; the last record of a
scene wins.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

MANIFEST = "manifest.jsonl"


def read_manifest(root: str | Path) -> dict[str, dict]:
    path = Path(root) / MANIFEST
    records: dict[str, dict] = {}
    if not path.is_file():
        return records
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a partial last line from a killed run
        if isinstance(rec, dict) and "scene" in rec:
            records[rec["scene"]] = rec
    return records


class ManifestWriter:
    def __init__(self, root: str | Path) -> None:
        self.path = Path(root) / MANIFEST
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # A killed run may have left half a line: start on a fresh line.
        needs_newline = self.path.is_file() and self.path.stat().st_size > 0 and \
            not self.path.read_bytes().endswith(b"\n")
        self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 - kept open for the run
        if needs_newline:
            self._f.write("\n")

    def append(self, outcome) -> None:
        rec = {"scene": f"{outcome.k}_{outcome.object}", **asdict(outcome)}
        self._f.write(json.dumps(rec, sort_keys=True) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> ManifestWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
