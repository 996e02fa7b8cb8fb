"""The service's HTTP boundary: who is calling, what they may spend, and how every answer is marked.

:class:`Guard` sits in front of ``/api/``: on an open (loopback) server it refuses requests for another
host name (DNS rebinding, forged ``Host``) and cross-origin state-changing requests (a web page posting
to the user's local server); with tokens it checks the bearer token, and throttles wrong tokens per
address so that tokens cannot be guessed at speed; then a token bucket per client, charged by cost
(429), the content type an upload must have (415) and the size of every body (413). It tells the app
who called through ``scope["jacquard.caller"]`` (:class:`Caller`).

:class:`SecurityHeaders` marks every answer (``nosniff``, frame options, a content security policy
for the page) and :class:`HeadAsGet` answers ``HEAD`` on every ``GET`` route.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from jacquard.errors import DataError, JacquardError
from jacquard.service.settings import Limits, ServiceSettings

API = "/api/v1"
BODY_TYPES = {(f"{API}/trials", "POST"): "application/json",
              (f"{API}/submissions", "POST"): "multipart/form-data"}
TRIAL_PATHS = frozenset({f"{API}/trials", f"{API}/submissions"})  # POSTs that queue simulation
STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
CALLER = "jacquard.caller"  # the scope key the app reads the caller from

Scope = dict[str, Any]
ASGIApp = Callable[[Scope, Callable, Callable], Awaitable[None]]


@dataclass(frozen=True)
class Caller:
    """Who sent a request: ``key`` owns their submissions and keys their rate and queue."""

    key: str  # "token:<hash of the token>" or, on an open server, "addr:<address>"
    admin: bool = False  # an admin token: sees every submission, has no daily budget
    open: bool = False  # an open (loopback, tokenless) server: one user, who sees everything

    @property
    def sees_all(self) -> bool:
        return self.admin or self.open


# --- start-up checks ------------------------------------------------------------------------------


def read_tokens(path: str | Path) -> frozenset[str]:
    """The accepted bearer tokens: one a line (blank lines and ``#`` comments ignored)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(path, f"cannot read the token file ({e})") from e
    tokens = frozenset(t.strip() for t in lines if t.strip() and not t.strip().startswith("#"))
    if not tokens:
        raise DataError(path, "the token file holds no token")
    if any(len(t) < 16 or any(c.isspace() for c in t) for t in tokens):
        raise DataError(path, "every token must be at least 16 characters without spaces")
    return tokens


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_exposure(settings: ServiceSettings) -> dict[str, bool] | None:
    """Token → admin, or None on loopback without a token file; refuses an open non-loopback server."""
    if settings.admin_token_file is not None and settings.token_file is None:
        raise JacquardError("--admin-token-file needs --token-file: admin tokens are for a server with "
                            "tokens")
    if settings.token_file is not None:
        tokens = dict.fromkeys(read_tokens(settings.token_file), False)
        if settings.admin_token_file is not None:
            tokens.update(dict.fromkeys(read_tokens(settings.admin_token_file), True))
        return tokens
    if not is_loopback(settings.host):
        raise JacquardError(f"refusing to serve on {settings.host} without --token-file: an open server "
                            "is allowed on loopback (127.0.0.1, ::1) only")
    return None


def token_key(token: str) -> str:
    """The caller key of a token: a hash, so that the job store never holds a token."""
    return "token:" + hashlib.sha256(token.encode()).hexdigest()[:24]


# --- answers ----------------------------------------------------------------------------------------


async def send_error(send: Callable, status: int, detail: str, headers: dict[str, str] | None = None) -> None:
    body = json.dumps({"detail": detail}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


def retry_after(seconds: float) -> dict[str, str]:
    return {"Retry-After": str(max(1, round(seconds)))}


class RateLimited(Exception):
    """A client spent its budget (429 with ``Retry-After``)."""

    def __init__(self, wait: float, detail: str) -> None:
        super().__init__(detail)
        self.wait, self.detail = wait, detail


# --- the rate limit ---------------------------------------------------------------------------------


class TokenBuckets:
    """A token bucket per client: ``rate`` cost units per second on average, ``burst`` at once."""

    def __init__(self, rate: float, burst: int, max_clients: int = 10_000) -> None:
        self.rate, self.burst, self.max_clients = rate, burst, max_clients
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def _level(self, client: str, now: float) -> float:
        level, then = self._buckets.get(client, (float(self.burst), now))
        return min(float(self.burst), level + (now - then) * self.rate)

    def wait(self, client: str, cost: float = 1.0) -> float:
        """The seconds until ``cost`` could be spent (0: now), spending nothing."""
        cost = min(cost, float(self.burst))
        with self._lock:
            return max(0.0, (cost - self._level(client, time.monotonic())) / self.rate)

    def take(self, client: str, cost: float = 1.0) -> float:
        """Spend ``cost`` and return 0, or spend nothing and return the seconds until it could.

        A cost above the burst is charged as the burst (it could never be paid otherwise)."""
        cost = min(cost, float(self.burst))
        now = time.monotonic()
        with self._lock:
            level = self._level(client, now)
            if level < cost:
                self._buckets[client] = (level, now)
                return (cost - level) / self.rate
            if len(self._buckets) >= self.max_clients and client not in self._buckets:
                cutoff = now - self.burst / self.rate  # buckets full again by now: forget them
                self._buckets = {k: v for k, v in self._buckets.items() if v[1] > cutoff}
            self._buckets[client] = (level - cost, now)
            return 0.0

    def charge(self, client: str, cost: float) -> None:
        """Spend ``cost`` or raise RateLimited (an endpoint's extra cost, e.g. a picture to draw)."""
        wait = self.take(client, cost)
        if wait > 0:
            raise RateLimited(wait, f"too many requests from this client; retry in {wait:.1f} s")


def request_cost(method: str, path: str, limits: Limits) -> float:
    """What a request costs before it runs: a status read 1, a request that queues trials more."""
    return limits.trial_cost if method == "POST" and path in TRIAL_PATHS else 1.0


# --- the guard ----------------------------------------------------------------------------------------


def _host_name(value: str) -> str:
    """The host of a ``Host`` header or an origin's netloc, without its port, lower case."""
    value = value.strip().lower()
    if value.startswith("["):  # [::1]:8000
        return value[1:].split("]", 1)[0]
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


class Guard:
    """ASGI middleware for ``/api/``: host and origin (403), token (401), rate (429), content type
    (415), body size (413); the caller in ``scope["jacquard.caller"]``."""

    def __init__(self, app: ASGIApp, tokens: dict[str, bool] | None, limits: Limits,
                 buckets: TokenBuckets, allowed_hosts: frozenset[str] = LOOPBACK_NAMES) -> None:
        self.app, self.tokens, self.limits, self.buckets = app, tokens, limits, buckets
        self.allowed_hosts = allowed_hosts
        self.failures = TokenBuckets(limits.auth_failures_per_minute / 60.0, limits.auth_failure_burst)

    def _token(self, header: str) -> tuple[str, bool] | None:
        """(token, admin) when the header carries an accepted token (compared in constant time)."""
        scheme, _, token = header.partition(" ")
        token = token.strip()
        if scheme.lower() != "bearer" or not token:
            return None
        found = None
        for t, admin in (self.tokens or {}).items():
            if hmac.compare_digest(t.encode(), token.encode()):
                found = (t, admin)
        return found

    def _open_refusal(self, method: str, headers: dict[str, str]) -> str | None:
        """Why an open server refuses a request (None: it does not): a host name not its own, or a
        state-changing request from another origin (a page elsewhere posting to this server)."""
        host = headers.get("host", "")
        if _host_name(host) not in self.allowed_hosts:
            return (f"this server answers to {', '.join(sorted(self.allowed_hosts))} only, not to the host "
                    f"name {host[:80]!r}")
        if method not in STATE_CHANGING:
            return None
        origin = headers.get("origin")
        if origin is not None and (origin == "null" or urlsplit(origin).netloc.lower() != host.lower()):
            return f"cross-origin request from {origin[:80]!r} refused"
        if origin is None and headers.get("sec-fetch-site", "same-origin") not in ("same-origin", "none"):
            return "cross-site request refused"
        return None

    async def _authenticate(self, send: Callable, headers: dict[str, str], address: str) -> Caller | None:
        """The caller, or None after answering 401 or 429 (wrong tokens are throttled per address)."""
        if self.tokens is None:
            return Caller("addr:" + address, open=True)
        header = headers.get("authorization", "").strip()
        fail_key = "addr:" + address
        if header and (wait := self.failures.wait(fail_key)) > 0:
            await send_error(send, 429, f"too many wrong tokens from this address; retry in {wait:.0f} s",
                             retry_after(wait))
            return None
        found = self._token(header)
        if found is None:
            if header:  # a guess: counted; a request without credentials (a page's first call) is not
                self.failures.take(fail_key)
            await send_error(send, 401, "a valid bearer token is required (Authorization: Bearer <token>)",
                             {"WWW-Authenticate": "Bearer"})
            return None
        return Caller(token_key(found[0]), admin=found[1])

    async def __call__(self, scope: Scope, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http" or not scope["path"].startswith("/api/"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        address = (scope.get("client") or ("unknown", 0))[0]
        method, path = scope["method"], scope["path"].rstrip("/")
        if self.tokens is None and (why := self._open_refusal(method, headers)):
            await send_error(send, 403, why)
            return
        caller = await self._authenticate(send, headers, address)
        if caller is None:
            return
        wait = self.buckets.take(caller.key, request_cost(method, path, self.limits))
        if wait > 0:
            await send_error(send, 429, f"too many requests from this client; retry in {wait:.1f} s",
                             retry_after(wait))
            return
        scope = {**scope, CALLER: caller}
        expected = BODY_TYPES.get((path, method))
        if expected is not None:
            given = headers.get("content-type", "").split(";")[0].strip().lower()
            if given != expected:
                await send_error(send, 415, f"this endpoint takes {expected}, not "
                                            f"{given or 'no content type'}")
                return
        limit = self.limits.max_request_bytes
        length = headers.get("content-length")
        if length is not None:
            if not length.isdigit():
                await send_error(send, 400, "the Content-Length header is not a number")
                return
            if int(length) > limit:
                await send_error(send, 413, f"the request body is {int(length)} bytes, more than the "
                                            f"{limit} this server takes")
                return
        if method in ("POST", "PUT", "PATCH"):
            await self._with_body(scope, receive, send, limit)
            return
        await self.app(scope, receive, send)

    async def _with_body(self, scope: Scope, receive: Callable, send: Callable, limit: int) -> None:
        """Read the whole body first (413 past ``limit``), then hand it to the app."""
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                await send_error(send, 413, f"the request body is more than the {limit} bytes this "
                                            "server takes")
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        sent = False

        async def replay() -> dict:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


# --- every answer -------------------------------------------------------------------------------------

# The page loads only its own script and style sheet, draws pictures from blob URLs, talks to its own API.
PAGE_POLICY = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
               "connect-src 'self'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
API_POLICY = "default-src 'none'; frame-ancestors 'none'"
DOCS_PATHS = ("/docs", "/redoc")  # FastAPI's API reference loads its own scripts: no policy of ours


class SecurityHeaders:
    """ASGI middleware: ``nosniff``, no framing, no referrer, and a content security policy."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope["path"]
        policy = None if path.startswith(DOCS_PATHS) else API_POLICY if path.startswith("/api/") \
            else PAGE_POLICY
        extra = [(b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY"),
                 (b"referrer-policy", b"no-referrer")]
        if policy is not None:
            extra.append((b"content-security-policy", policy.encode()))

        async def marked(message: dict) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                message = {**message, "headers": [*message.get("headers", []),
                                                  *(h for h in extra if h[0] not in names)]}
            await send(message)

        await self.app(scope, receive, marked)


class HeadAsGet:
    """ASGI middleware: ``HEAD`` runs the ``GET`` route and sends its headers without the body."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return

        async def headers_only(message: dict) -> None:
            if message["type"] == "http.response.body":
                if not message.get("more_body", False):
                    await send({"type": "http.response.body", "body": b"", "more_body": False})
                return
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, headers_only)
