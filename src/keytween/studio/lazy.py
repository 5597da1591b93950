"""The studio listening before it has loaded: an ASGI app that accepts connections at once and builds the
real one (FastAPI, torch, the model, the text encoder) in a background thread.

`keytween serve` hands this to uvicorn instead of the studio's app, so that the port opens after the
interpreter, uvicorn and this module have loaded (well under a second) instead of after torch and the
routes (several seconds). A request that arrives meanwhile waits until the app is ready and is then
answered by it as if it had come later; none is refused for being early. If the build fails, every
request is answered 503 with the one-line reason, which is also printed once.
"""

from __future__ import annotations

import asyncio
import sys
import threading
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class LazyApp:
    """An ASGI app that builds `factory()` (the real ASGI app) in a thread once the server has started, then
    `warm(app)` (e.g. loading the model) in the same thread; requests wait for the build (not for the
    warm-up: the routes wait for the model themselves). The real app's own lifespan (startup and shutdown)
    is run inside this one's."""

    def __init__(self, factory: Callable[[], ASGIApp], warm: Callable[[ASGIApp], None] | None = None) -> None:
        self._factory, self._warm = factory, warm
        self._app: ASGIApp | None = None
        self._error: str | None = None
        self._ready: asyncio.Event | None = None
        self._started = False
        self._inner_lifespan: tuple[asyncio.Queue, asyncio.Queue, asyncio.Task] | None = None
        self._thread: threading.Thread | None = None

    @property
    def app(self) -> ASGIApp | None:
        """The real app, once built."""
        return self._app

    def start(self) -> None:
        """Begin building the real app (called at the server's startup; again is a no-op)."""
        if self._started:
            return
        self._started = True
        loop = asyncio.get_running_loop()
        self._ready = asyncio.Event()
        self._thread = threading.Thread(target=self._build, args=(loop,), name="keytween-studio-load", daemon=True)
        self._thread.start()

    def _build(self, loop: asyncio.AbstractEventLoop) -> None:
        app = None
        try:
            app = self._factory()
        except Exception as error:  # shown to every request; the server keeps answering
            self._error = str(error) or type(error).__name__
            print(f"error: the studio could not start: {self._error}", file=sys.stderr, flush=True)
        self._app = app
        assert self._ready is not None
        loop.call_soon_threadsafe(self._ready.set)
        if app is not None and self._warm is not None:
            try:
                self._warm(app)
            except Exception as error:  # the routes load (and report) it again when asked
                print(f"warning: the studio's model did not load in the background: {error}", file=sys.stderr)

    async def _wait_ready(self) -> ASGIApp | None:
        if not self._started:  # served without a lifespan (a test client that skips it): build on first use
            self.start()
        assert self._ready is not None
        await self._ready.wait()
        if self._app is not None and self._inner_lifespan is None:
            await self._start_inner_lifespan(self._app)
        return self._app

    async def _start_inner_lifespan(self, app: ASGIApp) -> None:
        """Run the real app's lifespan startup (once); its shutdown runs at the server's."""
        to_app: asyncio.Queue = asyncio.Queue()
        from_app: asyncio.Queue = asyncio.Queue()
        scope = {"type": "lifespan", "asgi": {"version": "3.0", "spec_version": "2.0"}, "state": {}}
        task = asyncio.ensure_future(app(scope, to_app.get, from_app.put))
        self._inner_lifespan = (to_app, from_app, task)
        await to_app.put({"type": "lifespan.startup"})
        await from_app.get()

    async def _stop_inner_lifespan(self) -> None:
        if self._inner_lifespan is None:
            return
        to_app, from_app, task = self._inner_lifespan
        await to_app.put({"type": "lifespan.shutdown"})
        await from_app.get()
        await task

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "lifespan":
            await self._lifespan(receive, send)
            return
        app = await self._wait_ready()
        if app is None:
            await self._refuse(scope, send)
            return
        await app(scope, receive, send)

    async def _lifespan(self, receive: Receive, send: Send) -> None:
        while True:
            message = await receive()
            if message["type"] == "lifespan.startup":
                self.start()  # the build begins; the server listens without waiting for it
                await send({"type": "lifespan.startup.complete"})
            elif message["type"] == "lifespan.shutdown":
                if self._ready is not None and self._ready.is_set():
                    await self._stop_inner_lifespan()
                await send({"type": "lifespan.shutdown.complete"})
                return

    async def _refuse(self, scope: Scope, send: Send) -> None:
        detail = f"the studio could not start: {self._error}"
        if scope["type"] != "http":
            await send({"type": "websocket.close", "code": 1011})
            return
        import json

        body = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        await send({"type": "http.response.start", "status": 503, "headers": headers})
        await send({"type": "http.response.body", "body": body})
