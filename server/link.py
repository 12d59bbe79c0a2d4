"""The console's own link faults (issue 15 item 1, docs/faults.md "Live faults"): the link between
the console and the robot (the controller and the plant, or the rig) lossy or delayed for a while,
injected live like the plant's faults (``POST /api/faults/inject`` with ``link = "console"``).

A topside console reaches the vehicle's computer over a tether or a network; this is that link
failing. It acts at the console's bus edge, both ways: every message the console receives
(telemetry, truth, state, command, events) and every one it sends (the pilot stream, ops,
references, its events) is lost with ``loss_prob`` or delivered ``delay_s`` late. Liveliness is
not touched (Zenoh's own tokens would lapse only after their lease). Its time is the console's
clock (monotonic, s), not the plant's: while the link is lost the console has no plant time.

Kinds and keys, checked here (the plant's own link faults are sim/faults.py's):

- ``link-loss``: ``loss_prob`` in (0, 1], default 1 (an outage);
- ``link-delay``: ``delay_s`` in (0, 2], default 0.2;
- both: ``link = "console"`` (required: it names this link), ``duration_s`` >= 0 (0 or absent:
  until cleared), no ``start_s`` (it starts now).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import random
import threading
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

from uvms.core.links import link_effect

__all__ = ["CONSOLE_LINK", "LinkFaultError", "ConsoleLinkFault", "console_link_fault", "ConsoleLink"]

log = logging.getLogger("uvms.server")

#: the ``link`` value that names the console's link (the plant's is "plant-controller")
CONSOLE_LINK = "console"
_KEYS = {"link-loss": {"kind", "link", "loss_prob", "duration_s"},
         "link-delay": {"kind", "link", "delay_s", "duration_s"}}


class LinkFaultError(ValueError):
    """A console link fault refused: ``reasons`` holds one ``fault.key: rule`` line per rule."""

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = list(reasons)
        super().__init__("; ".join(self.reasons))


@dataclass(frozen=True)
class ConsoleLinkFault:
    kind: str  #: "link-loss" | "link-delay"
    loss_prob: float  #: -, the probability that one message is lost (link-loss)
    delay_s: float  #: s, the extra delay of every message (link-delay)
    t0: float  #: the console's clock at its start, s
    t1: float  #: ... at its end (inf: until cleared), s
    by: str

    def on(self, now: float) -> bool:
        return self.t0 <= now < self.t1

    @property
    def name(self) -> str:
        return (f"{self.kind} console p = {self.loss_prob:g}" if self.kind == "link-loss"
                else f"{self.kind} console {self.delay_s:g} s")


def _number(table: dict, key: str, default: float, lo: float, hi: float, reasons: list[str]) -> float:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        reasons.append(f"fault.{key}: expected a finite number, got {v!r}")
        return default
    if not lo < v <= hi:
        reasons.append(f"fault.{key}: must be > {lo:g} and <= {hi:g}, got {v:g}")
    return float(v)


def console_link_fault(table: dict, now: float, by: str) -> ConsoleLinkFault:
    """The console link fault of ``table`` starting at ``now`` (the console's clock);
    :class:`LinkFaultError` naming each key and rule broken."""
    kind = table.get("kind")
    if kind not in _KEYS:
        raise LinkFaultError([f"fault.kind: the console's link takes \"link-loss\" or \"link-delay\", got {kind!r}"])
    reasons = [f"fault.{k}: unknown key for {kind} on the console's link (keys: {', '.join(sorted(_KEYS[kind]))})"
               for k in sorted(set(table) - _KEYS[kind])]
    if "start_s" in table:
        reasons = [r for r in reasons if not r.startswith("fault.start_s")]
        reasons.append("fault.start_s: a live fault starts now; give duration_s (0 = until cleared) instead")
    loss = _number(table, "loss_prob", 1.0, 0.0, 1.0, reasons) if kind == "link-loss" else 0.0
    delay = _number(table, "delay_s", 0.2, 0.0, 2.0, reasons) if kind == "link-delay" else 0.0
    duration = table.get("duration_s", 0.0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration) \
            or duration < 0:
        reasons.append(f"fault.duration_s: must be a finite number >= 0 (0: until cleared), got {duration!r}")
        duration = 0.0
    if reasons:
        raise LinkFaultError(reasons)
    return ConsoleLinkFault(kind, loss, delay, now, math.inf if duration == 0 else now + float(duration), by)


class _Publisher:
    """A bus publisher whose ``put`` goes through the console's link (the rest is the wrapped one's)."""

    def __init__(self, link: "ConsoleLink", pub: Any):
        self._link, self._pub = link, pub

    def put(self, msg: Any) -> None:
        self._link.send(self._pub.put, msg)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pub, name)


class ConsoleLink:
    """The console's bus edge with its live link faults: :meth:`inbound` wraps a subscriber's
    handler, :meth:`publisher` a publisher. Without a fault on, a message passes at once, on the
    caller's thread. A delayed one is handed on by this link's own thread."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, seed: int | None = None):
        self.clock = clock
        self.faults: list[ConsoleLinkFault] = []
        self.lost = 0  #: messages the link lost, both ways
        self.delayed = 0  #: messages it delivered late
        self._rng = random.Random(seed)
        self._lock = threading.Lock()
        self._heap: list = []
        self._order = itertools.count()
        self._wake = threading.Condition(self._lock)
        self._stop = False
        self._thread: threading.Thread | None = None

    # -- the faults ------------------------------------------------------------------------------

    def add(self, fault: ConsoleLinkFault) -> None:
        with self._lock:
            self.faults.append(fault)

    def clear(self, now: float) -> list[ConsoleLinkFault]:
        """End every fault still on; returns those ended."""
        with self._lock:
            on = [f for f in self.faults if f.t1 > now]
            self.faults = [replace(f, t1=now) if f.t1 > now else f for f in self.faults]
        return on

    def live_lines(self, now: float) -> list[str]:
        out = []
        for f in list(self.faults):
            span = f"for {f.t1 - f.t0:.1f} s" if math.isfinite(f.t1) else "until cleared"
            ago = now - f.t0
            state = "on" if f.on(now) else "ended"
            out.append(f"{f.name}, {span} from {ago:.1f} s ago (the console's clock; {state}; injected by {f.by})")
        return out

    def _now_effect(self) -> tuple[float, float]:
        delay, loss = link_effect(self.faults, self.clock())
        return loss, delay

    # -- the edge ----------------------------------------------------------------------------------

    def _pass(self, deliver: Callable[[Any], None], msg: Any) -> None:
        if not self.faults:
            deliver(msg)
            return
        loss, delay = self._now_effect()
        if loss > 0.0 and self._rng.random() < loss:
            self.lost += 1
            return
        if delay <= 0.0:
            deliver(msg)
            return
        self.delayed += 1
        with self._lock:
            heapq.heappush(self._heap, (self.clock() + delay, next(self._order), deliver, msg))
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name="console-link", daemon=True)
                self._thread.start()
            self._wake.notify()

    def inbound(self, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        """``handler`` behind the link (a subscriber's callback)."""
        return lambda msg: self._pass(handler, msg)

    def send(self, put: Callable[[Any], None], msg: Any) -> None:
        self._pass(put, msg)

    def publisher(self, pub: Any) -> _Publisher:
        return _Publisher(self, pub)

    def query(self, ask: Callable[[], Any]) -> Any:
        """A query and its reply through the link: lost (TimeoutError) with the loss probability,
        the delay added twice (there and back)."""
        if not self.faults:
            return ask()
        loss, delay = self._now_effect()
        if loss > 0.0 and self._rng.random() < loss:
            self.lost += 1
            raise TimeoutError("the console's link lost the query (a live link-loss fault on the console's link)")
        if delay > 0.0:
            time.sleep(2 * delay)
        return ask()

    def _loop(self) -> None:
        while True:
            with self._lock:
                while not self._stop and (not self._heap or self._heap[0][0] > self.clock()):
                    wait = self._heap[0][0] - self.clock() if self._heap else None
                    self._wake.wait(wait)
                if self._stop:
                    return
                _, _, deliver, msg = heapq.heappop(self._heap)
            try:
                deliver(msg)
            except Exception:  # a handler's failure is the handler's; the link goes on
                log.exception("console link: a delayed message's handler failed")

    def close(self) -> None:
        with self._lock:
            self._stop = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
