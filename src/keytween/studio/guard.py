"""Keeping other web sites out of the studio: a Host allow-list and same-origin state changes.

A page on another site can make a browser send requests to a local server: through DNS rebinding
(its own name resolved to 127.0.0.1, so the Host header is that name), or directly with a form or a
multipart upload, which browsers send without asking the server first (no CORS preflight). So every
request must name an allowed host, and every request that changes state (POST, PUT, PATCH, DELETE)
must come from the studio's own page: browsers say where a request comes from in Origin and
Sec-Fetch-Site, which a page cannot forge. A request that states neither is not from a browser page
(curl, scripts) and is let through. Reads of the API from another site are refused too, unless they are a
navigation (a link followed): their answer is unreadable there, but they would start work (the library's
corpus build, a video's render).

Starlette's TrustedHostMiddleware is not used: it answers in plain text, not the JSON error body the
API publishes, and reads "[::1]:8000" as host "[".
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from typing import Any
from urllib.parse import urlsplit

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
SAME_ORIGIN_FETCHES = frozenset({"same-origin", "none"})  # none: typed in the address bar, a bookmark


def host_name(host: str) -> str:
    """The host of a Host header or an allow-list entry, lower case, without its port; IPv6 in brackets."""
    host = host.strip().lower()
    if host.startswith("["):
        if "]" not in host:
            return host
        end = host.find("]") + 1
        after = host[end:]
        # Only ":port" may follow the brackets: "[::1]evil.com" names no local host.
        return host[:end] if not after or (after.startswith(":") and after[1:].isdigit()) else host
    if host.count(":") > 1:  # a bare IPv6 address
        return f"[{host}]"
    return host.split(":", 1)[0]


def allowed_hosts(bound: str | None, extra: Iterable[str] = ()) -> frozenset[str]:
    """The host names the studio answers to: this machine's, the address it listens on, and `extra`."""
    return frozenset(host_name(h) for h in (*LOCAL_HOSTS, *([bound] if bound else []), *extra) if h.strip())


class RequestGuard:
    """ASGI middleware: 400 for a Host not on the allow-list, 403 for a state change from another origin."""

    def __init__(self, app: Any, hosts: frozenset[str]) -> None:
        self.app, self.hosts = app, hosts

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        """Refuse the request or pass it on."""
        if scope["type"] == "http":
            problem = self.problem(scope)
            if problem is not None:
                await refuse(send, *problem)
                return
        await self.app(scope, receive, send)

    def problem(self, scope: dict) -> tuple[int, str] | None:
        """(status, message) of why a request is refused, or None."""
        headers = {key.decode("latin-1").lower(): value.decode("latin-1") for key, value in scope.get("headers", [])}
        host = headers.get("host", "")
        if host_name(host) not in self.hosts:
            return 400, f"the Host header '{host[:100]}' is not one this server answers to (see --allow-host)"
        fetch_site = headers.get("sec-fetch-site")
        if scope.get("method", "GET") in SAFE_METHODS:
            # A page elsewhere cannot read the answer, but its request would start the work behind it (the
            # library's corpus build, a video's render): the API answers its own page, and links followed to
            # it (a navigation: the user's click); pages (/) open from anywhere.
            cross = fetch_site is not None and fetch_site.lower() not in SAME_ORIGIN_FETCHES
            navigation = headers.get("sec-fetch-mode", "").lower() == "navigate"
            if cross and not navigation and str(scope.get("path", "")).startswith("/api/"):
                return 403, f"a {fetch_site[:40]} request may not use the studio's API; use the studio's own page"
            return None
        if fetch_site is not None and fetch_site.lower() not in SAME_ORIGIN_FETCHES:
            return 403, f"a {fetch_site[:40]} request may not change anything here; use the studio's own page"
        origin = headers.get("origin")
        if origin is not None and (origin == "null" or urlsplit(origin).netloc.lower() != host.lower()):
            return 403, f"a request from origin '{origin[:100]}' may not change anything here"
        return None


async def refuse(send: Callable, status: int, message: str) -> None:
    """Answer a request with an error status and a JSON body {"detail": message}."""
    body = json.dumps({"detail": message}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
