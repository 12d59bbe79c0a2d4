"""The audit log: append-only JSON lines (``--audit FILE``, default ``runs/audit.jsonl``).

One line per security-relevant act, accepted or refused::

    {"id": 12, "wall": "2026-12-13T03:01:02.123Z", "t_s": 41.2, "who": "alice", "role": "operator",
     "client": "3f2a...", "ip": "127.0.0.1", "what": "op arm", "before": ..., "after": ...,
     "outcome": "accepted" | "refused", "why": "..."}

The file is opened in append mode and never rewritten; ``id`` continues from the lines already
in it, so that ``GET /api/audit?after=N`` pages across restarts. Listeners (the live recorder)
get every entry as it is written.
"""

from __future__ import annotations

import collections
import json
import logging
import os
import threading
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

__all__ = ["AuditLog"]

log = logging.getLogger("uvms.server")


class AuditLog:
    def __init__(self, path: str | os.PathLike, *, keep: int = 2000):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._recent: collections.deque = collections.deque(maxlen=keep)
        self._listeners: list[Callable[[dict], None]] = []
        self._id = 0
        if self.path.is_file():
            with open(self.path, "rb") as f:
                for line in f:
                    if line.strip():
                        self._id += 1
                        try:
                            self._recent.append(json.loads(line))
                        except ValueError:  # a torn last line of a crash: counted, not shown
                            pass
        # O_APPEND: every write goes to the end, whatever else has the file open
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)

    def add_listener(self, fn: Callable[[dict], None]) -> None:
        self._listeners.append(fn)

    def record(self, *, who: str, what: str, outcome: str, why: str = "", role: str = "", client: str = "",
               ip: str = "", before: Any = None, after: Any = None, t_s: float | None = None) -> dict:
        """Append one entry; returns it (with its id)."""
        if outcome not in ("accepted", "refused"):
            raise ValueError(f"outcome {outcome!r}: accepted or refused")
        now = datetime.now(timezone.utc)
        with self._lock:
            self._id += 1
            entry = {"id": self._id, "wall": now.strftime("%Y-%m-%dT%H:%M:%S.") + f"{now.microsecond // 1000:03d}Z",
                     "t_s": t_s, "who": who, "role": role, "client": client, "ip": ip, "what": what,
                     "before": before, "after": after, "outcome": outcome, "why": why}
            line = json.dumps(entry, default=str, separators=(",", ":")) + "\n"
            os.write(self._fd, line.encode())
            self._recent.append(entry)
        for fn in list(self._listeners):
            try:
                fn(entry)
            except Exception:  # a listener must not lose the entry (already on disk)
                log.exception("audit listener failed")
        return entry

    def entries(self, after: int = 0, limit: int = 200) -> list[dict]:
        """Entries with id > ``after``, oldest first, at most ``limit`` (from memory when recent,
        else from the file)."""
        with self._lock:
            recent = list(self._recent)
        if recent and recent[0]["id"] <= after + 1:
            return [e for e in recent if e["id"] > after][:limit]
        out = []
        with open(self.path, "rb") as f:
            for line in f:
                try:
                    e = json.loads(line)
                except ValueError:
                    continue
                if e.get("id", 0) > after:
                    out.append(e)
                    if len(out) >= limit:
                        break
        return out

    def close(self) -> None:
        with self._lock:
            if self._fd >= 0:
                os.close(self._fd)
                self._fd = -1
