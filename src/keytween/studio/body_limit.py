"""ASGI middleware that answers 413 to a request body over a size limit, stated or streamed."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from keytween.studio.guard import refuse


class _BodyTooLarge(Exception):
    pass


class BodyLimit:
    """ASGI middleware: answer 413 to request bodies over `limit` bytes (stated or streamed)."""

    def __init__(self, app: Any, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        """Pass the request on, counting its body."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        stated = headers.get(b"content-length")
        if stated is not None and stated.isdigit() and int(stated) > self.limit:
            await self._refuse(send)
            return
        received = 0
        started = too_large = False

        async def counted_receive() -> dict:
            nonlocal received, too_large
            message = await receive()
            received += len(message.get("body", b""))
            if received > self.limit:
                too_large = True
                raise _BodyTooLarge
            return message

        async def tracked_send(message: dict) -> None:
            nonlocal started
            if too_large:  # the app's answer to a body it could not finish reading (a form parser's 400) is dropped
                return
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except _BodyTooLarge:
            pass
        if too_large and not started:
            await self._refuse(send)

    async def _refuse(self, send: Callable) -> None:
        await refuse(send, 413, f"the request body is larger than {self.limit} bytes")
