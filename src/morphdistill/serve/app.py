"""The FastAPI app: one static page and a small JSON API over a `Catalog` and a `WorkerPool`.

    GET  /                    the playground page (static/index.html)
    GET  /api/catalog         served runs, controllers, tasks, materials, named bodies
    POST /api/body            {"body": ...} -> validity, reason, voxels, active, closest elites
    GET  /api/map/NAME        a map's filled cells (voxels, active, fitness, body)
    POST /api/episode         {"body", "controller", "seed", "decisions", "task"} -> the episode
    GET  /api/status          the worker pool's counts
    GET  /report/NAME         RUN/report.html of a served run, where `morphdistill report` wrote one

Every refusal is JSON {"error": "one line saying why"} with a 4xx/5xx status.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict
from starlette.exceptions import HTTPException
from starlette.middleware.trustedhost import TrustedHostMiddleware

from morphdistill.serve.catalog import Catalog, ServeError, check_name
from morphdistill.serve.workers import JobFailed, JobTimeout, PoolBusy, WorkerPool

log = logging.getLogger("morphdistill.serve")

STATIC = Path(__file__).parent / "static"
MAX_REQUEST_BYTES = 64 * 1024  # a body and a controller id; anything larger is not ours
LOCAL_HOSTS = ("127.0.0.1", "localhost")
DISCONNECT_POLL_S = 0.1  # how often a running episode checks that its client is still there


class BodyRequest(BaseModel):
    """`POST /api/body`: a body as text, a named body or 5 rows of 5 materials."""

    model_config = ConfigDict(extra="forbid")
    body: Any


class EpisodeRequest(BaseModel):
    """`POST /api/episode`; the values are checked by `Catalog.episode_job`, which says why."""

    model_config = ConfigDict(extra="forbid")
    body: Any
    controller: Any = "random"
    seed: Any = 0
    decisions: Any = None
    task: str | None = None


def refuse(status: int, message: str) -> JSONResponse:
    """A refusal: {"error": message}."""
    return JSONResponse({"error": message}, status_code=status)


class _SizeLimit:
    """Refuse a request body over MAX_REQUEST_BYTES, or one of unknown length, before it is read.

    Plain ASGI (not `BaseHTTPMiddleware`, which would hide a client's disconnect from the
    endpoints)."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "http" and scope["method"] in ("POST", "PUT", "PATCH"):
            size = dict(scope["headers"]).get(b"content-length", b"")
            if not size.isdigit():
                await refuse(411, "a request body needs a Content-Length")(scope, receive, send)
                return
            if int(size) > MAX_REQUEST_BYTES:
                why = f"request larger than {MAX_REQUEST_BYTES} bytes"
                await refuse(413, why)(scope, receive, send)
                return
        await self.app(scope, receive, send)


def create_app(catalog: Catalog, pool: WorkerPool, host: str = "127.0.0.1"):
    """The app serving `catalog`, simulating on `pool` (started and closed with the app).

    Bound to a loopback address, it answers only requests addressed to a loopback name (a page
    of another site cannot reach it through DNS rebinding).
    """

    @contextlib.asynccontextmanager
    async def lifespan(app):
        await pool.start()
        try:
            yield
        finally:
            await pool.close()

    app = FastAPI(title="morphdistill playground", lifespan=lifespan, docs_url=None, redoc_url=None)
    app.add_middleware(_SizeLimit)
    if host in LOCAL_HOSTS:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(LOCAL_HOSTS))

    @app.exception_handler(HTTPException)
    async def _http_error(request: Request, exc: HTTPException):
        return refuse(exc.status_code, str(exc.detail))

    @app.exception_handler(ServeError)
    async def _serve_error(request: Request, exc: ServeError):
        return refuse(exc.status, str(exc))

    @app.exception_handler(RequestValidationError)
    async def _bad_request(request: Request, exc: RequestValidationError):
        first = exc.errors()[0] if exc.errors() else {}
        loc = list(first.get("loc", ()))
        where = ".".join(str(p) for p in loc[1:] if loc[:1] == ["body"]) or "request"
        if first.get("type") == "missing" and loc[1:]:
            return refuse(422, f"the request must give {where}")
        return refuse(422, f"{where}: {first.get('msg', 'invalid request')}")

    @app.get("/", include_in_schema=False)
    async def index():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon():  # browsers ask for one on the served reports
        return Response(status_code=204)

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/catalog")
    async def api_catalog():
        return catalog.describe()

    @app.post("/api/body")
    async def api_body(req: BodyRequest):
        return catalog.check_body(req.body)

    @app.get("/api/map/{name}")
    async def api_map(name: str):
        return catalog.map_view(name)

    @app.get("/api/status")
    async def api_status():
        return {"ok": True, "runs": list(catalog.runs), **pool.status()}

    @app.get("/report/{name}", include_in_schema=False)
    async def report(name: str):
        check_name(name, "run")
        run = catalog.runs.get(name)
        page = run.path / "report.html" if run is not None else None
        if page is None or not page.is_file():
            raise ServeError(f"no report of a served run {name!r} (morphdistill report RUN)", 404)
        from morphdistill.report.html import PLAYGROUND_URL

        # the page links to the default address; served here, it links to this server
        text = page.read_text(encoding="utf-8", errors="replace")
        return HTMLResponse(text.replace(f"href='{PLAYGROUND_URL}", "href='/"))

    @app.post("/api/episode")
    async def api_episode(req: EpisodeRequest, request: Request):
        from morphdistill.bodies import format_body
        from morphdistill.serve.episodes import play

        job, about = catalog.episode_job(
            req.body, req.controller, req.task, req.seed, req.decisions
        )
        running = asyncio.ensure_future(pool.run(play, job))
        try:
            while not running.done():
                await asyncio.wait({running}, timeout=DISCONNECT_POLL_S)
                if not running.done() and await request.is_disconnected():
                    running.cancel()  # frees the worker (killed and replaced)
                    with contextlib.suppress(asyncio.CancelledError):
                        await running
                    return Response(status_code=499)
            out = running.result()
        except PoolBusy as exc:
            return refuse(503, str(exc))
        except JobTimeout as exc:
            return refuse(504, str(exc))
        except JobFailed as exc:
            return refuse(500, f"the simulation failed: {exc}")
        finally:
            if not running.done():  # this request itself was cancelled (server stopping)
                running.cancel()
        return {
            **about,
            "task": job.task,
            "body": format_body(job.body),
            "seed": job.seed,
            "requested_decisions": job.decisions,
            "backend": job.backend,
            **out,
        }

    return app


def build(
    folders: Sequence[str | Path],
    host: str = "127.0.0.1",
    port: int = 8000,
    workers: int = 2,
    queue: int = 8,
    timeout: float = 60.0,
):
    """The app serving `folders`, once its runs are read and HOST:PORT is known to be free.

    Raises:
        ServeError: a folder the server cannot show, or the port is taken.
    """
    import socket

    from morphdistill.serve.episodes import warm_up

    catalog = Catalog(folders)
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ServeError(f"serve: cannot listen on {host}:{port}: {exc.strerror}") from None
    pool = WorkerPool(workers, queue, timeout, warm_up=(warm_up, catalog.backend))
    return create_app(catalog, pool, host)


def serve(app, host: str = "127.0.0.1", port: int = 8000) -> None:
    """Run `app` (from `build`) at http://HOST:PORT until interrupted."""
    import uvicorn

    uvicorn.run(app, host=host, port=port, log_level="warning")
