"""What every router of the console shares: the application's context and the FastAPI
dependencies that guard its routes (roles, command hygiene, the pilot lease).

Who may do what is the security layer's (``server.security``, docs/security.md). The ASGI gate
(``server.app``) has already identified the caller (``scope["uvms.caller"]``) and refused what
needs no route to refuse (no session, a foreign Origin, a missing CSRF token, a viewer's POST).
Inside a route, the dependencies here ask the rest:

- :class:`Command` (``Depends(Command("lease request", lease=False))``) and the routes' own
  ``@guard`` dependencies (whose ``what`` depends on the request, such as ``op estop``): the
  role, ``X-Client-Id``/``X-Seq``/``X-Sent-Ms`` (``server.hygiene``), the rate and the lease,
  through ``Security.command``; the route gets a :class:`Commander` (caller and lease id);
- :class:`SessionRoute`: the session routes (login, logout, password), whose checks are the
  security layer's own (throttle, password, audit);
- :class:`AdminRead`: a GET for admins only (users, audit), the refusal audited.

Every POST, PUT, PATCH and DELETE route must depend on one of them: :func:`check_guarded`
refuses to build an application with a state-changing route that does not (a forgotten check
must not be served; tests/server/test_server_security_units.py).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Callable

import fastapi.routing
from fastapi import Depends, FastAPI, Request
from fastapi.dependencies.models import Dependant
from starlette.requests import HTTPConnection

from ..fanout import Fanout
from ..hygiene import Refusal
from ..node import ConsoleBus
from ..security import Caller, Refused, Security

__all__ = ["Ctx", "CtxDep", "get_ctx", "caller", "view_key", "Commander", "Command", "guard", "run_command",
           "SessionRoute", "AdminRead", "is_guard", "check_guarded", "login_refusal"]


@dataclass
class Ctx:
    """One console application's parts (``app.state.ctx``)."""

    console: ConsoleBus
    security: Security
    fanout: Fanout
    scene: Any = None
    recorder: Any = None
    recordings_dir: Path | None = None
    viser_port: int | None = None
    #: the Rerun web viewer's files (server/review.py ``ViewerAssets``; None: no recordings)
    review: Any = None
    #: signed links to one recording each, for the viewer's cookie-less fetch (``RecordingLinks``)
    review_links: Any = None
    frame_hz: float = 50.0
    #: frames produced so far (``/api/status`` ``frames``)
    frames: int = 0
    #: the last event id already sent in a frame
    last_event: int = 0


def get_ctx(conn: HTTPConnection) -> Ctx:
    return conn.app.state.ctx


CtxDep = Annotated[Ctx, Depends(get_ctx)]


def caller(conn: HTTPConnection) -> Caller:
    """Who is asking (put there by the gate)."""
    return conn.scope["uvms.caller"]


def view_key(conn: HTTPConnection) -> str:
    """Whose 3D view a request or a websocket is: a digest of its login session (the session id
    itself is a credential and is kept out of every table but the session store's)."""
    sess = caller(conn).session
    return hashlib.sha256(sess.id.encode()).hexdigest()[:24] if sess is not None else ""


def login_refusal() -> Refusal:
    return Refusal(401, "login", "log in first (no valid session)")


@dataclass(frozen=True)
class Commander:
    """The caller of a command that passed its checks, and their lease id ("" when they hold none)."""

    caller: Caller
    lease: str


def run_command(request: Request, what: str, *, role: str = "operator", lease: bool = True,
                rate: bool = True) -> Commander:
    """Check command ``what`` of this request (``Security.command``; raises Refused, audited)."""
    c = caller(request)
    sec: Security = request.app.state.ctx.security
    return Commander(c, sec.command(c, {k.lower(): v for k, v in request.headers.items()}, what, role=role,
                                    lease=lease, rate=rate))


def guard(fn: Callable) -> Callable:
    """Mark a dependency as the security check of the routes that depend on it (it must call
    :func:`run_command` or otherwise refuse)."""
    fn.__uvms_guard__ = True
    return fn


class Command:
    """Dependency: command ``what`` by a caller of at least ``role``, with the command hygiene,
    the rate limit (``rate``) and the pilot lease (``lease``)."""

    __uvms_guard__ = True

    def __init__(self, what: str, *, role: str = "operator", lease: bool = True, rate: bool = True):
        self.what, self.role, self.lease, self.rate = what, role, lease, rate

    def __call__(self, request: Request) -> Commander:
        return run_command(request, self.what, role=self.role, lease=self.lease, rate=self.rate)

    def __repr__(self) -> str:
        return f"Command({self.what!r}, role={self.role!r}, lease={self.lease}, rate={self.rate})"


class SessionRoute:
    """Dependency of the session routes (login, logout, password): their checks are the
    security layer's own; ``required``: the route needs a session (else 401)."""

    __uvms_guard__ = True

    def __init__(self, *, required: bool = True):
        self.required = required

    def __call__(self, request: Request) -> Caller:
        c = caller(request)
        if self.required and c.session is None:  # the gate saw to it; a route outside it must not pass
            raise Refused(login_refusal())
        return c


class AdminRead:
    """Dependency of an admin-only read ``what``: other roles are refused (403, audited)."""

    def __init__(self, what: str):
        self.what = what

    def __call__(self, request: Request) -> Caller:
        c = caller(request)
        if c.role != "admin":
            sec: Security = request.app.state.ctx.security
            sec.record(c, self.what, "refused", f"role: {self.what} needs role admin (you are {c.role})")
            raise Refused(Refusal(403, "role", f"{self.what}: needs role admin (you are {c.role})"))
        return c


def is_guard(call: Any) -> bool:
    return bool(getattr(call, "__uvms_guard__", False))


def _guarded(dep: Dependant) -> bool:
    return any(is_guard(d.call) or _guarded(d) for d in dep.dependencies)


def _api_routes(app: FastAPI):
    """(path, methods, dependant) of every API route, routers included (FastAPI >= 0.16x keeps
    included routers as such in ``app.routes``: ``iter_route_contexts`` walks them)."""
    walk = getattr(fastapi.routing, "iter_route_contexts", None)
    for r in (walk(app.routes) if walk is not None else app.routes):
        dep = getattr(r, "dependant", None)
        methods = getattr(r, "methods", None)
        if isinstance(dep, Dependant) and methods:
            yield r.path, set(methods), dep


def check_guarded(app: FastAPI) -> None:
    """Raise RuntimeError naming a state-changing route that depends on no guard (module
    docstring): such a route forgot its security check and must not be served."""
    for path, methods, dep in _api_routes(app):
        if methods & {"POST", "DELETE", "PUT", "PATCH"} and not _guarded(dep):
            raise RuntimeError(f"route {sorted(methods)} {path} changes state without the security check")
