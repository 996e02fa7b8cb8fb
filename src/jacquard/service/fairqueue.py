"""Which submission's unit runs next: a fair share across clients, so no client waits behind another's.

A client is a caller key (a token, or an address on an open server). Each client's submissions run
oldest first. Across clients, the next free worker takes a unit of the client with the fewest trials
waiting (the lightest user goes first: a 100-prediction submission is not slowed to half speed by a
200,000-prediction one), except that no client with work is passed over more than ``max_skips`` times
in a row: every client gets at least one unit in ``max_skips + 1``, so the heaviest is never starved,
and splitting one's work into many submissions gains nothing (the count is per client). Each client may
have at most ``quota`` trials waiting
(:class:`QuotaExceeded`, a 429 whose ``Retry-After`` comes from the measured throughput); a
submission's place is given as its position among its client's submissions, the trials to run before
it is done under this schedule, and an ETA from the throughput.

This module holds the bookkeeping only (no threads, no store): :class:`~jacquard.service.jobs.JobRunner`
calls it under its lock.
"""

from __future__ import annotations

import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

DEFAULT_RETRY_S = 60.0  # the Retry-After of a quota refusal before any throughput was measured
# A heavy client gets at least one unit in 8 while lighter ones run (at 3: one in 4, which costs a
# small submission a further quarter of the workers); the rest of its slowdown is the unit each
# worker is running when it arrives (figures: docs/service.md, ``bench_service.py --phase shared``).
DEFAULT_SKIPS = 7


class QuotaExceeded(Exception):
    """A submission that would take its client past its quota of waiting trials (429)."""

    def __init__(self, queued: int, asked: int, quota: int, wait: float) -> None:
        super().__init__(f"this client has {queued} trials waiting; {asked} more would pass its quota "
                         f"of {quota}")
        self.wait = wait


@dataclass(eq=False)
class Job:
    """A submission in the queue: its client, what is left, and its units, loaded a page at a time."""

    sid: str
    client: str
    remaining: int  # predictions without an outcome
    units: list[Any] = field(default_factory=list)  # loaded, not yet run; popped from the end
    loaded_to: int = -1  # the last prediction index loaded into units (-1: none yet)
    exhausted: bool = False  # every prediction is loaded
    in_flight: int = 0
    failed: bool = False
    tries: dict[int, int] = field(default_factory=dict)

    @property
    def has_work(self) -> bool:
        return not self.failed and (bool(self.units) or not self.exhausted)


class Throughput:
    """Trials finished per second over the last ``window`` seconds (None until measured)."""

    def __init__(self, window: float = 120.0) -> None:
        self.window = window
        self._done: deque[tuple[float, int]] = deque()

    def add(self, trials: int, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self._done.append((now, trials))
        while self._done and self._done[0][0] < now - self.window:
            self._done.popleft()

    def per_second(self, now: float | None = None) -> float | None:
        now = time.monotonic() if now is None else now
        if len(self._done) < 2 or now - self._done[0][0] < 1.0:
            return None
        return sum(n for _, n in self._done) / (now - self._done[0][0])


class FairQueue:
    """Jobs by client, served unit by unit, lightest client first with a floor share for every client;
    a quota of waiting trials each."""

    def __init__(self, quota: int, max_skips: int = DEFAULT_SKIPS) -> None:
        self.quota, self.max_skips = quota, max_skips
        self._clients: OrderedDict[str, list[Job]] = OrderedDict()  # least recently served first
        self._skipped: dict[str, int] = {}  # client -> times passed over since its last unit
        self._jobs: dict[str, Job] = {}
        self.queued: dict[str, int] = {}  # client -> trials waiting (reserved, then counted down)
        self.throughput = Throughput()

    def reserve(self, client: str, trials: int, check: bool = True) -> None:
        """Count ``trials`` against the client's quota before its submission is stored (QuotaExceeded
        when ``check`` and it would pass it); :meth:`release` gives them back if it is not."""
        queued = self.queued.get(client, 0)
        if check and queued + trials > self.quota:
            wait = self._wait_for(client, queued + trials - self.quota)
            raise QuotaExceeded(queued, trials, self.quota, wait)
        self.queued[client] = queued + trials

    def release(self, client: str, trials: int) -> None:
        left = self.queued.get(client, 0) - trials
        if left > 0 or client in self._clients:
            self.queued[client] = max(0, left)
        else:
            self.queued.pop(client, None)

    def add(self, job: Job) -> None:
        """Queue a job whose trials were reserved."""
        self._jobs[job.sid] = job
        self._clients.setdefault(job.client, []).append(job)

    def next_job(self) -> Job | None:
        """The job a free worker serves next: of the clients with work, the first passed over
        ``max_skips`` times, else the one with the fewest trials waiting (ties: the least recently
        served); its oldest job with units left."""
        ready = {}
        for client, jobs in self._clients.items():
            job = next((j for j in jobs if j.has_work), None)
            if job is not None:
                ready[client] = job
        if not ready:
            return None
        starved = [c for c in ready if self._skipped.get(c, 0) >= self.max_skips]
        chosen = starved[0] if starved else min(ready, key=lambda c: self.queued.get(c, 0))
        for client in ready:
            self._skipped[client] = 0 if client == chosen else self._skipped.get(client, 0) + 1
        self._clients.move_to_end(chosen)
        return ready[chosen]

    def has_work(self) -> bool:
        return any(j.has_work for j in self._jobs.values())

    def ran(self, job: Job, trials: int, timed: bool = True) -> None:
        """``trials`` of the job have their outcomes now; ``timed``: run by a worker (outcomes stored
        without a trial, for scenes the dataset lacks, say nothing of the throughput)."""
        job.remaining -= trials
        self.queued[job.client] = max(0, self.queued.get(job.client, 0) - trials)
        if timed:
            self.throughput.add(trials)

    def remove(self, job: Job) -> None:
        """The job is done or failed: out of the queue, its unrun trials off its client's count."""
        if self._jobs.pop(job.sid, None) is None:
            return
        jobs = self._clients[job.client]
        jobs.remove(job)
        self.release(job.client, max(0, job.remaining))
        if not jobs:
            del self._clients[job.client]
            self._skipped.pop(job.client, None)
            if not self.queued.get(job.client):
                self.queued.pop(job.client, None)

    def get(self, sid: str) -> Job | None:
        return self._jobs.get(sid)

    def place(self, sid: str) -> dict | None:
        """Where a queued job stands: ``position`` among its client's jobs (0: served now), the
        ``trials_ahead`` of its last outcome under this schedule, and ``eta_s`` (None: not measured yet)."""
        job = self._jobs.get(sid)
        if job is None:
            return None
        mine = self._clients[job.client]
        position = mine.index(job)
        own = sum(max(0, j.remaining) for j in mine[:position + 1])
        # While this client runs `own` trials, a lighter client runs all it has, a heavier one its floor
        # share: one unit in max_skips + 1 (max_skips 0: round robin, as many as this client).
        floor = own if self.max_skips == 0 else own // self.max_skips
        others = 0
        for client, jobs in self._clients.items():
            if client != job.client:
                theirs = sum(max(0, j.remaining) for j in jobs)
                others += theirs if theirs <= own else min(theirs, floor)
        rate = self.throughput.per_second()
        ahead = own + others
        return {"position": position, "trials_ahead": ahead,
                "eta_s": None if rate is None else round(ahead / rate, 1)}

    def _wait_for(self, client: str, trials: int) -> float:
        """Seconds until the client has run ``trials`` more, at its share of the throughput."""
        rate = self.throughput.per_second()
        if rate is None:
            return DEFAULT_RETRY_S
        share = rate / max(1, len(self._clients))  # at least its fair part, whatever the others wait
        return trials / share
