"""keytween studio's web app: an HTTP API over the Generator plus the page in static/.

Results live in one folder, each under a server-made uuid: `<id>/result.json`, `sample_<i>.npz`,
`keyframes.json`, `report.json`, and `sample_<i>.bvh` / `.mp4` made the first time they are asked for
(videos in worker processes, studio/renders.py, so that no other request waits behind one).
Only names on an allow-list are ever read or written there (matched in full, symbolic links never
followed), so no request reaches outside it; error messages never show the folder's path. Finished
jobs are recorded in `jobs/`, uploads kept in `uploads/`. Results and uploads older than a set age are
deleted, and the oldest first while the folder holds more than its quota.

The parts: `schemas` (the request and response models), `store` (results and the library), `state` (what
the routes share), `routes` (the API's routers), `body_limit` and `guard` (middleware), `jobs`, `renders`
and `posing` (the work behind the routes).
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Callable, Iterable
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

from keytween.errors import InputError
from keytween.studio.body_limit import BodyLimit
from keytween.studio.guard import RequestGuard, allowed_hosts
from keytween.studio.routes import ROUTERS
from keytween.studio.schemas import ERROR_RESPONSES
from keytween.studio.state import Studio, StudioLimits, without_paths
from keytween.studio.store import DiskFull, LibraryClip, corpus_library

STATIC_DIR = Path(__file__).parent / "static"
MAX_PROBLEMS_SHOWN = 5  # of a request that does not validate (22 short joints are one mistake, not 22)


def _validation_message(error: RequestValidationError) -> str:
    """One line naming each problem of a request that did not validate."""
    parts = []
    for problem in error.errors():
        if problem.get("type") == "json_invalid":
            reason = (problem.get("ctx") or {}).get("error", "")
            parts.append(f"the request body is not valid JSON{': ' + str(reason) if reason else ''}")
            continue
        where = ".".join(str(p) for p in problem.get("loc", ()) if p != "body")
        parts.append(f"{where or 'body'}: {problem.get('msg', 'invalid')}")
    shown = MAX_PROBLEMS_SHOWN
    more = f"; and {len(parts) - shown} more" if len(parts) > shown else ""
    return "; ".join(parts[:shown]) + more or "invalid request"


def create_app(
    generator_factory: Callable[[], Any],
    results_dir: str | Path,
    limits: StudioLimits | None = None,
    library: Callable[[], Iterable[LibraryClip]] | None = None,
    host: str | None = None,
    allow_hosts: tuple[str, ...] = (),
) -> FastAPI:
    """The studio app: `generator_factory()` makes the Generator (once, on first need), results go to
    results_dir. It answers requests for this machine, `host` (the address it listens on) and allow_hosts."""
    limits = limits or StudioLimits()
    studio = Studio(generator_factory, results_dir, limits, library or corpus_library)
    studio.prune()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield
        studio.close()

    # FastAPIOffline: FastAPI with /docs' Swagger UI served from the package, not from a CDN. No /redoc: the
    # bundled ReDoc still fetches its logo from a CDN.
    app = FastAPIOffline(
        title="keytween studio",
        version="1",
        description="Text- and keyframe-guided motion generation.",
        lifespan=lifespan,
        responses=ERROR_RESPONSES,
        redoc_url=None,
    )
    app.state.studio = studio
    app.state.jobs, app.state.store, app.state.library, app.state.limits = (
        studio.jobs,
        studio.store,
        studio.library,
        limits,
    )
    app.add_middleware(BodyLimit, limit=limits.max_body_bytes)
    app.add_middleware(RequestGuard, hosts=allowed_hosts(host, allow_hosts))  # added last: runs first

    @app.exception_handler(InputError)
    async def input_error(request: Request, error: InputError) -> JSONResponse:
        return JSONResponse({"detail": without_paths(str(error), studio.store.root)}, status_code=400)

    @app.exception_handler(DiskFull)
    async def disk_full(request: Request, error: DiskFull) -> JSONResponse:
        return JSONResponse({"detail": without_paths(str(error), studio.store.root)}, status_code=507)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, error: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_message(error)}, status_code=422)

    for router in ROUTERS:
        app.include_router(router)

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
