"""Telemetry fan-out to websocket clients: one bounded drop-oldest queue per client.

A frame is encoded once and offered to every client's queue (``publish``, on the event loop's
thread, never waiting). Each client has its own sender task (``pump``) taking from its queue and
awaiting its socket; a client that stops reading stalls only its own task: its queue fills and
its oldest frames are dropped (counted), while every other client keeps receiving at the full
rate. With a plain ``gather`` over the clients one stalled socket would freeze them all.
"""

from __future__ import annotations

import asyncio
import itertools
import time
from dataclasses import dataclass, field
from typing import Awaitable, Callable

__all__ = ["Client", "Fanout"]

_ids = itertools.count(1)


@dataclass(eq=False)
class Client:
    """One websocket client's queue and counters."""

    queue: asyncio.Queue
    id: int = field(default_factory=lambda: next(_ids))
    name: str = ""
    session: str = ""  # whose page this is (server.app.view_key): frames may carry its own data
    offered: int = 0
    sent: int = 0
    dropped: int = 0
    connected_wall: float = field(default_factory=time.time)
    last_sent_wall: float = 0.0

    def info(self) -> dict:
        return {"id": self.id, "name": self.name, "offered": self.offered, "sent": self.sent,
                "dropped": self.dropped, "queued": self.queue.qsize(),
                "connected_s": round(time.time() - self.connected_wall, 3)}


class Fanout:
    """The set of connected clients (use from the event loop's thread only)."""

    def __init__(self, maxsize: int = 8):
        self.maxsize = maxsize
        self.clients: set[Client] = set()
        self.frames = 0

    def add(self, name: str = "", session: str = "") -> Client:
        c = Client(asyncio.Queue(maxsize=self.maxsize), name=name, session=session)
        self.clients.add(c)
        return c

    def remove(self, client: Client) -> None:
        self.clients.discard(client)

    def publish(self, frame, own: Callable[[Client], object] | None = None) -> None:
        """Offer ``frame`` to every client (or ``own(client)``, its own copy of it); a full queue
        drops its oldest frame. Never waits."""
        self.frames += 1
        for c in self.clients:
            frame_c = own(c) if own is not None else frame
            q = c.queue
            if q.full():
                try:
                    q.get_nowait()
                    c.dropped += 1
                except asyncio.QueueEmpty:  # pragma: no cover - single-threaded
                    pass
            q.put_nowait(frame_c)
            c.offered += 1

    @staticmethod
    async def pump(client: Client, send: Callable[[object], Awaitable[None]]) -> None:
        """Send the client's frames until its socket fails or the task is cancelled."""
        q = client.queue
        while True:
            frame = await q.get()
            await send(frame)
            client.sent += 1
            client.last_sent_wall = time.time()

    def info(self) -> list[dict]:
        return [c.info() for c in sorted(self.clients, key=lambda c: c.id)]
