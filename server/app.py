"""The console's web application (FastAPI, served by uvicorn): ``create_app(console, ...)``.

- ``/`` serves ``web/`` (plain HTML/CSS/JS, no build step);
- ``/api/...``: the REST API (OpenAPI at ``/api/openapi.json``, documentation at ``/api/docs``);
- ``/ws/telemetry``: the telemetry websocket, one bounded drop-oldest queue per client
  (``server.fanout``), frames at ``frame_hz`` carrying every controller sample since the previous
  frame with its source time;
- ``/viser/``: the 3D view, viser's own server bound to 127.0.0.1 and reverse-proxied here (HTTP
  and websocket, ``server.proxy``), so that one address serves everything.

Who may do what is the security layer's (``server.security``, docs/security.md): an ASGI gate
in front of every route (a session for ``/api/*``, ``/ws/*`` and ``/viser*``; the Origin and the
CSRF token of every POST/DELETE; websockets refused before they are accepted; viewers command
nothing), then inside each command's route its role, sequence number, time, rate and the pilot
lease. Identity comes from the session: a body's ``by`` is ignored. Every command, accepted or
refused, is audited.

Every command goes through the controller's own checks: parameters through its ``params``
queryable (a refusal is a 422 with its reasons and changes nothing), ops and references through
its audit/reference verdicts, reported in the answer.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import json
import logging
import time
from pathlib import Path
from typing import Any, Literal, Union

import msgspec
import numpy as np
from fastapi import FastAPI, HTTPException, Request, Response, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field
from starlette.requests import HTTPConnection

from uvms.bus.messages import ForceReference, OrientationReference, PathReference

from . import recorder as recorder_mod
from .description import ConsoleDescription, param_meta
from .fanout import Fanout
from .hygiene import Refusal
from .node import CHANNELS, ConsoleBus
from .paths import path_at, sample_path, target_at
from .security import COOKIE, Caller, Refused, Security

__all__ = ["create_app", "check_guarded", "WEB_DIR"]

log = logging.getLogger("uvms.server")

WEB_DIR = Path(__file__).resolve().parents[1] / "web"


# ----------------------------------------------------------------------------------------------
# request / response models (they document the API in OpenAPI)


class OpsBody(BaseModel):
    """An operator command."""

    op: Literal["arm", "disarm", "estop", "reset", "pause", "resume"] = Field(
        description="arm | disarm | estop (latched until reset) | reset | pause | resume (the simulator)")
    by: str = Field("operator", max_length=64, description="ignored: the session's user is who asks")


class OpsAnswer(BaseModel):
    op: str
    accepted: bool | None = Field(description="the controller's verdict; null when it gave none in time "
                                              "(pause/resume are the simulator's)")
    text: str


class ParamsBody(BaseModel):
    """A parameter change, applied all or nothing by the controller."""

    changes: dict[str, Union[float, list[float], str]] = Field(
        description="dotted scenario path -> value, e.g. {\"performance.force.rho_inf\": 0.4}")
    by: str = Field("operator", max_length=64, description="ignored: the session's user is who asks")


class ParamsAnswer(BaseModel):
    accepted: bool
    reasons: list[str] = []
    params: dict[str, Any]
    meta: dict[str, dict] = Field(default_factory=dict, description="unit, guide range and meaning per key")


class ReferenceBody(BaseModel):
    """A new reference, as the bus Reference's fields (docs/scenario.md [reference.*])."""

    path: dict[str, Any] = Field(description="{type: sine|line|waypoints, ...}, e.g. {\"type\": \"waypoints\", "
                                             "\"points_m\": [[0, 0], [0.03, 0]], \"speed_mps\": 0.02}")
    force: dict[str, Any] | None = Field(None, description="{type: constant|sine|step, value_N, ...}; "
                                                           "default: the current force reference")
    orientation: dict[str, Any] | None = Field(None, description="{rpy_rad: [r, p, y]}; default: current")
    from_tool: bool = Field(False, description="start at the tool's position when the request arrives: "
                                               "prepended to points_m (waypoints), as start_m (line), or "
                                               "center_m = tool - radius_m (cos, sin)(phase_rad) (circle)")
    by: str = Field("operator", max_length=64, description="ignored: the session's user is who asks")


class ReferenceAnswer(BaseModel):
    accepted: bool | None
    text: str
    reference: dict[str, Any]


class PreviewAnswer(BaseModel):
    feasible: bool
    reasons: list[str]
    duration_s: float
    t_s: list[float]
    points_m: list[list[float]]


class LoginBody(BaseModel):
    username: str = Field(max_length=64)
    password: str = Field(max_length=256)


class SessionAnswer(BaseModel):
    user: str
    role: str
    csrf: str = Field(description="send it as X-CSRF-Token on every POST/DELETE")
    must_change_password: bool
    server_ms: int = Field(description="the server's wall clock, ms: X-Sent-Ms is compared with it")
    holder: bool | None = Field(None, description="the asking X-Client-Id holds the pilot lease")


class PasswordBody(BaseModel):
    old: str = Field(max_length=256)
    new: str = Field(max_length=256)


class AnswerBody(BaseModel):
    accept: bool = Field(description="hand the pilot lease to the asking operator (true) or keep it")


class UserAddBody(BaseModel):
    name: str = Field(max_length=64)
    role: Literal["viewer", "operator", "admin"]
    password: str | None = Field(None, max_length=256,
                                 description="none: a generated one-time password is returned")


class UserChangeBody(BaseModel):
    role: Literal["viewer", "operator", "admin"] | None = None
    reset_password: bool = Field(False, description="replace the password with a generated one-time "
                                                    "password (returned); the user's sessions end")


# ----------------------------------------------------------------------------------------------


def _specs(console: ConsoleBus, body: ReferenceBody):
    """(force, path, orientation) specs of a body, validated by the bus contract (ValueError)."""
    spec = dict(body.path)
    if body.from_tool:
        tr = console.truth
        if tr is None:
            raise ValueError("from_tool: no tool position from the plant yet")
        here = [float(tr.p_world_tool_m[1]), float(tr.p_world_tool_m[2])]
        if spec.get("type") == "waypoints":
            spec["points_m"] = [here] + list(spec.get("points_m") or [])
        elif spec.get("type") == "line":
            spec["start_m"] = here
        elif spec.get("type") == "circle":
            # the circle passes through the tool at its start angle: centre = tool - r (cos, sin)
            r, ph = spec.get("radius_m", 0.03), spec.get("phase_rad", 0.0)
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (r, ph)):
                raise ValueError("from_tool: radius_m and phase_rad must be numbers")
            spec["center_m"] = [here[0] - r * float(np.cos(ph)), here[1] - r * float(np.sin(ph))]
        else:
            raise ValueError("from_tool: only for waypoints, line and circle paths")
    try:
        path = msgspec.convert(spec, PathReference)
        force = (msgspec.convert(body.force, ForceReference) if body.force is not None
                 else console.reference.force)
        orient = (msgspec.convert(body.orientation, OrientationReference) if body.orientation is not None
                  else console.reference.orientation)
    except (msgspec.ValidationError, ValueError, TypeError) as e:
        raise ValueError(str(e)) from None
    return force, path, orient


def _panel_problems(desc: ConsoleDescription, pts: np.ndarray) -> list[str]:
    p = desc.panel
    (cy, cz), (sy, sz) = p.center_yz_m, p.size_m
    out = []
    if pts.size and (np.any(np.abs(pts[:, 0] - cy) > sy / 2) or np.any(np.abs(pts[:, 1] - cz) > sz / 2)):
        out.append(f"path leaves the panel (y in [{cy - sy / 2:g}, {cy + sy / 2:g}] m, "
                   f"z in [{cz - sz / 2:g}, {cz + sz / 2:g}] m)")
    return out


def _preview(console: ConsoleBus, force, path) -> dict:
    t, pts = sample_path(path, 240)
    reasons = _panel_problems(console.desc, pts)
    d = console.desc
    if not d.force_min_N <= force.value_N <= d.force_max_N:
        reasons.append(f"force.value_N {force.value_N:g} N outside [f_min, f_max] = "
                       f"[{d.force_min_N:g}, {d.force_max_N:g}] N")
    tr = console.truth
    tel = console.telemetry
    if tr is not None and tel is not None and tel.controller_state in ("armed", "breach-safe"):
        # the (armed) controller refuses a reference whose first point puts the error outside its
        # envelope now; say so before sending (the controller stays the authority)
        p0 = path_at(path, 0.0)
        for i, c in ((0, "y"), (1, "z")):
            e = tr.p_world_tool_m[1 + i] - p0[i]
            lo, hi = tel.lo[1 + i], tel.hi[1 + i]
            if not lo < e < hi:
                reasons.append(f"start point: e_{c} would be {e * 1e3:+.1f} mm, outside its envelope "
                               f"({lo * 1e3:.1f}, {hi * 1e3:.1f}) mm now; start the path at the tool")
    return {"feasible": not reasons, "reasons": reasons, "duration_s": float(t[-1]),
            "t_s": t.tolist(), "points_m": pts.tolist()}


def _refusal_response(e: Refused) -> JSONResponse:
    r = e.refusal
    headers = {"Retry-After": str(max(1, int(np.ceil(r.retry_after_s))))} if r.retry_after_s else None
    return JSONResponse(status_code=r.status, content={"detail": {"code": r.code, "reasons": [r.reason]}},
                        headers=headers)


def _host(conn: HTTPConnection) -> str:
    return conn.headers.get("host", "")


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
        conn = HTTPConnection(scope)
        ip = scope.get("client")[0] if scope.get("client") else ""
        c = self.sec.caller(conn.cookies.get(COOKIE), ip, conn.headers.get("x-client-id", "")[:64])
        scope["uvms.caller"] = c
        headers = {k.lower(): v for k, v in conn.headers.items()}
        try:
            if scope["type"] == "http":
                self.sec.gate_http(scope["method"], scope["path"], c, headers, scope.get("scheme", "http"),
                                   _host(conn))
            else:  # every websocket, whatever its path
                self.sec.gate_ws(scope["path"], c, headers, scope.get("scheme", "ws"), _host(conn))
        except Refused as e:
            if scope["type"] == "http":
                return await _refusal_response(e)(scope, receive, send)
            await receive()  # websocket.connect
            return await send({"type": "websocket.close", "code": 1008, "reason": e.refusal.code})
        return await self.app(scope, receive, send)


def _caller(conn: HTTPConnection) -> Caller:
    return conn.scope["uvms.caller"]


def view_key(conn: HTTPConnection) -> str:
    """Whose 3D view a request or a websocket is: a digest of its login session (the session id
    itself is a credential and is kept out of every table but the session store's)."""
    sess = _caller(conn).session
    return hashlib.sha256(sess.id.encode()).hexdigest()[:24] if sess is not None else ""


def _guarded(fn):
    """Mark a state-changing route whose handler asks ``Security.command`` (or is one of the
    session routes): create_app refuses to build an app with an unmarked POST/DELETE route."""
    fn.__uvms_guarded__ = True
    return fn


def create_app(console: ConsoleBus, security: Security, *, recordings_dir: Path | None = None,
               viser_port: int | None = None, frame_hz: float = 50.0, web_dir: Path = WEB_DIR,
               queue_frames: int = 8, scene=None, recorder=None) -> FastAPI:
    """The FastAPI application of one console (``console``: its bus edge; ``security``: who may
    do what, see server.security)."""
    sec = security
    fanout = Fanout(maxsize=queue_frames)
    desc = console.desc
    state: dict[str, Any] = {"frames": 0, "last_event": console.last_event_id(), "t0": time.time()}

    async def produce() -> None:
        period = 1.0 / frame_hz
        enc = msgspec.json.Encoder()
        next_t = time.monotonic()
        k = 0
        while True:
            next_t += period
            try:
                samples = console.take_samples()
                frame: dict[str, Any] = {"type": "frame", "k": k, "wall": time.time(),
                                         "t_s": console.sim_time(), "samples": samples}
                tr = console.truth
                if tr is not None:
                    frame["tool"] = tr.p_world_tool_m
                    frame["current"] = tr.current_world_mps
                    frame["u"] = tr.u_thrust_N
                yz, fd = target_at(console.reference, console.sim_time())
                frame["target"] = [float(yz[0]), float(yz[1])]
                evs = console.events_since(state["last_event"])
                if evs:
                    state["last_event"] = evs[-1]["id"]
                    frame["events"] = evs
                if k % 5 == 0:
                    st = console.status()
                    st["links"]["ws_clients"] = len(fanout.clients)
                    lv = sec.lease_view()
                    st["pilot"], st["lease_request"] = lv["pilot"], lv["request"]
                    frame["status"] = st
                text = enc.encode(frame).decode()
                if scene is None:
                    fanout.publish(text)
                else:  # each session's own picks ride on its copy of the frame
                    own: dict[str, str] = {}

                    def with_picks(c, text=text, own=own) -> str:
                        if c.session not in own:
                            seq, pts = scene.picks_for(c.session)
                            picked = enc.encode({"seq": seq, "points": pts}).decode()
                            own[c.session] = f'{text[:-1]},"picked":{picked}}}'
                        return own[c.session]

                    fanout.publish(text, with_picks)
                state["frames"] = k = k + 1
            except Exception:  # the producer must live on
                log.exception("frame producer failed")
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > 1.0:
                next_t = time.monotonic()  # do not try to catch up a backlog

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        task = asyncio.create_task(produce())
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
    app.state.console = console
    app.state.fanout = fanout
    app.state.scene = scene
    app.state.security = sec

    @app.exception_handler(Refused)
    async def on_refused(request: Request, e: Refused) -> JSONResponse:
        return _refusal_response(e)

    def command(request: Request, what: str, **kw) -> tuple[Caller, str]:
        """The caller of a command route and its lease id (Security.command; raises Refused)."""
        c = _caller(request)
        return c, sec.command(c, {k.lower(): v for k, v in request.headers.items()}, what, **kw)

    def controller_state() -> str | None:
        tel = console.telemetry
        return tel.controller_state if tel is not None else None

    # -- sessions -------------------------------------------------------------------------------

    def _set_cookie(response: Response, sid: str) -> None:
        response.set_cookie(COOKIE, sid, httponly=True, samesite="strict", path="/", secure=sec.secure_cookies)

    @app.post("/api/login", response_model=SessionAnswer, summary="Log in: a session cookie and its CSRF token",
              responses={401: {"description": "wrong user name or password"},
                         429: {"description": "throttled after repeated failures (Retry-After)"}})
    @_guarded
    def login(body: LoginBody, request: Request, response: Response) -> dict:
        c = _caller(request)
        s, out = sec.login(body.username, body.password, c.ip, c.client)
        _set_cookie(response, s.id)
        return out

    @app.get("/api/session", response_model=SessionAnswer, summary="The current session (401 without one)")
    def get_session(request: Request) -> dict:
        c = _caller(request)
        if c.session is None:
            raise Refused(_login_refusal())
        return sec.session_body(c)

    @app.post("/api/logout", summary="End this session")
    @_guarded
    def logout(request: Request, response: Response) -> dict:
        sec.logout(_caller(request))
        response.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict", secure=sec.secure_cookies)
        return {"logged_out": True}

    @app.post("/api/password", response_model=SessionAnswer, summary="Change your password")
    @_guarded
    def post_password(body: PasswordBody, request: Request) -> dict:
        return sec.change_password(_caller(request), body.old, body.new)

    # -- the pilot lease --------------------------------------------------------------------------

    @app.get("/api/lease", summary="Who holds the pilot lease, and a pending takeover request")
    def get_lease() -> dict:
        return sec.lease_view()

    @app.post("/api/lease/request", summary="Request the pilot lease (202: the holder is asked)")
    @_guarded
    def lease_request(request: Request):
        c, _ = command(request, "lease request", lease=False)
        code, body = sec.lease_request(c)
        return JSONResponse(status_code=code, content=body)

    @app.post("/api/lease/answer", summary="The pilot answers a takeover request")
    @_guarded
    def lease_answer(body: AnswerBody, request: Request) -> dict:
        c, _ = command(request, "lease answer", lease=False)
        return sec.lease_answer(c, body.accept)

    @app.post("/api/lease/force", summary="Take the lease at once (admin); the controller's state is kept")
    @_guarded
    def lease_force(request: Request) -> dict:
        c, _ = command(request, "lease force", role="admin", lease=False)
        return sec.lease_force(c)

    @app.post("/api/lease/release", summary="Release the lease (an armed controller is disarmed first)")
    @_guarded
    def lease_release(request: Request) -> dict:
        c, _ = command(request, "lease release", lease=False)
        return sec.lease_release(c)

    @app.post("/api/lease/heartbeat", summary="Renew the lease of this client")
    @_guarded
    def lease_heartbeat(request: Request) -> dict:
        c, _ = command(request, "lease heartbeat", lease=True)
        sec.heartbeat(c)
        return {"renewed": True, **sec.lease_view()}

    # -- users and the audit log (admin) ------------------------------------------------------

    def admin_only(request: Request, what: str) -> Caller:
        c = _caller(request)
        if c.role != "admin":
            sec.record(c, what, "refused", f"role: {what} needs role admin (you are {c.role})")
            raise Refused(_role_refusal(what, c.role))
        return c

    @app.get("/api/users", summary="Users and their roles (admin)")
    def get_users(request: Request) -> dict:
        admin_only(request, "users list")
        return {"users": sec.users.list()}

    @app.post("/api/users", summary="Add a user (admin); a generated one-time password is returned")
    @_guarded
    def add_user(body: UserAddBody, request: Request) -> dict:
        c, _ = command(request, f"user add {body.name}", role="admin", lease=False)
        pw = sec.user_admin(c, f"user add {body.name}", lambda: sec.users.add(body.name, body.role, body.password),
                            after={"name": body.name, "role": body.role})
        out = {"name": body.name, "role": body.role, "must_change": body.password is None}
        if body.password is None:
            out["password"] = pw
        return out

    @app.post("/api/users/{name}", summary="Change a user's role or reset their password (admin)")
    @_guarded
    def change_user(name: str, body: UserChangeBody, request: Request) -> dict:
        what = f"user change {name}"
        c, _ = command(request, what, role="admin", lease=False)
        before = sec.users.get(name)
        if body.role is None and not body.reset_password:
            sec.record(c, what, "refused", "role or reset_password: name at least one change")
            raise HTTPException(422, {"reasons": ["role or reset_password: name at least one change"]})
        out: dict[str, Any] = {"name": name}
        if body.role is not None:
            sec.user_admin(c, f"user role {name}", lambda: sec.users.set_role(name, body.role),
                           end_sessions_of=name, before=before and before["role"], after=body.role)
            out["role"] = body.role
        if body.reset_password:
            out["password"] = sec.user_admin(c, f"user password reset {name}",
                                             lambda: sec.users.set_password(name, None), end_sessions_of=name)
            out["must_change"] = True
        return out

    @app.delete("/api/users/{name}", summary="Remove a user (admin); their sessions end")
    @_guarded
    def delete_user(name: str, request: Request) -> dict:
        what = f"user remove {name}"
        c, _ = command(request, what, role="admin", lease=False)
        before = sec.users.get(name)
        sec.user_admin(c, what, lambda: sec.users.remove(name), end_sessions_of=name, before=before)
        return {"removed": name}

    @app.get("/api/audit", summary="The audit log (admin): entries after id `after`, at most `limit`")
    def get_audit(request: Request, after: int = 0, limit: int = 200) -> dict:
        admin_only(request, "audit read")
        return {"entries": sec.audit.entries(max(0, after), min(max(limit, 1), 1000))}

    # -- status and description ---------------------------------------------------------------

    @app.get("/api/status", summary="Link states, controller state, loop rate, alarms")
    def get_status() -> dict:
        st = console.status()
        st["links"]["browser_server"] = "up"  # this very request came through
        st["links"]["ws_clients"] = len(fanout.clients)
        st["clients"] = fanout.info()
        st["frames"] = state["frames"]
        st["frame_hz"] = frame_hz
        st["recording"] = recorder.current_info() if recorder is not None else None
        lv = sec.lease_view()
        st["pilot"], st["lease_request"] = lv["pilot"], lv["request"]
        return st

    @app.get("/api/description", summary="The robot as the console draws it (arm, hull, panel, limits)")
    def get_description() -> dict:
        d = msgspec.to_builtins(desc)
        d["channels"] = list(CHANNELS)
        d["reference_now"] = msgspec.to_builtins(console.reference)
        d["frame_hz"] = frame_hz
        d["viser"] = viser_port is not None
        return d

    @app.get("/api/events", summary="Recent events (alarms, watchdogs, audit, operator commands)")
    def get_events(after: int = 0, limit: int = 200) -> list[dict]:
        return console.events_since(after, min(max(limit, 1), 500))

    # -- parameters ---------------------------------------------------------------------------------

    def _params_answer(reply) -> dict:
        return {"accepted": reply.accepted, "reasons": list(reply.reasons), "params": dict(reply.params),
                "meta": {k: param_meta(k) for k in reply.params}}

    @app.get("/api/params", response_model=ParamsAnswer, summary="The controller's live parameters")
    def get_params() -> dict:
        try:
            reply = console.params(None)
        except TimeoutError as e:
            raise HTTPException(503, f"no controller answers: {e}") from None
        except Exception as e:
            raise HTTPException(502, f"params query failed: {e}") from None
        return _params_answer(reply)

    @app.post("/api/params", response_model=ParamsAnswer,
              responses={422: {"description": "refused: the reasons, nothing changed"}},
              summary="Change parameters (all or nothing; validated by the controller)")
    @_guarded
    def post_params(body: ParamsBody, request: Request):
        c, _ = command(request, "params set")
        changes = dict(body.changes)
        if not changes:
            sec.record(c, "params set", "refused", "changes: name at least one parameter")
            raise HTTPException(422, {"reasons": ["changes: name at least one parameter"]})
        try:
            now = console.params(None).params
            before = {k: now.get(k) for k in changes}
        except Exception:  # the set below says why when the controller is gone
            before = None
        try:
            reply = console.params(changes, by=c.name)
        except TimeoutError as e:
            sec.record(c, "params set", "refused", f"no controller answers: {e}", before=before, after=changes)
            raise HTTPException(503, f"no controller answers: {e}") from None
        except ValueError as e:  # the bus contract refused the request itself
            sec.record(c, "params set", "refused", str(e), before=before, after=changes)
            raise HTTPException(422, {"reasons": [str(e)], "params": {}}) from None
        ans = _params_answer(reply)
        sec.record(c, "params set", "accepted" if reply.accepted else "refused", "; ".join(reply.reasons),
                   before=before, after={k: reply.params.get(k) for k in changes} if reply.accepted else changes)
        if not reply.accepted:
            return JSONResponse(status_code=422, content={"detail": ans})
        return ans

    # -- references ----------------------------------------------------------------------------------

    @app.get("/api/reference", summary="The reference in force and its sampled path")
    def get_reference() -> dict:
        ref = console.reference
        t, pts = sample_path(ref.path, 240)
        return {"reference": msgspec.to_builtins(ref), "t_s": t.tolist(), "points_m": pts.tolist()}

    @app.post("/api/reference/preview", response_model=PreviewAnswer,
              summary="Sample a trajectory and check it before sending it")
    @_guarded
    def post_preview(body: ReferenceBody, request: Request) -> dict:
        command(request, "reference preview", lease=False)
        try:
            force, path, _ = _specs(console, body)
        except ValueError as e:
            raise HTTPException(422, {"reasons": [str(e)]}) from None
        pre = _preview(console, force, path)
        if scene is not None:
            scene.set_preview(pre["points_m"], view_key(request))
        return pre

    @app.post("/api/reference", response_model=ReferenceAnswer,
              responses={422: {"description": "invalid, infeasible, or refused by the controller"}},
              summary="Send a new reference (path, force, orientation), starting now")
    @_guarded
    def post_reference(body: ReferenceBody, request: Request):
        c, _ = command(request, "reference")
        before = msgspec.to_builtins(console.reference)
        asked = body.model_dump(exclude={"by"})
        try:
            force, path, orient = _specs(console, body)
        except ValueError as e:
            sec.record(c, "reference", "refused", str(e), before=before, after=asked)
            raise HTTPException(422, {"reasons": [str(e)]}) from None
        pre = _preview(console, force, path)
        if not pre["feasible"]:
            sec.record(c, "reference", "refused", "; ".join(pre["reasons"]), before=before, after=asked)
            raise HTTPException(422, {"reasons": pre["reasons"]})
        res = console.send_reference(force, path, orient, by=c.name)
        out = {"accepted": res["accepted"], "text": res["text"],
               "reference": msgspec.to_builtins(res["reference"])}
        sec.record(c, "reference", "refused" if res["accepted"] is False else "accepted", res["text"],
                   before=before, after=out["reference"])
        if res["accepted"] is False:
            return JSONResponse(status_code=422, content={"detail": {"reasons": [res["text"]], **out}})
        if scene is not None and res["accepted"]:
            scene.set_reference(res["reference"])
        return out

    # -- the 3D view's camera -------------------------------------------------------------------------

    @app.post("/api/camera", summary="Move the 3D view's camera to a preset: side | panel | top | tool")
    @_guarded
    def post_camera(preset: Literal["side", "panel", "top", "tool"], request: Request) -> dict:
        command(request, f"camera {preset}", lease=False)
        if scene is None:
            raise HTTPException(404, "no 3D view (--no-3d)")
        return {"preset": preset, "views": scene.set_camera(preset, view_key(request))}

    # -- operations -----------------------------------------------------------------------------------

    @app.post("/api/ops", response_model=OpsAnswer,
              summary="arm / disarm / estop / reset (the controller's) or pause / resume (the simulator's)")
    @_guarded
    def post_ops(body: OpsBody, request: Request) -> dict:
        # e-stop: every operator, lease or not, never rate-limited
        estop = body.op == "estop"
        c, lease_id = command(request, f"op {body.op}", lease=not estop, rate=not estop)
        before = controller_state()
        res = console.send_op(body.op, c.name, lease=lease_id)
        sec.record(c, f"op {body.op}", "refused" if res["accepted"] is False else "accepted", res["text"],
                   before=before, after=controller_state() if res["accepted"] is not None else None)
        return res

    # -- recordings -----------------------------------------------------------------------------------

    @app.get("/api/recordings", summary="Recorded live runs (.rrd): name, size, duration; how to open them")
    def get_recordings() -> dict:
        items = recorder_mod.list_recordings(recordings_dir) if recordings_dir else []
        for it in items:
            it["url"] = f"/api/recordings/{it['name']}"
        return {"directory": str(recordings_dir) if recordings_dir else None, "recordings": items,
                "open_with": ["rerun FILE.rrd  (the native viewer, ships with rerun-sdk: .venv/bin/rerun)",
                              "rerun --serve-web FILE.rrd  (the local web viewer)"]}

    @app.get("/api/recordings/{name}", summary="Download one recording", response_class=FileResponse)
    def get_recording(name: str):
        if recordings_dir is None:
            raise HTTPException(404, "no recordings directory")
        path = recorder_mod.recording_path(recordings_dir, name)
        if path is None:
            raise HTTPException(404, f"no recording {name!r}")
        return FileResponse(path, media_type="application/octet-stream", filename=path.name)

    # -- the telemetry websocket ----------------------------------------------------------------------

    @app.websocket("/ws/telemetry")
    async def ws_telemetry(ws: WebSocket) -> None:
        await ws.accept()  # the gate refused anyone without a session or from another origin
        c = _caller(ws)
        client = fanout.add(ws.query_params.get("name", ""), session=view_key(ws))
        pump = asyncio.create_task(fanout.pump(client, ws.send_text))

        async def read() -> None:
            last_beat = 0.0
            while True:
                msg = await ws.receive()
                if msg["type"] == "websocket.disconnect":
                    return
                text = msg.get("text")
                # a heartbeat every 0.5 s is the page's; more than 10/s is ignored, not processed
                if text and len(text) < 512 and time.monotonic() - last_beat >= 0.1:
                    last_beat = time.monotonic()
                    try:
                        m = json.loads(text)
                    except ValueError:
                        continue
                    if isinstance(m, dict) and m.get("type") == "heartbeat" and isinstance(m.get("client"), str):
                        sec.heartbeat(c, m["client"][:64])

        reader = asyncio.create_task(read())
        try:
            await asyncio.wait({pump, reader}, return_when=asyncio.FIRST_COMPLETED)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            fanout.remove(client)
            for t in (pump, reader):
                t.cancel()
            for t in (pump, reader):
                with contextlib.suppress(BaseException):
                    await t
            with contextlib.suppress(Exception):
                await ws.close()

    # -- the 3D view (viser, reverse-proxied) -------------------------------------------------------

    if viser_port is not None:

        @app.get("/viser", include_in_schema=False)
        async def viser_root() -> RedirectResponse:
            return RedirectResponse("/viser/")

        @app.get("/viser/{path:path}", include_in_schema=False)
        async def viser_http(path: str, request: Request):
            return await request.app.state.proxy.http(path)

        @app.websocket("/viser")
        async def viser_ws(ws: WebSocket) -> None:
            await ws.app.state.proxy.websocket(ws, view_key(ws))

    # -- the web client -------------------------------------------------------------------------------

    if web_dir.is_dir():
        app.mount("/", StaticFiles(directory=str(web_dir), html=True), name="web")
    check_guarded(app)
    app.add_middleware(_Gate, security=sec)
    return app


def check_guarded(app: FastAPI) -> None:
    """Raise RuntimeError naming a state-changing route whose handler is not marked
    ``_guarded``: such a route forgot its security check and must not be served."""
    for route in app.routes:
        if isinstance(route, APIRoute) and route.methods & {"POST", "DELETE", "PUT", "PATCH"}:
            if not getattr(route.endpoint, "__uvms_guarded__", False):
                raise RuntimeError(f"route {sorted(route.methods)} {route.path} changes state without the "
                                   "security check")


def _login_refusal() -> Refusal:
    return Refusal(401, "login", "log in first (no valid session)")


def _role_refusal(what: str, role: str) -> Refusal:
    return Refusal(403, "role", f"{what}: needs role admin (you are {role})")


def jsonable(x: Any) -> Any:  # pragma: no cover - debugging helper
    return json.loads(msgspec.json.encode(x))
