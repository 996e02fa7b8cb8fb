"""The service's job store: submissions, their predictions and one outcome per prediction, in SQLite.

WAL journal (readers never wait for the writer), every write in one transaction, so a server killed
at any instant leaves either all of a write or none of it. An outcome's primary key is its
prediction's (submission, index): a second outcome for the same grasp cannot exist, and storing one
again is ignored, so a unit of work run twice (after a crash) counts once. The schema is versioned
(``meta.schema_version``); a store written by a newer version is refused, not guessed at, and an older
one is brought up to date when opened (version 2 added each submission's owner: version-1 submissions
have none, and only an admin, or anyone on an open server, sees them; version 3 each outcome's
``object``, the id of the object lifted in a scene of several, None elsewhere and in older stores).

Every submission belongs to its ``owner`` (the caller key of :class:`~jacquard.service.guard.Caller`):
the reads take an ``owner`` and then find only that owner's submissions (None: every submission).
"""

from __future__ import annotations

import sqlite3
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from jacquard.errors import DataError

SCHEMA_VERSION = 3
STATUSES = ("queued", "running", "done", "failed")
UNFINISHED = ("queued", "running")
DAY = 86_400.0  # seconds: the window of the scored-submission budget

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS submissions (
    id TEXT PRIMARY KEY,
    filename TEXT NOT NULL,
    created REAL NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    error TEXT,
    format TEXT NOT NULL,
    resolution INTEGER,
    predictions INTEGER NOT NULL,
    rect_accuracy REAL,
    rect_images INTEGER NOT NULL,
    owner TEXT
);
CREATE TABLE IF NOT EXISTS predictions (
    submission TEXT NOT NULL REFERENCES submissions (id),
    idx INTEGER NOT NULL,
    scene TEXT NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, theta REAL NOT NULL, opening REAL NOT NULL, jaw REAL NOT NULL,
    PRIMARY KEY (submission, idx)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS scenes (
    submission TEXT NOT NULL REFERENCES submissions (id),
    scene TEXT NOT NULL,
    predictions INTEGER NOT NULL,
    rect_correct INTEGER,
    PRIMARY KEY (submission, scene)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS outcomes (
    submission TEXT NOT NULL,
    idx INTEGER NOT NULL,
    judged INTEGER NOT NULL,
    success INTEGER,
    reason TEXT NOT NULL,
    lift REAL,
    object INTEGER,
    PRIMARY KEY (submission, idx),
    FOREIGN KEY (submission, idx) REFERENCES predictions (submission, idx)
) WITHOUT ROWID;
"""
_INDEXES = "CREATE INDEX IF NOT EXISTS submissions_by_owner ON submissions (owner, created);"


class BudgetSpent(Exception):
    """The owner has had its scored submissions of the day (429); ``wait``: seconds until the next."""

    def __init__(self, wait: float, used: int) -> None:
        super().__init__(f"{used} submissions scored in the last 24 h")
        self.wait, self.used = wait, used

Grasp5 = tuple[float, float, float, float, float]


@dataclass(frozen=True)
class PendingPrediction:
    index: int
    scene: str
    grasp: Grasp5


@dataclass(frozen=True)
class StoredOutcome:
    """What a worker found for one prediction (``success`` and ``lift`` are None when unjudged;
    ``object``: the id of the object lifted in a scene of several, else None)."""

    index: int
    judged: bool
    success: bool | None
    reason: str
    lift: float | None
    object: int | None = None


class SubmissionDB:
    """One SQLite file; a connection per thread (sqlite3 connections are not shared across threads)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._local = threading.local()
        self._migrate()

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")  # with WAL: durable across process crashes
            conn.execute("PRAGMA foreign_keys=ON")
            conn.row_factory = sqlite3.Row
            self._local.conn = conn
        return conn

    def _write(self):
        """A write transaction (BEGIN IMMEDIATE: the write lock is taken up front, no upgrade races)."""
        return _Transaction(self._conn())

    def _migrate(self) -> None:
        conn = self._conn()
        try:
            conn.executescript(_SCHEMA)  # idempotent (IF NOT EXISTS); executescript commits on its own
            with self._write():
                row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
                if row is not None and int(row["value"]) > SCHEMA_VERSION:
                    raise DataError(self.path, f"job store schema version {row['value']} is newer than "
                                               f"this jacquard's ({SCHEMA_VERSION})")
                columns = {r["name"] for r in conn.execute("PRAGMA table_info(submissions)")}
                if "owner" not in columns:  # a version-1 store
                    conn.execute("ALTER TABLE submissions ADD COLUMN owner TEXT")
                if "object" not in {r["name"] for r in conn.execute("PRAGMA table_info(outcomes)")}:
                    conn.execute("ALTER TABLE outcomes ADD COLUMN object INTEGER")  # a version-2 store
                conn.execute(_INDEXES)
                conn.execute("INSERT OR REPLACE INTO meta VALUES ('schema_version', ?)",
                             (str(SCHEMA_VERSION),))
        except sqlite3.DatabaseError as e:
            raise DataError(self.path, f"not a usable SQLite job store ({e})") from e

    @property
    def journal_mode(self) -> str:
        return self._conn().execute("PRAGMA journal_mode").fetchone()[0]

    # --- writes ------------------------------------------------------------------------------------

    def add_submission(self, sid: str, filename: str, fmt: str, resolution: int | None,
                       predictions: Sequence[tuple[str, Grasp5]], scenes: dict[str, bool | None],
                       rect_accuracy: float | None, rect_images: int, owner: str | None = None,
                       per_day: int | None = None) -> None:
        """A new submission, queued, with all its predictions and per-scene rectangle results.

        ``per_day``: refuse it (BudgetSpent) when ``owner`` has had that many in the last 24 h, checked in
        the same transaction, so that concurrent uploads cannot pass the budget together."""
        counts: dict[str, int] = {}
        for scene, _ in predictions:
            counts[scene] = counts.get(scene, 0) + 1
        conn = self._conn()
        with self._write():
            now = time.time()
            if per_day is not None:
                self.check_budget(owner, per_day, now)
            conn.execute("INSERT INTO submissions VALUES (?, ?, ?, 'queued', NULL, ?, ?, ?, ?, ?, ?)",
                         (sid, filename, now, fmt, resolution, len(predictions), rect_accuracy,
                          rect_images, owner))
            conn.executemany("INSERT INTO predictions VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                             ((sid, i, scene, *g) for i, (scene, g) in enumerate(predictions)))
            conn.executemany("INSERT INTO scenes VALUES (?, ?, ?, ?)",
                             ((sid, s, n, None if scenes.get(s) is None else int(scenes[s]))
                              for s, n in counts.items()))

    def set_status(self, sid: str, status: str, error: str | None = None) -> None:
        if status not in STATUSES:
            raise ValueError(f"unknown status {status!r}")
        with self._write():
            self._conn().execute("UPDATE submissions SET status = ?, error = ? WHERE id = ?",
                                 (status, error, sid))

    def add_outcomes(self, sid: str, outcomes: Iterable[StoredOutcome]) -> int:
        """Store outcomes (those already stored are left as they are); returns how many were new."""
        conn = self._conn()
        with self._write():
            before = conn.total_changes
            conn.executemany(
                "INSERT OR IGNORE INTO outcomes (submission, idx, judged, success, reason, lift, object) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                ((sid, o.index, int(o.judged), None if o.success is None else int(o.success), o.reason,
                  o.lift, o.object) for o in outcomes))
            return conn.total_changes - before

    def finish_if_complete(self, sid: str) -> bool:
        """Mark the submission done when every prediction has its outcome; whether it is done."""
        conn = self._conn()
        with self._write():
            row = conn.execute("SELECT s.predictions, s.status, (SELECT count(*) FROM outcomes o WHERE "
                               "o.submission = s.id) AS done FROM submissions s WHERE s.id = ?",
                               (sid,)).fetchone()
            if row is None:
                return False
            if row["status"] == "done":
                return True
            if row["done"] >= row["predictions"]:
                conn.execute("UPDATE submissions SET status = 'done', error = NULL WHERE id = ?", (sid,))
                return True
            return False

    # --- reads -------------------------------------------------------------------------------------

    def check_budget(self, owner: str | None, per_day: int, now: float | None = None) -> None:
        """BudgetSpent when ``owner`` has had ``per_day`` submissions in the 24 h before ``now``."""
        now = time.time() if now is None else now
        used, oldest = self._conn().execute(
            "SELECT count(*), min(created) FROM submissions WHERE owner IS ? AND created > ?",
            (owner, now - DAY)).fetchone()
        if used >= per_day:
            raise BudgetSpent(oldest + DAY - now, used)

    def unfinished(self) -> list[str]:
        """Submissions queued or running, oldest first (what a restart resumes)."""
        rows = self._conn().execute("SELECT id FROM submissions WHERE status IN ('queued', 'running') "
                                    "ORDER BY rowid")
        return [r["id"] for r in rows]

    def pending(self, sid: str, after: int = -1, limit: int = -1) -> list[PendingPrediction]:
        """The submission's predictions that have no outcome yet, in prediction order: those with an
        index above ``after``, at most ``limit`` of them (-1: all)."""
        rows = self._conn().execute(
            "SELECT p.idx, p.scene, p.x, p.y, p.theta, p.opening, p.jaw FROM predictions p "
            "LEFT JOIN outcomes o ON o.submission = p.submission AND o.idx = p.idx "
            "WHERE p.submission = ? AND p.idx > ? AND o.idx IS NULL ORDER BY p.idx LIMIT ?",
            (sid, after, limit))
        return [PendingPrediction(r[0], r[1], tuple(r[2:])) for r in rows]  # type: ignore[arg-type]

    def owner(self, sid: str) -> str | None:
        row = self._conn().execute("SELECT owner FROM submissions WHERE id = ?", (sid,)).fetchone()
        return None if row is None else row[0]

    def remaining(self, sid: str) -> int:
        """Predictions of the submission without an outcome yet."""
        row = self._conn().execute(
            "SELECT s.predictions - (SELECT count(*) FROM outcomes o WHERE o.submission = s.id) "
            "FROM submissions s WHERE s.id = ?", (sid,)).fetchone()
        return 0 if row is None else int(row[0])

    def resolution(self, sid: str) -> int | None:
        row = self._conn().execute("SELECT resolution FROM submissions WHERE id = ?", (sid,)).fetchone()
        return None if row is None else row[0]

    def exists(self, sid: str) -> bool:
        return self._conn().execute("SELECT 1 FROM submissions WHERE id = ?", (sid,)).fetchone() is not None

    def summary(self, sid: str, with_scenes: bool = True, owner: str | None = None) -> dict | None:
        """The submission's figures as the API serves them (None: no such submission, or, with
        ``owner``, not one of that owner's)."""
        conn = self._conn()
        row = conn.execute("SELECT rowid, * FROM submissions WHERE id = ?", (sid,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return self._summary(row, with_scenes)

    def summaries(self, limit: int = 100, owner: str | None = None) -> list[dict]:
        """The newest submissions first: every one, or with ``owner`` that owner's only."""
        where, args = ("", ()) if owner is None else ("WHERE owner = ? ", (owner,))
        rows = self._conn().execute(f"SELECT rowid, * FROM submissions {where}ORDER BY rowid DESC LIMIT ?",
                                    (*args, limit))
        return [self._summary(r, with_scenes=False) for r in rows.fetchall()]

    def _summary(self, row: sqlite3.Row, with_scenes: bool) -> dict:
        conn = self._conn()
        sid = row["id"]
        done, trials, successes = conn.execute(
            "SELECT count(*), coalesce(sum(judged), 0), coalesce(sum(judged AND success), 0) "
            "FROM outcomes WHERE submission = ?", (sid,)).fetchone()
        out = {"id": sid, "filename": row["filename"], "created": row["created"], "status": row["status"],
               "error": row["error"], "format": row["format"], "resolution": row["resolution"],
               "predictions": row["predictions"], "done": done, "trials": trials, "successes": successes,
               "success_rate": successes / trials if trials else None,
               "rect_accuracy": row["rect_accuracy"], "rect_images": row["rect_images"],
               "unjudged": done - trials}
        if with_scenes:
            rows = conn.execute(
                "SELECT s.scene, s.predictions, s.rect_correct, count(o.idx) AS done, "
                "coalesce(sum(o.judged AND o.success), 0) AS successes FROM scenes s "
                "LEFT JOIN predictions p ON p.submission = s.submission AND p.scene = s.scene "
                "LEFT JOIN outcomes o ON o.submission = p.submission AND o.idx = p.idx "
                "WHERE s.submission = ? GROUP BY s.scene ORDER BY min(p.idx)", (sid,))
            out["scenes"] = [{"scene": r["scene"], "predictions": r["predictions"], "done": r["done"],
                              "successes": r["successes"],
                              "rect_correct": None if r["rect_correct"] is None else bool(r["rect_correct"])}
                             for r in rows]
        return out

    def outcomes(self, sid: str, offset: int, limit: int, scene: str | None = None) -> tuple[int, list[dict]]:
        """(number of predictions, one page of them with their outcome so far) in prediction order;
        ``object`` (the id of the object lifted) only on outcomes that name one, as ``/trials``."""
        conn = self._conn()
        where, args = "p.submission = ?", [sid]
        if scene is not None:
            where += " AND p.scene = ?"
            args.append(scene)
        total = conn.execute(f"SELECT count(*) FROM predictions p WHERE {where}", args).fetchone()[0]
        rows = conn.execute(
            "SELECT p.idx, p.scene, p.x, p.y, p.theta, p.opening, p.jaw, o.judged, o.success, o.reason, "
            "o.lift, o.object FROM predictions p LEFT JOIN outcomes o ON o.submission = p.submission AND "
            f"o.idx = p.idx WHERE {where} ORDER BY p.idx LIMIT ? OFFSET ?", [*args, limit, offset])
        page = []
        for r in rows:
            stored = r["reason"] is not None
            page.append({"index": r["idx"], "scene": r["scene"],
                         "grasp": [r["x"], r["y"], r["theta"], r["opening"], r["jaw"]],
                         "judged": bool(r["judged"]) if stored else None,
                         "success": None if r["success"] is None else bool(r["success"]),
                         "reason": r["reason"] if stored else "pending",
                         "lift": r["lift"],
                         **({} if r["object"] is None else {"object": int(r["object"])})})
        return total, page

    def outcome_counts(self, sid: str) -> tuple[int, int]:
        """(outcome rows, distinct predictions with an outcome): equal by construction."""
        row = self._conn().execute("SELECT count(*), count(DISTINCT idx) FROM outcomes WHERE submission = ?",
                                   (sid,)).fetchone()
        return int(row[0]), int(row[1])

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None


class _Transaction:
    """``BEGIN IMMEDIATE`` … ``COMMIT``, or ``ROLLBACK`` when the block raises."""

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn

    def __enter__(self) -> sqlite3.Connection:
        self.conn.execute("BEGIN IMMEDIATE")
        return self.conn

    def __exit__(self, exc_type, exc, tb) -> None:
        self.conn.execute("ROLLBACK" if exc_type else "COMMIT")
