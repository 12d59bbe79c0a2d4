"""The console's edge on the bus: one :class:`ConsoleBus` per server process.

It subscribes to telemetry, truth, state, command and events, watches every role's liveliness,
declares itself alive as ``server``, publishes ops and references and queries the controller's
``params`` queryable. Zenoh's callbacks run inline and only store: the latest message of each
topic, the recent Truth, State and Command by plant sample index (a ring of ``JOIN_SAMPLES``
each), and, for each Telemetry (the controller's 100 Hz view of the law), one typed
``bus.frames.Sample`` joining it with the Truth, State and Command of the *same* sample index
(``Telemetry.sample`` = ``Truth.sample`` = ``State.step`` = ``Command.step``). The plant's Truth
k often reaches the console after the controller's Telemetry k (measured: up to ~10 samples
later), so a Telemetry whose Truth is not there yet waits, in order, until it comes; when a later
Truth shows it lost, or after ``JOIN_WAIT_S``, the latest Truth stands in (``Sample.truth_sample``
says which one it was; a console without any Truth, a real rig's, does not wait). The websocket
fan-out (``server.routes.telemetry``) takes the finished samples at its own rate; nothing here
waits on a browser.

It also publishes the pilot stream (``Pilot``, 5 Hz, always: who holds the lease, or nobody),
from a thread of its own asking the web layer's lease (``run_pilot``): the controller disarms a
lease-bound arm when the stream stops or says nobody.

Alarms (server/alarms.py, docs/console.md "Alarms"): one :class:`~uvms.server.alarms.AlarmBoard`
decides what is an alarm. A thread evaluates its conditions 10 times a second (and every
``status()`` does): the console's own observations (the plant's state and the controller's
telemetry flowing, the bus, a latched e-stop or breach) and the conditions the processes raise
and clear by events (the plant's and the controller's watchdogs); a process's other alarm events
are latched until acknowledged. A role that said it stops (``lifecycle`` event) is not an alarm.
Each change is an event (kind "alarm", source "server") here and on the bus (``uvms up`` prints
them). Link truth: the status carries the age of the latest State and Telemetry.

Listeners (``add_listener``) get every bus event, every operator command and every audit entry
(the recorder writes them); ``wait_event`` lets a REST handler wait for the controller's verdict on an op or a
reference (its ``audit`` / ``reference`` events).
"""

from __future__ import annotations

import collections
import json
import logging
import math
import threading
import time
from typing import Any, Callable

import msgspec

from uvms.bus.frames import Alarm, LastCommand, LeaseRequestView, Links, PilotView, Sample, Status
from uvms.bus.messages import (
    Command,
    Event,
    FaultsReply,
    FaultsRequest,
    ForceReference,
    Ops,
    OrientationReference,
    ParamsReply,
    Pilot,
    ParamsRequest,
    Reference,
    State,
    Telemetry,
    Truth,
)
from uvms.bus.codec import BadMessage
from uvms.bus.session import BusConfig, BusNode

from .alarms import AlarmBoard, Change
from .description import ConsoleDescription
from .link import CONSOLE_LINK, ConsoleLink, LinkFaultError, console_link_fault

__all__ = ["ConsoleBus", "NoSupervisor", "NO_SUPERVISOR", "CHANNELS", "NEAR_BREACH", "JOIN_SAMPLES", "JOIN_WAIT_S", "JOIN_PENDING", "SampleRing"]

log = logging.getLogger("uvms.server")

CHANNELS = ("f", "y", "z", "o1", "o2", "o3")
#: a normalised error beyond this fraction of its bound is a near-breach (coloured, announced)
NEAR_BREACH = 0.8
#: a message older than this (wall clock) no longer counts as fresh, s (the page greys it: stale)
FRESH_S = 0.5
#: s a starting controller may take to answer the plant's first state (its law compiled and warmed
#: up; a fresh clone compiles for tens of seconds on a busy 2-core machine) before that is an alarm
START_S = 120.0
#: how often the alarm conditions are evaluated, Hz
ALARM_HZ = 10.0
#: the order in which conditions are evaluated: causes before their consequences (first-out)
ALARM_ORDER = ("bus", "controller", "plant", "controller-watchdog", "plant-watchdog", "estop", "breach")
#: how many recent plant samples of Truth, State and Command are kept for the join (0.5 s at 1 kHz)
JOIN_SAMPLES = 512
#: a Telemetry waits at most this long (wall clock) for the Truth of its sample, s
JOIN_WAIT_S = 0.1
#: and at most this many Telemetry wait at once (then the oldest goes with the latest Truth)
JOIN_PENDING = 64


#: the answer when a controller restart is asked for and no supervisor answers
NO_SUPERVISOR = ("no supervisor answers: a live controller restart needs the processes started by `uvms up`; "
                 "here, stop the controller process and start it again yourself")


class NoSupervisor(TimeoutError):
    """Nothing answered the ``process_faults`` query (no ``uvms up``); its text is for the page."""


class SampleRing:
    """The last ``size`` messages by plant sample index k (slot k mod size); ``put`` and ``get``
    are O(1) and safe from several threads (a slot is one (k, message) tuple, swapped at once)."""

    def __init__(self, size: int = JOIN_SAMPLES):
        self.size = size
        self._slots: list[tuple[int, Any] | None] = [None] * size

    def put(self, k: int, m: Any) -> None:
        self._slots[k % self.size] = (k, m)

    def get(self, k: int) -> Any:
        """The message of sample ``k``, or None when it is not (or no longer) here."""
        e = self._slots[k % self.size]
        return e[1] if e is not None and e[0] == k else None


def _initial_reference(desc: ConsoleDescription) -> Reference:
    r = desc.reference or {}
    try:
        return msgspec.convert({"robot": desc.robot, "t_s": 0.0, **r, "start_t_s": 0.0}, Reference)
    except (msgspec.ValidationError, ValueError):
        return Reference(robot=desc.robot, t_s=0.0)


class ConsoleBus:
    """The server's BusNode and what it keeps of the bus (thread-safe)."""

    def __init__(self, cfg: BusConfig, desc: ConsoleDescription, *, max_samples: int = 4000,
                 max_events: int = 500, clock: Callable[[], float] = time.monotonic):
        self.desc = desc
        self._clock = clock  # the freshness and the join's waits (tests give their own)
        self.robot = cfg.robot
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self.telemetry: Telemetry | None = None
        self.truth: Truth | None = None
        self.state: State | None = None
        self.command: Command | None = None
        self._truths, self._states, self._commands = SampleRing(), SampleRing(), SampleRing()
        self._wall: dict[str, float] = {}
        self._counts: collections.Counter[str] = collections.Counter()
        self._samples: collections.deque = collections.deque(maxlen=max_samples)
        self._pending: collections.deque = collections.deque()  # (clock, Telemetry) waiting for its Truth
        self.events: collections.deque = collections.deque(maxlen=max_events)
        self._event_id = 0
        self._listeners: list[Callable[[str, dict], None]] = []
        self._sinks: list[Callable[[Sample], None]] = []
        self.reference: Reference = _initial_reference(desc)
        self.paused = False
        self.last_command: LastCommand | None = None  # who commanded last, and when (wall)
        self._pilot_stop = threading.Event()
        self._pilot_lock = threading.RLock()  # the provider may announce a change itself
        self._pilot_provider: Callable[[], tuple[str, str, float]] | None = None
        self._pilot_thread: threading.Thread | None = None
        self._rtf = 0.0
        self._rtf_mark: tuple[float, float] | None = None  # (wall, t_s)
        self.board = AlarmBoard()
        self._alarm_lock = threading.Lock()
        self._evconds: dict[str, str] = {}  # conditions raised and cleared by events: key -> text
        self._latches: collections.deque = collections.deque()  # (key, text) of latched event alarms
        self._stopped: set[str] = set()  # roles that said they stop (lifecycle events)
        self._seen_alive: set[str] = set()
        self._alarm_stop = threading.Event()
        self.node = BusNode(cfg, on_bad=self._on_bad)
        n = self.node
        # the console's link to the robot, with its live faults (server/link.py), both ways
        self.link = ConsoleLink()
        lk = self.link
        self.pub_ops = lk.publisher(n.publisher("ops"))
        self.pub_ref = lk.publisher(n.publisher("reference"))
        self.pub_events = lk.publisher(n.publisher("events"))
        self.pub_pilot = lk.publisher(n.publisher("pilot"))
        n.subscribe("telemetry", lk.inbound(self._on_telemetry))
        n.subscribe("truth", lk.inbound(self._on_truth))
        n.subscribe("state", lk.inbound(self._on_state))
        n.subscribe("command", lk.inbound(self._on_command))
        n.subscribe("events", lk.inbound(self._on_event))
        n.watch_alive("*", self._on_alive)
        n.declare_alive("server")
        self._alarm_thread = threading.Thread(target=self._alarm_loop, name="console-alarms", daemon=True)
        self._alarm_thread.start()

    # -- lifecycle --------------------------------------------------------------------------------

    def close(self) -> None:
        self._pilot_stop.set()
        self._alarm_stop.set()
        if self._pilot_thread is not None:
            self._pilot_thread.join(timeout=2.0)
        self._alarm_thread.join(timeout=2.0)
        self.link.close()
        self.node.close()

    def run_pilot(self, provider: Callable[[], tuple[str, str, float]], hz: float = 5.0) -> None:
        """Publish ``Pilot(holder, lease, ttl_s) = provider()`` at ``hz`` from a thread (the
        provider also expires silent leases: it runs even when nothing else does)."""
        self._pilot_provider = provider

        def loop() -> None:
            period = 1.0 / hz
            next_t = time.monotonic()
            while not self._pilot_stop.is_set():
                self._publish_pilot()
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -1.0:
                    next_t, delay = time.monotonic(), 0.0
                self._pilot_stop.wait(max(0.0, delay))

        self._pilot_thread = threading.Thread(target=loop, name="console-pilot", daemon=True)
        self._pilot_thread.start()

    def _publish_pilot(self) -> None:
        try:
            with self._pilot_lock:
                holder, lease, ttl = self._pilot_provider()
                self.pub_pilot.put(Pilot(robot=self.robot, t_s=self.sim_time(), seq=self.pub_pilot.next_seq(),
                                         holder=holder, lease=lease, ttl_s=max(0.0, ttl)))
        except Exception:  # the stream must go on (its silence disarms the robot)
            log.exception("pilot stream failed")

    def pilot_changed(self) -> None:
        """Publish the pilot stream now, on the caller's thread (a grant or hand-over: the
        controller must see the new holder before the pilot's first arm arrives)."""
        if self._pilot_provider is not None:
            self._publish_pilot()

    def notify_audit(self, entry: dict) -> None:
        """Hand an audit entry to the listeners (the recorder's ``audit`` text log)."""
        self._notify("audit", entry)

    def add_listener(self, fn: Callable[[str, dict], None]) -> None:
        """``fn(kind, item)``: kind "event" (a bus event as a dict), "command" (an operator
        command as a dict) or "audit" (an audit entry); runs on the caller's thread: must not block."""
        self._listeners.append(fn)

    def add_sample_sink(self, fn: Callable[[Sample], None]) -> None:
        """``fn(sample)`` for every sample as it is made (on Zenoh's thread: store only)."""
        self._sinks.append(fn)

    def _notify(self, kind: str, item: dict) -> None:
        for fn in list(self._listeners):
            try:
                fn(kind, item)
            except Exception:  # a listener must never break the bus edge
                log.exception("console listener failed")

    # -- callbacks (Zenoh's network thread: store and return) ------------------------------------

    def _on_bad(self, topic: str, reason: str) -> None:
        self._counts[f"bad:{topic}"] += 1

    def _on_truth(self, m: Truth) -> None:
        now = self._clock()
        self._truths.put(m.sample, m)
        self.truth = m
        self._wall["truth"] = now
        if self._pending:
            with self._lock:
                done = self._ready(now)
            self._finish(done)

    def _on_state(self, m: State) -> None:
        now = self._clock()
        self._states.put(m.step, m)
        self.state = m
        self._wall["state"] = now
        mark = self._rtf_mark
        if mark is None or now - mark[0] > 10.0 or m.t_s < mark[1]:
            self._rtf_mark = (now, m.t_s)
        elif now - mark[0] >= 1.0:
            self._rtf = (m.t_s - mark[1]) / (now - mark[0])
            self._rtf_mark = (now, m.t_s)

    def _on_command(self, m: Command) -> None:
        self._commands.put(m.step, m)
        self.command = m
        self._wall["command"] = self._clock()

    def _on_telemetry(self, m: Telemetry) -> None:
        now = self._clock()
        self.telemetry = m
        self._wall["telemetry"] = now
        with self._lock:
            if not self._pending and (self.truth is None or self._truths.get(m.sample) is not None):
                done = [self._join(m)]
                self._samples.append(done[0])
            else:  # its Truth is not here yet: wait for it, in order
                self._pending.append((now, m))
                done = self._ready(now)
        self._finish(done)

    def _ready(self, now: float) -> list[Sample]:
        """Join the waiting Telemetry whose Truth came, was lost (a later one came) or is too late
        (JOIN_WAIT_S, JOIN_PENDING), oldest first, into the finished samples (under the lock, so
        that they stay in order whichever thread finishes them)."""
        out = []
        q = self._pending
        while q:
            t0, m = q[0]
            tr = self.truth
            if (self._truths.get(m.sample) is not None or tr is None or tr.sample > m.sample
                    or now - t0 > JOIN_WAIT_S or len(q) > JOIN_PENDING):
                q.popleft()
                out.append(self._join(m))
            else:
                break
        self._samples.extend(out)
        return out

    def _join(self, m: Telemetry) -> Sample:
        """The sample of Telemetry ``m``: with the Truth, State and Command of its sample index,
        the latest of each standing in for one that is not here."""
        k = m.sample
        tr, st, cmd = self._truths.get(k), self._states.get(k), self._commands.get(k)
        tr = self.truth if tr is None else tr
        st = self.state if st is None else st
        cmd = self.command if cmd is None else cmd
        return Sample(
            sample=k, truth_sample=tr.sample if tr is not None else None, t_s=m.t_s,
            f_N=tr.f_true_N if tr is not None else (st.f_meas_N if st is not None else m.f_filt_N),
            f_meas_N=st.f_meas_N if st is not None else m.f_filt_N, f_filt_N=m.f_filt_N,
            f_d_N=m.f_filt_N - m.e[0], e=m.e, lo=m.lo, hi=m.hi, xi=m.xi, e_zeta=m.e_zeta,
            rho_zeta=m.rho_zeta, tau=cmd.tau if cmd is not None else (),
            u_thrust_N=tr.u_thrust_N if tr is not None else (), breach=m.breach,
            controller_state=m.controller_state)

    def _finish(self, done: list[Sample]) -> None:
        """Hand finished samples to the sinks (not under the lock)."""
        for sample in done:
            for fn in self._sinks:
                try:
                    fn(sample)
                except Exception:
                    log.exception("sample sink failed")

    def _on_event(self, m: Event) -> None:
        if m.source == "server" and m.kind == "alarm":
            return  # our own alarm changes, back from the bus: logged when made
        # an event without a time of its own (t_s 0 after the start) gets the plant time of its arrival
        t_s = m.t_s if m.t_s > 0.0 else self.sim_time()
        self._add_event({"t_s": t_s, "kind": m.kind, "severity": m.severity, "text": m.text,
                         "source": m.source})
        self._alarm_input(m.source, m.kind, m.severity, m.text)

    def _alarm_input(self, source: str, kind: str, severity: str, text: str) -> None:
        """What a process's event means for the alarms (store only: the alarm thread acts)."""
        if kind == "lifecycle":
            if "stopped" in text:
                self._stopped.add(source)
            return
        if kind == "watchdog" and source in ("plant", "controller"):
            key = f"{source}-watchdog"
            if severity == "alarm":
                self._evconds[key] = f"{source}: {text}"
            elif severity == "info" and ("resumed" in text or "back" in text):
                self._evconds.pop(key, None)
            return
        if severity != "alarm" or kind in ("liveliness", "breach"):
            return  # liveliness and breaches: the console's own conditions say them
        key = kind if kind in ("pilot", "error", "recovery") else f"{source}:{kind}"
        self._latches.append((key, f"{source}: {text}"))

    def _on_alive(self, role: str, alive: bool) -> None:
        if alive:
            self._seen_alive.add(role)
            self._stopped.discard(role)
        self._add_event({"t_s": self.sim_time(), "kind": "liveliness", "severity": "info",
                         "text": f"{role} {'appeared' if alive else 'lost'} (seen by the console)",
                         "source": "server"})

    # -- alarms ---------------------------------------------------------------------------------

    def _alarm_loop(self) -> None:
        """Evaluate the alarms at ALARM_HZ. After a stall of the console itself (this thread woke
        late: the machine starved it) one round is skipped, so that the bus callbacks catch up
        first: the ages it would see are the console's own delay, not the plant's or the
        controller's (counted in ``console_stalls``)."""
        period = 1.0 / ALARM_HZ
        last = time.monotonic()
        while not self._alarm_stop.wait(period):
            now = time.monotonic()
            late, last = now - last > 3.0 * period, now
            if late:
                self._counts["console_stalls"] += 1
                continue
            try:
                self.evaluate_alarms()
            except Exception:  # the alarms must live on
                log.exception("alarm evaluation failed")

    def _age(self, topic: str) -> float | None:
        w = self._wall.get(topic)
        return None if w is None else max(0.0, self._clock() - w)

    def alarm_conditions(self) -> dict[str, str | None]:
        """The alarm conditions now (key -> what is wrong, None when fine), causes first."""
        cond: dict[str, str | None] = {}
        node = self.node
        if node.closed:
            return cond
        peers = len(node.peers())
        st_age, tel_age = self._age("state"), self._age("telemetry")
        state_ok = st_age is not None and st_age <= FRESH_S
        tel_ok = tel_age is not None and tel_age <= FRESH_S
        others = self._seen_alive - {"server"}
        # no peer and nothing flowing (data that flows proves the bus, whatever the peer count says)
        cond["bus"] = ("console: no bus peer and no data (lost the bus)"
                       if peers == 0 and others and not state_ok and not tel_ok else None)
        ctl_alive = node.is_alive("controller")
        plant_alive = node.is_alive("plant") or node.is_alive("rig")
        # the plant's token went away (seen before): the plant is lost, whatever it last sent
        plant_gone = not plant_alive and bool({"plant", "rig"} & self._seen_alive)
        ctl = None
        # the plant published a State the controller has not answered (in lockstep the plant then
        # waits: its silence is the controller's). Not when the plant's token is gone: a plant frozen
        # mid-send may have given its last state to the console and not to the controller (one link
        # per peer), and that unanswered state is the plant's doing
        st, cmd = self.state, self.command
        unanswered = st is not None and cmd is not None and cmd.step < st.step and not plant_gone
        # the plant's last state waits for its command (a starting controller warms up; lockstep waits
        # at every sample): the plant's silence is then the controller's to explain, not the plant's
        waiting = st is not None and (cmd is None or cmd.step < st.step) and not plant_gone
        # judged once it has answered (a starting controller warms its law up first)
        if "controller" not in self._stopped and tel_age is not None:
            if not tel_ok and unanswered and ctl_alive:
                ctl = f"controller stalled: no answer to the plant's state for {tel_age:.1f} s"
            elif not ctl_alive and not tel_ok:
                ctl = (f"controller lost: no telemetry for {tel_age:.1f} s and its liveliness token is gone"
                       if tel_age is not None else "controller lost: its liveliness token is gone")
            elif state_ok and not tel_ok:
                ctl = (f"controller silent: no telemetry for {tel_age:.1f} s while the plant's state flows"
                       if tel_age is not None else "controller silent: no telemetry while the plant's state flows")
        elif "controller" not in self._stopped and waiting and st_age is not None and st_age > START_S:
            ctl = (f"controller not answering: the plant's first state has waited {st_age:.0f} s for a command"
                   + ("" if ctl_alive else " and no controller is on the bus"))
        cond["controller"] = ctl
        pl = None
        stopped = ("plant" in self._stopped or "rig" in self._stopped) and not plant_alive
        if st_age is not None and not state_ok and not self.paused and not stopped and not waiting:
            pl = (f"plant silent: no state for {st_age:.1f} s (its liveliness token is still there: stalled?)"
                  if plant_alive else f"plant lost: no state for {st_age:.1f} s and its liveliness token is gone")
        cond["plant"] = pl
        for key in ("controller-watchdog", "plant-watchdog"):
            cond[key] = self._evconds.get(key)
        tel = self.telemetry if tel_age is not None and tel_age <= 2.0 else None
        cond["estop"] = "e-stop latched" if tel is not None and tel.controller_state == "estop" else None
        # a breach of the armed law (its safe behaviour runs); a disarmed law's latched breach is a
        # status: ARM says to reset first
        cond["breach"] = (f"breach on e_{tel.breach_channel} at t = {tel.breach_t_s:.3f} s: the law went safe"
                          if tel is not None and tel.breach and tel.controller_state == "breach-safe" else None)
        return cond

    #: the conditions judged by ages (only the alarm thread judges them: it knows when the
    #: console itself stalled); status() re-uses their last values
    AGE_KEYS = ("bus", "controller", "plant")

    def evaluate_alarms(self, ages: bool = True) -> None:
        """Evaluate the alarm conditions and the latched event alarms now; log the changes.
        ``ages`` False: the age-judged conditions keep the alarm thread's last values."""
        with self._alarm_lock:
            cond = self.alarm_conditions()
            if ages:
                self._age_cond = {k: cond.get(k) for k in self.AGE_KEYS}
            else:
                cond.update(getattr(self, "_age_cond", {}))
            now, t_s, wall = self._clock(), self.sim_time(), time.time()
            changes: list[Change] = []
            while self._latches:
                key, text = self._latches.popleft()
                changes.append(self.board.latch(key, text, now, t_s, wall))
            ordered = {k: cond.get(k) for k in ALARM_ORDER}
            ordered.update({k: v for k, v in cond.items() if k not in ordered})
            changes += self.board.update(ordered, now, t_s, wall)
        for c in changes:
            self._alarm_changed(c)

    def _alarm_changed(self, c: Change) -> None:
        """One alarm change: an event here (kind "alarm", source "server") and on the bus."""
        r = c.record
        shelved = self.board.shelved(r.key) is not None
        if c.kind == "raised":
            sev, text = "alarm", f"ALARM #{r.id} ({r.priority}): {r.text}. {r.action}"
            if r.latched:
                text += " (acknowledge it when done)"
            if shelved:
                sev, text = "info", f"alarm #{r.id} (shelved): {r.text}"
        elif c.kind == "knock-on":
            sev, text = "warning", f"alarm #{r.id}, knock-on: {c.text}"
        elif c.kind == "repeat":
            sev, text = "warning", f"alarm #{r.id} again ({r.repeats + 1} times): {c.text}"
        elif c.kind == "cleared":
            sev = "info"
            text = (f"alarm #{r.id} cleared: {r.text}" if c.key == r.key
                    else f"alarm #{r.id}, knock-on cleared: {c.text}")
        elif c.kind == "acked":
            sev, text = "info", f"alarm #{r.id} acknowledged by {c.by}: {r.text}"
        elif c.kind == "shelved":
            until = self.board.shelved(r.key)
            left = f" for {until[1] - time.time():.0f} s" if until else ""
            sev, text = "info", f"alarm #{r.id} ({r.key}) shelved by {c.by}{left}: {r.text}"
        else:
            sev, text = "info", f"alarm #{r.id} ({r.key}) unshelved by {c.by}: {r.text}"
        self._add_event({"t_s": self.sim_time(), "kind": "alarm", "severity": sev, "text": text,
                         "source": "server"})
        try:
            self.pub_events.put(Event(robot=self.robot, t_s=self.sim_time(), seq=self.pub_events.next_seq(),
                                      kind="alarm", severity=sev, text=text, source="server"))
        except Exception:
            log.exception("could not publish the alarm event")

    def ack_alarm(self, alarm_id: int, by: str) -> tuple[bool, str]:
        with self._alarm_lock:
            c, why = self.board.ack(alarm_id, by, time.time())
        if c is not None:
            self._alarm_changed(c)
        return c is not None, why

    def shelve_alarm(self, alarm_id: int, by: str, duration_s: float) -> tuple[bool, str]:
        with self._alarm_lock:
            c, why = self.board.shelve(alarm_id, by, duration_s, self._clock(), time.time())
        if c is not None:
            self._alarm_changed(c)
        return c is not None, why

    def unshelve_alarm(self, alarm_id: int, by: str) -> tuple[bool, str]:
        with self._alarm_lock:
            c, why = self.board.unshelve(alarm_id, by)
        if c is not None:
            self._alarm_changed(c)
        return c is not None, why

    def _add_event(self, ev: dict) -> None:
        with self._cv:
            self._event_id += 1
            ev = {"id": self._event_id, "wall_s": time.time(), **ev}
            self.events.append(ev)
            self._cv.notify_all()
        self._notify("event", ev)

    # -- reading ------------------------------------------------------------------------------------

    def take_samples(self) -> list[Sample]:
        """The samples finished since the last call (oldest first); a Telemetry that waited too
        long for its Truth is finished here with the latest."""
        if self._pending:
            with self._lock:
                done = self._ready(self._clock())
            self._finish(done)
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
        return out

    def sim_time(self) -> float:
        """The latest source time seen (the plant's simulated time), s."""
        st = self.state
        if st is not None:
            return st.t_s
        tel = self.telemetry
        return tel.t_s if tel is not None else 0.0

    def fresh(self, topic: str, within_s: float = FRESH_S) -> bool:
        w = self._wall.get(topic)
        return w is not None and self._clock() - w <= within_s

    def events_since(self, after_id: int = 0, limit: int = 200) -> list[dict]:
        with self._lock:
            evs = [e for e in self.events if e["id"] > after_id]
        return evs[-limit:]

    def last_event_id(self) -> int:
        with self._lock:
            return self._event_id

    def wait_event(self, pred: Callable[[dict], bool], after_id: int, timeout_s: float) -> dict | None:
        """The first event after ``after_id`` matching ``pred``, waiting up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for e in self.events:
                    if e["id"] > after_id and pred(e):
                        return e
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)

    def links(self, ws_clients: int = 0) -> Links:
        """Link states as the server sees them (``ws_clients``: the web layer's count)."""
        peers = len(self.node.peers()) if not self.node.closed else 0
        st_age, tel_age = self._age("state"), self._age("telemetry")
        return Links(server_bus="up" if peers > 0 else "down", bus_peers=peers,
                     controller_alive=self.node.is_alive("controller"),
                     plant_alive=self.node.is_alive("plant") or self.node.is_alive("rig"),
                     telemetry_fresh=self.fresh("telemetry"), state_fresh=self.fresh("state"),
                     ws_clients=ws_clients,
                     state_age_s=round(st_age, 3) if st_age is not None else None,
                     telemetry_age_s=round(tel_age, 3) if tel_age is not None else None)

    def alarms(self, links: Links | None = None) -> list[Alarm]:
        """The alarms listed (server/alarms.py): active or unacknowledged, shelved ones marked,
        each with its knock-ons. A near-breach is no alarm: the page colours its plot."""
        del links
        self.evaluate_alarms(ages=False)
        out: list[Alarm] = []
        with self._alarm_lock:
            for r in self.board.listed():
                shelf = self.board.shelved(r.key)
                out.append(Alarm(
                    kind=r.key, severity="warning" if r.priority == "low" else "alarm", text=r.text,
                    channel=self.telemetry.breach_channel if r.key == "breach" and self.telemetry else None,
                    id=r.id, priority=r.priority, action=r.action, active=r.active, acked_by=r.acked_by,
                    shelved_by=shelf[2] if shelf else None, shelved_until_wall_s=shelf[1] if shelf else None,
                    raised_t_s=r.raised_t_s, raised_wall_s=r.raised_wall_s, cleared_t_s=r.cleared_t_s,
                    knock_ons=[f"t = {k['t_s']:.2f} s: {k['text']}" + ("" if k["active"] else " (cleared)")
                               for k in r.knock_ons]))
        return out

    def alarm_counts(self) -> dict[str, int]:
        """Alarms raised, raised again before their ack (repeats) and knock-ons grouped since the
        start (no unit)."""
        with self._alarm_lock:
            return {"raised": self.board.raised, "repeats": self.board.repeat_count,
                    "knock_ons": self.board.knock_on_count}

    @staticmethod
    def near_breach(tel: Telemetry) -> dict[str, float]:
        """Channels whose error is beyond NEAR_BREACH of its bound: channel -> fraction of the bound."""
        out = {}
        for c, e, lo, hi in zip(CHANNELS, tel.e, tel.lo, tel.hi):
            bound = hi if e >= 0 else -lo
            if bound > 0:
                frac = abs(e) / bound
                if frac >= NEAR_BREACH:
                    out[c] = frac
        return out

    def status(self, *, ws_clients: int = 0, lease: dict | None = None) -> Status:
        """The console's status; ``lease``: the security layer's lease view ``{"pilot",
        "request"}`` (``Security.lease_view``), ``ws_clients``: the web layer's client count."""
        tel, cmd = self.telemetry, self.command
        links = self.links(ws_clients)
        pilot = request = None
        if lease is not None:
            pilot = msgspec.convert(lease["pilot"], PilotView) if lease.get("pilot") else None
            request = msgspec.convert(lease["request"], LeaseRequestView) if lease.get("request") else None
        return Status(
            robot=self.robot, scenario=self.desc.scenario, t_s=self.sim_time(), links=links,
            controller_state=tel.controller_state if tel is not None else None,
            mode=cmd.mode if cmd is not None else None,
            armed=bool(cmd.armed) if cmd is not None else False,
            loop_rate_hz=tel.loop_rate_hz if tel is not None else 0.0,
            real_time_factor=round(self._rtf, 3), paused=self.paused,
            breach=bool(tel.breach) if tel is not None else False, alarms=self.alarms(links),
            last_command=self.last_command,
            bad_messages={k[4:]: v for k, v in self._counts.items() if k.startswith("bad:")},
            pilot=pilot, lease_request=request)

    # -- commanding -----------------------------------------------------------------------------------

    def _command_event(self, text: str, by: str, **extra: Any) -> None:
        """Say what the operator asked on the bus (an audit event) and to the listeners."""
        self.last_command = LastCommand(by=by, wall_s=time.time())
        item = {"t_s": self.sim_time(), "by": by, "text": text, **extra}
        self._notify("command", item)
        try:
            self.pub_events.put(Event(robot=self.robot, t_s=self.sim_time(), seq=self.pub_events.next_seq(),
                                      kind="operator", severity="info", text=f"{by}: {text}",
                                      source="server"))
        except Exception:
            log.exception("could not publish the operator event")

    def faults(self, op: str, fault: dict | None = None, by: str = "console", timeout_s: float = 3.0) -> FaultsReply:
        """Inject a fault now, clear the live ones, or list them: the plant's through its
        ``faults`` queryable (blocking: never from a Zenoh callback), the console's own link's
        (``link = "console"``, server/link.py) here. Raises TimeoutError when no simulator
        answers (a rig has no such queryable; a console-link fault needs none)."""
        fault = dict(fault or {})
        now = self.link.clock()
        if op == "inject" and fault.get("link") == CONSOLE_LINK:
            try:
                f = console_link_fault(fault, now, by)
            except LinkFaultError as e:
                reply = FaultsReply(robot=self.robot, t_s=self.sim_time(), accepted=False, reasons=e.reasons,
                                    live=self.link.live_lines(now), t_plant_s=self.sim_time())
            else:
                self.link.add(f)
                span = f"for {f.t1 - f.t0:g} s" if math.isfinite(f.t1) else "until cleared"
                self._add_event({"t_s": self.sim_time(), "kind": "fault", "severity": "warning", "source": "server",
                                 "text": f"fault {f.name} injected live by {by}, {span} (the console's clock): "
                                         "what the console sends and receives"})
                reply = FaultsReply(robot=self.robot, t_s=self.sim_time(), accepted=True,
                                    live=self.link.live_lines(now), t_plant_s=self.sim_time())
            self._command_event(f"fault inject {fault}: {'accepted' if reply.accepted else 'refused: ' + '; '.join(reply.reasons)}",
                                by, fault=fault, accepted=reply.accepted)
            return reply
        if op == "inject" and fault.get("kind") == "controller-restart":  # a process fault: the supervisor's
            req = FaultsRequest(robot=self.robot, t_s=self.sim_time(), op=op, fault=fault, by=by)
            try:
                reply = self.link.query(lambda: self.node.query("process_faults", req, timeout_s=timeout_s))
            except TimeoutError as e:
                raise (e if "console's link" in str(e) else NoSupervisor(NO_SUPERVISOR)) from None
            self._command_event(f"fault inject {fault}: {'accepted' if reply.accepted else 'refused: ' + '; '.join(reply.reasons)}",
                                by, fault=fault, accepted=reply.accepted)
            return reply
        ended = self.link.clear(now) if op == "clear" else []
        for f in ended:
            self._add_event({"t_s": self.sim_time(), "kind": "fault", "severity": "warning", "source": "server",
                             "text": f"fault {f.name} cleared by {by}"})
        req = FaultsRequest(robot=self.robot, t_s=self.sim_time(), op=op, fault=fault, by=by)
        try:
            reply = self.link.query(lambda: self.node.query("faults", req, timeout_s=timeout_s))
        except TimeoutError:
            if not ended:
                raise
            reply = FaultsReply(robot=self.robot, t_s=self.sim_time(), accepted=True, t_plant_s=self.sim_time())
        form = reply.form
        if form:  # the console's own link beside the plant's
            spec = json.loads(form)
            for kind in ("link-loss", "link-delay"):
                for fld in spec.get(kind, {}).get("fields", []):
                    if fld["name"] == "link":
                        fld["choices"] = list(fld["choices"]) + [CONSOLE_LINK]
                        fld["doc"] += (' Or "console": the console\'s own link to the robot, both ways, timed '
                                       "by the console's clock (server/link.py).")
            form = json.dumps(spec)
        sup_live: list[str] = []
        if op == "list":  # `uvms up`'s supervisor, when there is one: the live controller restart
            try:
                sup = self.link.query(lambda: self.node.query(
                    "process_faults", msgspec.structs.replace(req, t_s=self.sim_time()), timeout_s=min(timeout_s, 1.0)))
            except (TimeoutError, BadMessage):
                sup = None  # no supervisor (the processes were started one by one): no restart in the form
            if sup is not None:
                sup_live = list(sup.live)
                if form and sup.form:
                    form = json.dumps({**json.loads(form), **json.loads(sup.form)})
        reply = msgspec.structs.replace(reply, live=list(reply.live) + sup_live + self.link.live_lines(self.link.clock()),
                                        form=form)
        if op != "list":
            what = f"fault {op}" + (f" {fault}" if op == "inject" else "")
            self._command_event(f"{what}: {'accepted' if reply.accepted else 'refused: ' + '; '.join(reply.reasons)}",
                                by, fault=fault, accepted=reply.accepted)
        return reply

    def send_op(self, op: str, by: str, wait_s: float = 3.0, lease: str = "") -> dict:
        """Publish an Ops (under ``lease``, the pilot's, "" for none); for controller ops wait up
        to ``wait_s`` for its audit verdict (0: do not wait). Returns {"op", "accepted": bool |
        None, "text"}."""
        after = self.last_event_id()
        msg = Ops(robot=self.robot, t_s=self.sim_time(), seq=self.pub_ops.next_seq(), op=op, by=by, lease=lease)
        self.pub_ops.put(msg)
        self._command_event(f"op {op}", by, op=op)
        if op in ("pause", "resume"):
            self.paused = op == "pause"
        if wait_s <= 0:
            return {"op": op, "accepted": None, "text": "sent"}
        # the controller's verdict: "<op> by <by>[ under lease '<id>']: accepted|refused (...)"
        prefixes = (f"{op} by {by}:", f"{op} by {by} under lease ")
        ev = self.wait_event(lambda e: e["kind"] == "audit" and e["source"] == "controller"
                             and e["text"].startswith(prefixes), after, wait_s)
        if ev is None:
            return {"op": op, "accepted": None, "text": "no verdict from the controller within "
                                                        f"{wait_s:g} s"}
        return {"op": op, "accepted": ": accepted" in ev["text"], "text": ev["text"]}

    def send_reference(self, force: ForceReference, path, orientation: OrientationReference | None,
                       by: str, wait_s: float = 3.0) -> dict:
        """Publish a Reference starting now (the latest source time); wait for the controller's
        verdict (its ``reference`` event). Returns {"accepted": bool | None, "text", "reference"}."""
        now = self.sim_time()
        ref = Reference(robot=self.robot, t_s=now, seq=self.pub_ref.next_seq(), force=force, path=path,
                        orientation=orientation or self.reference.orientation, start_t_s=now)
        after = self.last_event_id()
        self.pub_ref.put(ref)
        self._command_event(f"reference {path.type} (f_d {force.type} {force.value_N:g} N)", by,
                            reference=msgspec.to_builtins(ref))
        ev = self.wait_event(lambda e: e["kind"] == "reference" and e["source"] == "controller",
                             after, wait_s)
        if ev is None:
            return {"accepted": None, "text": f"no verdict from the controller within {wait_s:g} s",
                    "reference": ref}
        accepted = "refused" not in ev["text"]
        if accepted:
            self.reference = ref
        return {"accepted": accepted, "text": ev["text"], "reference": ref}

    def params(self, changes: dict | None = None, by: str = "console", timeout_s: float = 3.0) -> ParamsReply:
        """Get (``changes`` None) or set parameters through the controller's queryable (blocking:
        never from a Zenoh callback). Raises TimeoutError when no controller answers."""
        if changes:
            req = ParamsRequest(robot=self.robot, t_s=self.sim_time(), op="set", changes=changes, by=by)
        else:
            req = ParamsRequest(robot=self.robot, t_s=self.sim_time(), op="get", by=by)
        reply = self.link.query(lambda: self.node.query("params", req, timeout_s=timeout_s))
        if changes:
            self._command_event(f"params set {changes}: "
                                f"{'accepted' if reply.accepted else 'refused: ' + '; '.join(reply.reasons)}",
                                by, changes=changes, accepted=reply.accepted)
        return reply
