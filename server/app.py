"""The console's web application (FastAPI, served by uvicorn): ``create_app(console, security, ...)``.

- ``/`` serves ``web/`` (plain HTML/CSS and ES modules, no build step);
- ``/api/...``: the REST API (OpenAPI at ``/api/openapi.json``, documentation at ``/api/docs``),
  one router per concern in ``server/routes/``;
- ``/ws/telemetry``: the telemetry websocket, typed frames (``bus.frames``) at ``frame_hz``
  carrying every controller sample since the previous frame, one bounded drop-oldest queue per
  client (``server.fanout``);
- ``/viser/``: the 3D view, viser's own server bound to 127.0.0.1 and reverse-proxied here (HTTP
  and websocket, ``server.proxy``), so that one address serves everything;
- ``/review/``: the Rerun web viewer, from the console's cache (``server.review``), to open a
  recording in the browser.

Who may do what is the security layer's (``server.security``, docs/security.md): the ASGI gate
here in front of every route (the Host header one of the console's names against DNS
rebinding; a session for ``/api/*``, ``/ws/*``, ``/viser*`` and ``/review*``; the Origin and the CSRF token of every POST/DELETE; websockets refused before they are accepted; viewers
command nothing), then each state-changing route's guard dependency (``server.routes.deps``:
role, sequence number, time, rate and the pilot lease). Identity comes from the session: a
body's ``by`` is ignored. Every command, accepted or refused, is audited. Over HTTPS (the
console's own TLS, ``--certfile``) every answer carries ``Strict-Transport-Security``.

Every command goes through the controller's own checks: parameters through its ``params``
queryable (a refusal is a 422 with its reasons and changes nothing), ops and references through
its audit/reference verdicts, reported in the answer.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from pathlib import Path

import numpy as np
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.requests import HTTPConnection

from .fanout import Fanout
from .node import ConsoleBus
from .routes import ROUTERS, check_guarded, view3d
from .routes.deps import Ctx
from .routes.telemetry import produce
from .security import COOKIE, Refused, Security

__all__ = ["create_app", "check_guarded", "WEB_DIR", "HSTS"]

log = logging.getLogger("uvms.server")

WEB_DIR = Path(__file__).resolve().parents[1] / "web"


def _refusal_response(e: Refused) -> JSONResponse:
    r = e.refusal
    headers = {"Retry-After": str(max(1, int(np.ceil(r.retry_after_s))))} if r.retry_after_s else None
    return JSONResponse(status_code=r.status, content={"detail": {"code": r.code, "reasons": [r.reason]}},
                        headers=headers)


def _host(conn: HTTPConnection) -> str:
    return conn.headers.get("host", "")


#: Strict-Transport-Security of every answer over HTTPS: a browser that saw it once reaches the
#: console by https only for a year (never over plain HTTP, where a browser ignores it anyway)
HSTS = b"max-age=31536000"


def _with_hsts(send):
    async def send_hsts(message) -> None:
        if message["type"] == "http.response.start":
            message = {**message, "headers": [*message.get("headers", []), (b"strict-transport-security", HSTS)]}
        await send(message)
    return send_hsts


async def _ws_denial(e: Refused, send) -> None:
    """Refuse a websocket handshake with the refusal's own status and JSON body (the ASGI
    websocket denial response extension)."""
    r = e.refusal
    body = json.dumps({"detail": {"code": r.code, "reasons": [r.reason]}}).encode()
    await send({"type": "websocket.http.response.start", "status": r.status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "websocket.http.response.body", "body": body})


class _Gate:
    """The ASGI gate in front of every route: identifies the caller from the session cookie (put
    in ``scope["uvms.caller"]``) and lets ``Security.gate_http`` / ``gate_ws`` refuse. A refused
    websocket is closed before it is accepted: the handshake answers HTTP 403."""

    def __init__(self, app, security: Security):
        self.app = app
        self.sec = security

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        if scope["type"] == "http" and scope.get("scheme") == "https":
            send = _with_hsts(send)
        conn = HTTPConnection(scope)
        ip = scope.get("client")[0] if scope.get("client") else ""
        c = self.sec.caller(conn.cookies.get(COOKIE), ip, conn.headers.get("x-client-id", "")[:64])
        scope["uvms.caller"] = c
        headers = {k.lower(): v for k, v in conn.headers.items()}
        try:
            # first, before the page's own files too: a foreign Host is a DNS-rebinding page
            self.sec.check_host(scope.get("method", "GET") if scope["type"] == "http" else "websocket",
                                scope["path"], c, headers.get("host"))
            if scope["type"] == "http":
                self.sec.gate_http(scope["method"], scope["path"], c, headers, scope.get("scheme", "http"),
                                   _host(conn))
            else:  # every websocket, whatever its path
                self.sec.gate_ws(scope["path"], c, headers, scope.get("scheme", "ws"), _host(conn))
        except Refused as e:
            if scope["type"] == "http":
                return await _refusal_response(e)(scope, receive, send)
            await receive()  # websocket.connect
            if e.refusal.code == "host" and "websocket.http.response" in scope.get("extensions", {}):
                return await _ws_denial(e, send)  # the handshake answers 421 with its reasons
            return await send({"type": "websocket.close", "code": 1008, "reason": e.refusal.code})
        return await self.app(scope, receive, send)


def create_app(console: ConsoleBus, security: Security, *, recordings_dir: Path | None = None,
               viser_port: int | None = None, frame_hz: float = 50.0, web_dir: Path = WEB_DIR,
               queue_frames: int = 8, scene=None, recorder=None) -> FastAPI:
    """The FastAPI application of one console (``console``: its bus edge; ``security``: who may
    do what, see server.security)."""
    ctx = Ctx(console=console, security=security, fanout=Fanout(maxsize=queue_frames), scene=scene,
              recorder=recorder, recordings_dir=recordings_dir, viser_port=viser_port, frame_hz=frame_hz,
              last_event=console.last_event_id())
    if recordings_dir is not None:  # review in the browser: the Rerun web viewer (server/review.py)
        from .review import RecordingLinks, ViewerAssets

        ctx.review, ctx.review_links = ViewerAssets(), RecordingLinks()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        task = asyncio.create_task(produce(ctx))
        if ctx.review is not None and not ctx.review.have():
            ctx.review.warm()
        proxy = None
        if viser_port is not None:
            from .proxy import ViserProxy

            proxy = ViserProxy(viser_port)
            app.state.proxy = proxy
            if scene is not None:
                scene.session_of_port = proxy.session_of_port
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            if proxy is not None:
                await proxy.aclose()

    app = FastAPI(title="uvms console", version="1", lifespan=lifespan,
                  description="Watch, steer and record the UVMS: status, parameters (validated by the "
                              "controller), references, operations, recordings; telemetry on the "
                              "websocket /ws/telemetry; the 3D view under /viser/.",
                  openapi_url="/api/openapi.json", docs_url="/api/docs", redoc_url=None)
    app.state.ctx = ctx

    @app.exception_handler(Refused)
    async def on_refused(request: Request, e: Refused) -> JSONResponse:
        return _refusal_response(e)

    for router in ROUTERS:
        app.include_router(router)
    if viser_port is not None:
        app.include_router(view3d.viser_router)
    if web_dir.is_dir():
        app.mount("/", StaticFiles(directory=str(web_dir), html=True), name="web")
    check_guarded(app)
    app.add_middleware(_Gate, security=security)
    return app
