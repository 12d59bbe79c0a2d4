"""Who may do what on the console: the security layer's decisions, without the web framework.

:class:`Security` joins the users file (``auth.UserStore``), the sessions, the login throttle,
the command guard (``hygiene``), the pilot lease (``lease``) and the audit log (``audit``). The
web application (``server.app``) asks it about every request: ``gate_http`` / ``gate_ws`` before
a route runs (a session, the Origin, the CSRF token, a changed one-time password, no viewer
commands), ``command`` inside each command's route (role, sequence, time, rate, lease). A refusal
is raised as :class:`Refused` (the app answers it as ``{"detail": {"code", "reasons"}}``) and
audited. It holds one lock: the request threads, the event loop and the pilot thread share it.

Rules (docs/security.md): every request, the page's files included, must name one of the
console's own names in its ``Host`` header (``check_host``: DNS rebinding); every ``/api/*`` but
login and session, ``/ws/*``, ``/viser*`` and ``/review*`` need
a session; every POST/DELETE but login needs the session's ``X-CSRF-Token`` and, when the browser
sends one, the server's own ``Origin`` (a websocket must send it); viewers command nothing;
operators need the lease for everything but e-stop, preview and camera; admins also manage users,
read the audit log and force a takeover.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from .audit import AuditLog, verdict_outcome
from .auth import RANK, Session, SessionStore, UserError, UserStore, check_password
from .hygiene import CommandGuard, LoginThrottle, Refusal, TokenBucket
from .lease import LeaseState, Outcome

__all__ = ["Security", "Caller", "Refused", "COOKIE", "host_name", "own_host_names", "WILDCARD_BINDS"]

log = logging.getLogger("uvms.server")

COOKIE = "uvms_session"
_STATE_CHANGING = {"POST", "DELETE", "PUT", "PATCH"}
_PUBLIC_API = {"/api/login", "/api/session"}
_MUST_CHANGE_OK = {"/api/session", "/api/password", "/api/logout"}
_VIEWER_MAY_POST = {"/api/login", "/api/logout", "/api/password"}


#: bind addresses that mean every interface of the machine
WILDCARD_BINDS = ("", "0.0.0.0", "::", "[::]")


def host_name(host: str) -> str:
    """The name part of a ``Host`` header (or of a bind address, an ``--allowed-host``), lower
    case, without the port and a trailing dot; an IPv6 address in brackets: ``[::1]:8765`` ->
    ``[::1]``, ``Console.Example.org.:443`` -> ``console.example.org``, ``::1`` -> ``[::1]``."""
    h = host.strip().lower()
    if h.startswith("["):
        end = h.find("]")
        return h[:end + 1] if end > 0 else h
    if h.count(":") > 1:  # a bare IPv6 address (a bind address or a name given by hand)
        return f"[{h}]"
    return h.rsplit(":", 1)[0].rstrip(".") if ":" in h else h.rstrip(".")


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name.strip("[]"))
    except ValueError:
        return False
    return True


def own_host_names(bind: str, allowed: tuple[str, ...] = ()) -> frozenset[str]:
    """The names a request may give in ``Host``: loopback's (``localhost``, ``127.0.0.1``,
    ``[::1]``), the bind address, ``allowed``; bound to every interface, also the machine's
    host name and fully qualified name (and any IP literal: see :meth:`Security.host_ok`)."""
    names = {"localhost", "127.0.0.1", "[::1]"} | {host_name(a) for a in allowed if a.strip()}
    if bind in WILDCARD_BINDS:
        for n in (socket.gethostname(), socket.getfqdn()):
            if n:
                names.add(host_name(n))
    else:
        names.add(host_name(bind))
    return frozenset(names)


class Refused(Exception):
    """A request refused by the security layer (``refusal``: status, code, reason)."""

    def __init__(self, refusal: Refusal):
        super().__init__(refusal.reason)
        self.refusal = refusal


@dataclass
class Caller:
    """Who is asking: their session and user (None when anonymous), address and client id."""

    session: Session | None
    user: dict | None
    ip: str
    client: str = ""

    @property
    def name(self) -> str:
        return self.user["name"] if self.user else ""

    @property
    def role(self) -> str:
        return self.user["role"] if self.user else ""


def _refuse(status: int, code: str, reason: str, retry_after_s: float | None = None) -> Refused:
    return Refused(Refusal(status, code, reason, retry_after_s))


class Security:
    def __init__(self, users: UserStore, audit: AuditLog, *, lease_s: float = 3.0, request_s: float = 15.0,
                 secure_cookies: bool = False, allowed_origins: tuple[str, ...] = (),
                 bind_host: str = "127.0.0.1", allowed_hosts: tuple[str, ...] = (),
                 sim_time: Callable[[], float] = lambda: 0.0,
                 disarm: Callable[[str, str, bool], dict] | None = None,
                 armed: Callable[[], bool] = lambda: False,
                 on_lease_change: Callable[[], None] = lambda: None,
                 clock: Callable[[], float] = time.monotonic, wall: Callable[[], float] = time.time):
        self.users = users
        self.audit = audit
        self.secure_cookies = secure_cookies
        self.allowed_origins = {o.rstrip("/").lower() for o in allowed_origins}
        #: the names a request's Host header may give (DNS rebinding: check_host)
        self.host_names = own_host_names(bind_host, allowed_hosts)
        self._any_ip = bind_host in WILDCARD_BINDS
        self.sessions = SessionStore()
        self.throttle = LoginThrottle()
        self.guard = CommandGuard()
        self.lease = LeaseState(lease_s, request_s)
        self.sim_time = sim_time
        # disarm(by, lease, wait) -> the op's answer: the robot made safe when a pilot goes
        self._disarm = disarm or (lambda by, lease, wait: {"accepted": None, "text": "no bus"})
        self._expiry_disarms: list[threading.Thread] = []  # disarms after an expiry, awaiting a verdict
        self._armed = armed
        self._changed = on_lease_change  # the pilot stream says the new holder at once
        self.clock, self.wall = clock, wall
        self.lock = threading.RLock()
        # an argon2 check takes ~0.1 s and 64 MiB: a login flood must not run dozens at once
        self._hashing = threading.BoundedSemaphore(2)
        # anonymous refusals are audited at most 5/s per address (bursts of 20), so that a flood
        # cannot fill the disk; the next line written says how many were left out
        self._anon_audit: dict[str, TokenBucket] = {}
        self._anon_skipped: dict[str, int] = {}

    # -- who is asking ---------------------------------------------------------------------------

    def caller(self, sid: str | None, ip: str, client: str = "") -> Caller:
        """The caller of a request carrying cookie ``sid``: a live session of an existing user."""
        s = self.sessions.get(sid, self.clock())
        try:
            u = self.users.get(s.user) if s is not None else None
        except UserError:  # the file was broken by hand meanwhile: nobody is let in until it is fixed
            log.error("users file unreadable: every session refused until it is fixed", exc_info=True)
            return Caller(None, None, ip, client)
        if s is not None and u is None:  # the user was removed meanwhile: the session is over
            self.sessions.drop(s.id)
            s = None
        return Caller(s, u, ip, client)

    def own_origin_ok(self, origin: str, scheme: str, host: str) -> bool:
        """``origin`` is the server's own (``scheme://host[:port]`` of the Host header) or allowed."""
        o = origin.rstrip("/").lower()
        web = "https" if scheme in ("https", "wss") else "http"
        return o == f"{web}://{host.lower()}" or o in self.allowed_origins

    # -- the gates (before any route) ------------------------------------------------------------

    def host_ok(self, host: str) -> bool:
        """``host`` (a Host header) names this console. A hostile page that rebinds its own DNS
        name to this machine's address sends that name; an IP literal cannot be rebound, so when
        the console listens on every interface any IP literal is its own (the machine's
        addresses change with its networks), else only the bind address and loopback's."""
        name = host_name(host)
        return bool(name) and (name in self.host_names or (self._any_ip and _is_ip(name)))

    def check_host(self, method: str, path: str, c: Caller, host: str | None) -> None:
        """Raise Refused (421 ``host``, audited) unless the Host header names this console."""
        if host is not None and self.host_ok(host):
            return
        names = ", ".join(sorted(self.host_names))
        reason = (f"Host {host!r} is not one of this console's names ({names}): open the console by one of "
                  "them; if {host_name(host)!r} is a name of this machine, start the console with "
                  f"--allowed-host {host_name(host)}") if host else \
            f"no Host header: name one of this console's names ({names})"
        raise self._audited(c, f"{method} {path}", _refuse(421, "host", reason), True)

    def gate_http(self, method: str, path: str, c: Caller, headers: dict[str, str], scheme: str, host: str) -> None:
        """Raise Refused unless this HTTP request may reach its route (module docstring)."""
        if not (path.startswith("/api/") or path == "/api" or path == "/viser" or path.startswith("/viser/")
                or path == "/review" or path.startswith("/review/")):
            return  # the page, its scripts and styles are public
        changing = method.upper() in _STATE_CHANGING
        origin = headers.get("origin")
        if changing and origin is not None and not self.own_origin_ok(origin, scheme, host):
            raise self._audited(c, f"{method} {path}", _refuse(403, "origin", f"Origin {origin!r} is not this "
                                                                              "server's own"), changing)
        if path in _PUBLIC_API or path.startswith("/review/rrd/"):  # the latter: a signed link (server/review.py)
            return
        if c.session is None:
            raise self._audited(c, f"{method} {path}", _refuse(401, "login", "log in first (no valid session)"),
                                changing)
        if changing and not hmac.compare_digest(headers.get("x-csrf-token", ""), c.session.csrf):
            raise self._audited(c, f"{method} {path}", _refuse(403, "csrf", "X-CSRF-Token: missing or not this "
                                                                            "session's"), True)
        if c.user["must_change"] and path not in _MUST_CHANGE_OK:
            raise _refuse(403, "must-change-password", "choose a new password first (POST /api/password)")
        if changing and c.role == "viewer" and path not in _VIEWER_MAY_POST:
            raise self._audited(c, f"{method} {path}", _refuse(403, "role", "viewers command nothing"), True)

    def gate_ws(self, path: str, c: Caller, headers: dict[str, str], scheme: str, host: str) -> None:
        """Raise Refused unless this websocket may be accepted (a session and the own Origin)."""
        origin = headers.get("origin")
        if origin is None or not self.own_origin_ok(origin, scheme, host):
            raise self._audited(c, f"websocket {path}", _refuse(403, "origin", f"Origin {origin!r} is not this "
                                                                               "server's own"), True)
        if c.session is None:
            raise self._audited(c, f"websocket {path}", _refuse(401, "login", "log in first (no valid session)"),
                                True)
        if c.user["must_change"]:
            raise _refuse(403, "must-change-password", "choose a new password first (POST /api/password)")

    # -- commands (inside their routes) -------------------------------------------------------

    def command(self, c: Caller, headers: dict[str, str], what: str, *, role: str = "operator",
                lease: bool = True, rate: bool = True) -> str:
        """Check one command: role, hygiene headers, lease. Returns the caller's lease id when
        they hold the lease ("" otherwise); raises Refused (audited)."""
        if c.session is None:  # the gate saw to it; a route called outside it must not pass
            raise self._audited(c, what, _refuse(401, "login", "log in first (no valid session)"), True)
        if RANK.get(c.role, -1) < RANK[role]:
            raise self._audited(c, what, _refuse(403, "role", f"{what}: needs role {role} (you are {c.role})"), True)
        with self.lock:
            r = self.guard.check(c.session.id, headers.get("x-client-id"), headers.get("x-seq"),
                                 headers.get("x-sent-ms"), self.clock(), self.wall() * 1e3, rate_limited=rate)
            if r is not None:
                raise self._audited(c, what, Refused(r), True)
            now = self.clock()
            holds = self.lease.holds(c.session.id, c.client, now)
            if lease and not holds:
                h = self.lease.holder
                why = (f"{what}: {h.user} holds the pilot lease" if h is not None and
                       (h.session != c.session.id or h.client != c.client) else
                       f"{what}: request the pilot lease first")
                raise self._audited(c, what, _refuse(403, "lease", why), True)
            return self.lease.holder.lease if holds else ""

    # -- audit ---------------------------------------------------------------------------------

    def record(self, c: Caller, what: str, outcome: str, why: str = "", before: Any = None,
               after: Any = None) -> dict:
        return self.audit.record(who=c.name, role=c.role, client=c.client, ip=c.ip, what=what, before=before,
                                 after=after, outcome=outcome, why=why, t_s=self.sim_time())

    def _audited(self, c: Caller, what: str, e: Refused, audit: bool = True) -> Refused:
        if not audit:
            return e
        why = f"{e.refusal.code}: {e.refusal.reason}"
        if c.session is None:
            note = self._anon_budget(c.ip)
            if note is None:
                return e
            why += note
        self.record(c, what, "refused", why)
        return e

    def _anon_budget(self, ip: str) -> str | None:
        """None when this address's allowance of anonymous refusal lines is used up (the line
        is left out), else a note on how many were left out before this one."""
        with self.lock:
            b = self._anon_audit.get(ip)
            if b is None:
                if len(self._anon_audit) > 10_000:
                    self._anon_audit.clear()
                b = self._anon_audit[ip] = TokenBucket(5.0, 20.0, self.clock())
            if not b.take(self.clock()):
                self._anon_skipped[ip] = self._anon_skipped.get(ip, 0) + 1
                return None
            skipped = self._anon_skipped.pop(ip, 0)
        return f" ({skipped} more anonymous refusals from {ip} not logged)" if skipped else ""

    # -- login, logout, password -----------------------------------------------------------------

    def session_body(self, c: Caller) -> dict:
        body = {"user": c.name, "role": c.role, "csrf": c.session.csrf,
                "must_change_password": bool(c.user["must_change"]), "server_ms": int(self.wall() * 1e3)}
        if c.client:
            with self.lock:
                body["holder"] = self.lease.holds(c.session.id, c.client, self.clock())
        return body

    def login(self, name: str, password: str, ip: str, client: str = "") -> tuple[Session, dict]:
        """A new session, or Refused (401 login, 429 throttled); audited either way."""
        keys = [f"name:{name}", f"ip:{ip}"]
        with self.lock:
            left = self.throttle.locked(keys, self.clock())
        if left > 0:
            e = _refuse(429, "throttled", f"too many failed logins: try again in {left:.0f} s", left)
            note = self._anon_budget(ip)
            if note is not None:
                self.audit.record(who=name[:64], ip=ip, client=client, what="login", outcome="refused",
                                  why=f"throttled: locked for {left:.1f} s more{note}", t_s=self.sim_time())
            raise e
        try:
            with self._hashing:
                u = self.users.verify(name, password)
        except UserError as e:
            log.error("login refused: %s", e)
            raise _refuse(503, "users", "the users file is unreadable: ask an administrator") from None
        if u is None:
            with self.lock:
                lock = self.throttle.failure(keys, self.clock())
            self.audit.record(who=name[:64], ip=ip, client=client, what="login", outcome="refused",
                              why="wrong user name or password" + (f"; locked for {lock:g} s" if lock else ""),
                              t_s=self.sim_time())
            if lock:  # the failure that starts a lockout says so at once, not at the next attempt
                raise _refuse(429, "throttled", "wrong user name or password; too many failed logins: "
                              f"try again in {lock:.0f} s", lock)
            raise _refuse(401, "login", "wrong user name or password")
        with self.lock:
            self.throttle.success(keys)
        s = self.sessions.create(u["name"], self.clock())
        c = Caller(s, u, ip, client)
        self.record(c, "login", "accepted", "one-time password: must change it" if u["must_change"] else "")
        return s, self.session_body(c)

    def logout(self, c: Caller) -> None:
        self._end_sessions(c, [c.session], "logout")
        self.record(c, "logout", "accepted")

    def change_password(self, c: Caller, old: str, new: str) -> dict:
        what = "password change"
        with self.lock:
            left = self.throttle.locked([f"name:{c.name}"], self.clock())
        if left > 0:
            raise self._audited(c, what, _refuse(429, "throttled", f"too many failed attempts: try again in "
                                                                   f"{left:.0f} s", left))
        with self._hashing:
            ok = self.users.verify(c.name, old) is not None
        if not ok:
            with self.lock:
                self.throttle.failure([f"name:{c.name}", f"ip:{c.ip}"], self.clock())
            raise self._audited(c, what, _refuse(403, "login", "old: not your current password"))
        if new == old:
            raise self._audited(c, what, Refused(Refusal(422, "password", "new: must differ from the old one")))
        try:
            check_password(new)
            self.users.set_password(c.name, new, must_change=False)
        except UserError as e:
            raise self._audited(c, what, Refused(Refusal(422, "password", f"new {e}"))) from None
        # the user's other sessions end (someone who knew the old password is out)
        others = self.sessions.drop_user(c.name, keep=c.session.id)
        self._end_sessions(c, others, "password change")
        self.record(c, what, "accepted", f"{len(others)} other session(s) ended" if others else "")
        c.user = self.users.get(c.name)
        return self.session_body(c)

    # -- the lease -------------------------------------------------------------------------------

    def lease_view(self) -> dict:
        with self.lock:
            return self.lease.view(self.clock())

    def _lease_audit(self, c: Caller | None, what: str, o: Outcome) -> None:
        if o.kind in ("granted", "accepted", "forced", "released", "expired"):
            self._changed()
        h = lambda x: None if x is None else {"user": x.user, "client": x.client, "lease": x.lease}  # noqa: E731
        who = c or Caller(None, None, "")
        self.audit.record(who=who.name or "server", role=who.role, client=who.client, ip=who.ip, what=what,
                          before=h(o.before), after=h(o.after), why=o.text, t_s=self.sim_time(),
                          # what the server saw happen is no answer to anyone: audited as what it is
                          outcome={"denied": "refused", "expired": "expired", "lapsed": "lapsed"}.get(o.kind, "accepted"))

    def lease_request(self, c: Caller) -> tuple[int, dict]:
        with self.lock:
            ticked = self.lease.tick(self.clock())
            o = self.lease.ask(c.name, c.role, c.session.id, c.client, self.clock(), self.wall())
            view = self.lease.view(self.clock())
        self._ticked(ticked)
        self._lease_audit(c, "lease request" if o.kind == "pending" else "lease grant", o)
        if o.kind == "granted":
            return 200, {"granted": True, "pilot": view["pilot"]}
        return 202, {"granted": False, "pending": True, "text": o.text, "lapses_in_s": self.lease.request_s}

    def lease_answer(self, c: Caller, accept: bool) -> dict:
        with self.lock:
            ticked = self.lease.tick(self.clock())
            o = self.lease.answer(c.session.id, c.client, accept, self.clock(), self.wall())
            view = self.lease.view(self.clock())
        self._ticked(ticked)
        self._lease_audit(c, "lease answer " + ("accept" if accept else "refuse"), o)
        if o.kind == "denied":
            raise _refuse(403, "lease", o.text)
        return {"accepted": o.kind == "accepted", "text": o.text, **view}

    def lease_force(self, c: Caller) -> dict:
        with self.lock:
            ticked = self.lease.tick(self.clock())
            o = self.lease.force(c.name, c.role, c.session.id, c.client, self.clock(), self.wall())
            view = self.lease.view(self.clock())
        self._ticked(ticked)
        self._lease_audit(c, "lease force", o)
        return {"granted": True, "text": o.text, **view}

    def lease_release(self, c: Caller) -> dict:
        with self.lock:
            ticked = self.lease.tick(self.clock())
            holds = self.lease.holds(c.session.id, c.client, self.clock())
            lease_id = self.lease.holder.lease if holds else ""
        self._ticked(ticked)
        disarmed = None
        if holds and self._armed():  # never leave an armed robot without a pilot
            disarmed = self._disarm(c.name, lease_id, True)
        with self.lock:
            ticked = self.lease.tick(self.clock())
            o = self.lease.release(c.session.id, c.client, self.clock())
        self._ticked(ticked)
        self._lease_audit(c, "lease release", o)
        if o.kind == "denied":
            raise _refuse(403, "lease", o.text)
        return {"released": True, "text": o.text, "disarmed": disarmed}

    def heartbeat(self, c: Caller, client: str | None = None) -> bool:
        """Renew the lease of ``client`` (default the caller's) of this session; True if held."""
        if c.session is None:
            return False
        with self.lock:
            ticked = self.lease.tick(self.clock())
            ok = self.lease.heartbeat(c.session.id, client or c.client, self.clock()).kind == "renewed"
        self._ticked(ticked)
        return ok

    def tick(self) -> tuple[str, str, float]:
        """Expire silent leases (and make the robot safe), lapse requests; the pilot stream's
        (holder, lease, ttl_s). Called at 5 Hz by the bus edge's pilot thread."""
        with self.lock:
            now = self.clock()
            outs = self.lease.tick(now)
            h = self.lease.holder
            pilot = (h.user, h.lease, self.lease.expires_in(now)) if h is not None else ("", "", 0.0)
        self._ticked(outs)
        return pilot

    def _ticked(self, outs: list[Outcome]) -> None:
        """Report what a tick did (outside the lock): an expiry disarms the robot, audited."""
        for o in outs:
            if o.kind == "expired":
                self._lease_audit(None, "lease expiry", o)
                t = threading.Thread(target=self._expiry_disarm, args=(o, self.sim_time()), daemon=True,
                                     name="lease-expiry-disarm")
                with self.lock:
                    self._expiry_disarms = [x for x in self._expiry_disarms if x.is_alive()] + [t]
                t.start()
            else:
                self._lease_audit(None, "lease request lapse", o)

    def _expiry_disarm(self, o: Outcome, t_s: float) -> None:
        """Disarm after a lease expired (nobody asked: the server's own act) and audit it with the
        controller's verdict, waited for here (up to the op's wait, server/node.py ``send_op``)
        and not in the tick, which runs the pilot stream and every operation."""
        by = f"server: lease of {o.before.user} expired"
        try:
            ans = self._disarm(by, o.before.lease, True)
        except Exception as e:  # the bus closing under it: still audited, never as accepted
            log.exception("disarm after a lease expiry failed")
            ans = {"accepted": None, "text": f"not sent ({type(e).__name__}: {e})"}
        self.audit.record(who="server", what="op disarm", outcome=verdict_outcome(ans["accepted"]),
                          why=f"server: {o.text}; nobody asked: the server disarms the robot; "
                              f"the controller: {ans['text']}",
                          before={"lease": o.before.lease, "user": o.before.user}, t_s=t_s)

    def wait_expiry_disarms(self, timeout_s: float) -> bool:
        """Wait until every disarm after a lease expiry is audited (at shutdown, before the
        audit log closes); True when none is left."""
        deadline = time.monotonic() + timeout_s
        with self.lock:
            pending = list(self._expiry_disarms)
        for t in pending:
            t.join(max(0.0, deadline - time.monotonic()))
        return not any(t.is_alive() for t in pending)

    # -- users (admin) ---------------------------------------------------------------------------

    def _end_sessions(self, c: Caller | None, sessions: list[Session], why: str) -> None:
        """End sessions; a lease one of them held is released (disarming an armed robot first)."""
        for s in sessions:
            if s is None:
                continue
            self.sessions.drop(s.id)
            with self.lock:
                self.guard.forget_session(s.id)
                h = self.lease.holder
                holds = h is not None and h.session == s.id
            if holds:
                if self._armed():
                    self._disarm(f"server: {h.user} {why}", h.lease, True)
                with self.lock:
                    ticked = self.lease.tick(self.clock())
                    outs = self.lease.drop_session(s.id, self.clock())
                self._ticked(ticked)
                for o in outs:
                    self._lease_audit(c, f"lease release ({why})", o)

    def user_admin(self, c: Caller, what: str, fn: Callable[[], Any], *, end_sessions_of: str | None = None,
                   before: Any = None, after: Any = None) -> Any:
        """Run a user-administration change, audited; a UserError is a 422 naming the field."""
        try:
            out = fn()
        except UserError as e:
            self.record(c, what, "refused", str(e), before=before)
            raise Refused(Refusal(422, "user", str(e))) from None
        if end_sessions_of is not None:
            self._end_sessions(c, self.sessions.drop_user(end_sessions_of), what)
        self.record(c, what, "accepted", before=before, after=after)
        return out
