"""The pilot lease: one pilot at a time (docs/security.md), a pure state machine.

A client (a session and the page's client id) requests the lease: granted at once when nobody
holds it (or it holds it already); otherwise the holder is asked and the request lapses after
``request_s`` without an answer. The holder accepts (the lease moves) or refuses (it stays); an
admin may force a takeover; the holder may release. The holder renews it by heartbeats; a lease
not renewed for ``lease_s`` expires (the caller then makes the robot safe). Every grant gets a new
lease id: the controller binds its armed state to the id's pilot stream.

Every method takes ``now`` (a monotonic clock, s) and ``wall`` (the wall clock, s, only shown).
Only :meth:`tick` expires and lapses, and says so: the caller (``server.security``) ticks before
every operation, so that no expiry goes unreported (each one disarms the robot and is audited).
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, replace

__all__ = ["Holder", "Request", "LeaseState", "Outcome"]


@dataclass(frozen=True)
class Holder:
    user: str
    role: str
    session: str
    client: str
    lease: str
    since_wall: float
    renewed: float


@dataclass(frozen=True)
class Request:
    user: str
    role: str
    session: str
    client: str
    wall: float
    at: float


@dataclass(frozen=True)
class Outcome:
    """What a lease operation did: ``kind`` (granted, pending, accepted, refused, forced,
    released, renewed, expired, lapsed, denied), the holders before and after, and why."""

    kind: str
    before: Holder | None
    after: Holder | None
    text: str = ""
    request: Request | None = None

    @property
    def ok(self) -> bool:
        return self.kind not in ("denied",)


def _new_id() -> str:
    return secrets.token_hex(8)


class LeaseState:
    def __init__(self, lease_s: float = 3.0, request_s: float = 15.0):
        if lease_s <= 0 or request_s <= 0:
            raise ValueError("LeaseState: lease_s and request_s must be > 0")
        self.lease_s = float(lease_s)
        self.request_s = float(request_s)
        self.holder: Holder | None = None
        self.request: Request | None = None

    # -- queries -------------------------------------------------------------------------------

    def holds(self, session: str, client: str | None, now: float) -> bool:
        h = self.holder
        return (h is not None and h.session == session and h.client == client
                and now - h.renewed <= self.lease_s)

    def expires_in(self, now: float) -> float:
        h = self.holder
        return 0.0 if h is None else max(0.0, self.lease_s - (now - h.renewed))

    def view(self, now: float) -> dict:
        """``{"pilot": P | None, "request": R | None}`` as the API shows them."""
        h, r = self.holder, self.request
        pilot = None if h is None else {
            "user": h.user, "role": h.role, "client": h.client, "lease": h.lease,
            "since_wall": h.since_wall, "expires_in_s": round(self.expires_in(now), 3)}
        req = None if r is None else {
            "user": r.user, "client": r.client, "wall": r.wall,
            "expires_in_s": round(max(0.0, self.request_s - (now - r.at)), 3)}
        return {"pilot": pilot, "request": req}

    # -- operations ----------------------------------------------------------------------------

    def _grant(self, user: str, role: str, session: str, client: str, now: float, wall: float) -> Holder:
        self.holder = Holder(user, role, session, client, _new_id(), wall, now)
        self.request = None
        return self.holder

    def ask(self, user: str, role: str, session: str, client: str, now: float, wall: float) -> Outcome:
        """Request the lease."""
        h = self.holder
        if h is None:
            return Outcome("granted", None, self._grant(user, role, session, client, now, wall), "lease granted")
        if h.session == session and h.client == client:
            self.holder = replace(h, renewed=now)
            return Outcome("granted", h, self.holder, "already yours")
        self.request = Request(user, role, session, client, wall, now)
        return Outcome("pending", h, h, f"asked {h.user}", self.request)

    def answer(self, session: str, client: str | None, accept: bool, now: float, wall: float) -> Outcome:
        """The holder's answer to the pending request."""
        h, r = self.holder, self.request
        if h is None or h.session != session or h.client != client:
            return Outcome("denied", h, h, "only the pilot answers a takeover request")
        if r is None:
            return Outcome("denied", h, h, "no takeover request is pending")
        if not accept:
            self.request = None
            return Outcome("refused", h, h, f"{h.user} keeps the lease; {r.user} refused", r)
        new = self._grant(r.user, r.role, r.session, r.client, now, wall)
        return Outcome("accepted", h, new, f"{h.user} handed the lease to {r.user}", r)

    def force(self, user: str, role: str, session: str, client: str, now: float, wall: float) -> Outcome:
        """An admin's takeover, at once."""
        h = self.holder
        new = self._grant(user, role, session, client, now, wall)
        return Outcome("forced", h, new, f"{user} took the lease" + (f" from {h.user}" if h else ""))

    def release(self, session: str, client: str | None, now: float) -> Outcome:
        h = self.holder
        if h is None or h.session != session or h.client != client:
            return Outcome("denied", h, h, "only the pilot releases the lease")
        self.holder = None
        self.request = None
        return Outcome("released", h, None, f"{h.user} released the lease")

    def heartbeat(self, session: str, client: str | None, now: float) -> Outcome:
        h = self.holder
        if h is None or h.session != session or h.client != client:
            return Outcome("denied", h, h, "this client does not hold the lease")
        if now - h.renewed > self.lease_s:  # expired, not yet ticked: no resurrection
            return Outcome("denied", h, h, "the lease expired")
        self.holder = replace(h, renewed=now)
        return Outcome("renewed", h, self.holder)

    def drop_session(self, session: str, now: float) -> list[Outcome]:
        """A session ended (logout, user removed): its lease and request go."""
        out = []
        if self.request is not None and self.request.session == session:
            self.request = None
        h = self.holder
        if h is not None and h.session == session:
            self.holder = None
            out.append(Outcome("released", h, None, f"{h.user} logged out"))
        return out

    def tick(self, now: float) -> list[Outcome]:
        """Expire a silent holder and lapse an unanswered request; what happened."""
        out = []
        h = self.holder
        if h is not None and now - h.renewed > self.lease_s:
            self.holder = None
            out.append(Outcome("expired", h, None, f"lease of {h.user} expired: no heartbeat for "
                                                   f"{now - h.renewed:.1f} s (limit {self.lease_s:g} s)"))
        r = self.request
        if r is not None and (now - r.at > self.request_s or self.holder is None):
            self.request = None
            if now - r.at > self.request_s:
                out.append(Outcome("lapsed", self.holder, self.holder,
                                   f"takeover request of {r.user} lapsed: no answer in {self.request_s:g} s", r))
        return out
