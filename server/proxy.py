"""Reverse proxy of viser's server (bound to 127.0.0.1) under ``/viser/`` of the console.

viser serves its client page over HTTP and its scene over a websocket on one port; the client
derives the websocket address from the page's (``http://host/viser/`` -> ``ws://host/viser``)
and asks for the subprotocol ``viser-v<version>``. The proxy forwards GETs with httpx and pumps
websocket messages both ways (binary and text), offering the browser's subprotocol upstream and
accepting the browser with the one viser selected.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

import httpx
import websockets
from fastapi import WebSocket
from fastapi.responses import Response
from starlette.websockets import WebSocketDisconnect

__all__ = ["ViserProxy"]

log = logging.getLogger("uvms.server")

_HOP = {"connection", "keep-alive", "transfer-encoding", "content-length", "content-encoding"}


class ViserProxy:
    def __init__(self, port: int, host: str = "127.0.0.1"):
        self.base = f"http://{host}:{port}"
        self.ws_url = f"ws://{host}:{port}"
        self._http = httpx.AsyncClient(base_url=self.base, timeout=10.0)
        self._cache: dict[str, tuple[int, bytes, dict]] = {}
        #: the login session behind each upstream connection, by its local port (what viser sees
        #: as the client's peer port: server.scene tells whose a click or a camera is by it)
        self.session_by_port: dict[int, str] = {}

    def session_of_port(self, port: int) -> str | None:
        return self.session_by_port.get(port)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def http(self, path: str) -> Response:
        """GET ``path`` from viser (the client page and its assets are static: cached)."""
        if path in self._cache:
            code, body, headers = self._cache[path]
            return Response(body, status_code=code, headers=headers)
        try:
            r = await self._http.get("/" + path)
        except httpx.HTTPError as e:
            return Response(f"3D view unavailable: {e}", status_code=502)
        headers = {k: v for k, v in r.headers.items() if k.lower() not in _HOP}
        if r.status_code == 200:
            self._cache[path] = (r.status_code, r.content, headers)
        return Response(r.content, status_code=r.status_code, headers=headers)

    async def websocket(self, ws: WebSocket, session: str | None = None) -> None:
        """Pump one browser's viser websocket, as login session ``session``."""
        offered = [p.strip() for p in ws.headers.get("sec-websocket-protocol", "").split(",") if p.strip()]
        try:
            upstream = await websockets.connect(self.ws_url, subprotocols=offered or None,
                                                max_size=None, compression=None, open_timeout=10)
        except Exception as e:
            log.warning("viser upstream unavailable: %s", e)
            await ws.close(code=1011)
            return
        port = None
        with contextlib.suppress(Exception):
            port = int(upstream.local_address[1])
        if port is not None and session:
            self.session_by_port[port] = session
        await ws.accept(subprotocol=upstream.subprotocol)

        async def down() -> None:  # viser -> browser
            async for msg in upstream:
                if isinstance(msg, bytes):
                    await ws.send_bytes(msg)
                else:
                    await ws.send_text(msg)

        async def up() -> None:  # browser -> viser
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                if msg.get("bytes") is not None:
                    await upstream.send(msg["bytes"])
                elif msg.get("text") is not None:
                    await upstream.send(msg["text"])

        tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            if port is not None:
                self.session_by_port.pop(port, None)
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(BaseException):
                    await t
            with contextlib.suppress(Exception):
                await upstream.close()
            with contextlib.suppress(Exception):
                await ws.close()
