"""Live faults (issue 15 item 1, docs/faults.md "Live faults"): what the simulated plant's
``faults`` queryable has injected, and operators' and admins' requests to inject one now or clear
them. The plant checks each table by the rules of a scenario's ``[[faults]]`` table
(sim/faults.py ``live_fault``); its reasons come back as a 422, each naming the key and the rule.
A controller restart (a process fault) goes to
the supervisor of ``uvms up`` (its ``process_faults`` queryable, uvms/nodes.py), which kills the
controller and starts it again. Every request is audited, accepted or refused. The pilot lease is not needed: the one who
injects faults (an instructor, a test engineer) is often not the one who flies."""

from __future__ import annotations

import json
import logging
from typing import Annotated, Any, Union

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from uvms.bus.codec import BadMessage

from ..node import NoSupervisor
from .deps import Command, Commander, CtxDep

__all__ = ["router", "FaultBody", "FaultsAnswer"]

router = APIRouter(prefix="/api", tags=["faults"])
log = logging.getLogger("uvms.server")

#: the answer when nothing answers the query: the plant's words for the page
NO_SIMULATOR = ("no simulator answers the fault query: faults are injected into the simulated plant "
                "(uvms up, uvms sim), a rig has none; check that the plant runs")


class FaultBody(BaseModel):
    """One fault, as a scenario's ``[[faults]]`` table without ``start_s`` (it starts now)."""

    fault: dict[str, Union[int, float, list[float], str]] = Field(
        description='e.g. {"kind": "thruster-lost", "thruster": "h_fs", "duration_s": 5.0} '
                    "(duration_s 0 or absent: until cleared)")


class FaultsAnswer(BaseModel):
    accepted: bool
    reasons: list[str] = []
    live: list[str] = Field(default_factory=list, description="the faults injected live in this run, oldest first")
    t_plant_s: float = 0.0
    form: dict[str, Any] = Field(default_factory=dict,
                                 description="per kind: its doc and fields (with the choices of this robot)")


def _answer(reply) -> dict:
    return {"accepted": reply.accepted, "reasons": list(reply.reasons), "live": list(reply.live),
            "t_plant_s": reply.t_plant_s, "form": json.loads(reply.form) if reply.form else {}}


@router.get("/faults", response_model=FaultsAnswer, responses={503: {"description": "no simulator answers"}},
            summary="The faults injected live, and the form to inject one")
def get_faults(ctx: CtxDep) -> dict:
    try:
        return _answer(ctx.console.faults("list"))
    except TimeoutError as e:
        raise HTTPException(503, str(e) if "console's link" in str(e) else NO_SIMULATOR) from None
    except Exception as e:  # an unusable answer (the plant's error reply, a bad message): never a bare 500
        log.exception("GET /api/faults")
        raise HTTPException(502, f"the simulator's answer to the fault list was not usable ({type(e).__name__}: "
                                 f"{e}); try again, and if it persists look at the plant's messages") from None


def _ask(ctx, cmd: Commander, what: str, op: str, fault: dict | None):
    sec, c = ctx.security, cmd.caller
    try:
        reply = ctx.console.faults(op, fault, by=c.name)
    except TimeoutError as e:
        why = str(e) if "console's link" in str(e) or isinstance(e, NoSupervisor) else NO_SIMULATOR
        sec.record(c, what, "refused", why, after=fault)
        raise HTTPException(503, why) from None
    except (ValueError, BadMessage) as e:  # the bus contract refused the table itself (a bad key)
        sec.record(c, what, "refused", str(e), after=fault)
        return JSONResponse(status_code=422, content={"detail": {"accepted": False, "reasons": [str(e)], "live": []}})
    except Exception as e:  # never a bare 500: said, logged and audited
        log.exception("%s", what)
        why = f"the answer was not usable ({type(e).__name__}: {e}); try again"
        sec.record(c, what, "refused", why, after=fault)
        raise HTTPException(502, why) from None
    sec.record(c, what, "accepted" if reply.accepted else "refused", "; ".join(reply.reasons), after=fault)
    ans = _answer(reply)
    if not reply.accepted:
        return JSONResponse(status_code=422, content={"detail": ans})
    return ans


@router.post("/faults/inject", response_model=FaultsAnswer,
             responses={422: {"description": "refused: the reasons, nothing injected"},
                        503: {"description": "no simulator answers"}},
             summary="Inject a fault into the simulated plant now (operators and admins; audited)")
def inject_fault(body: FaultBody, ctx: CtxDep,
                 cmd: Annotated[Commander, Depends(Command("fault inject", lease=False))]):
    if "kind" not in body.fault:
        ctx.security.record(cmd.caller, "fault inject", "refused", "fault.kind: required", after=body.fault)
        return JSONResponse(status_code=422, content={"detail": {
            "accepted": False, "reasons": ["fault.kind: required (the fault to inject, e.g. \"thruster-lost\")"],
            "live": []}})
    return _ask(ctx, cmd, "fault inject", "inject", dict(body.fault))


@router.post("/faults/clear", response_model=FaultsAnswer, responses={503: {"description": "no simulator answers"}},
             summary="End every fault injected live, now (operators and admins; audited)")
def clear_faults(ctx: CtxDep, cmd: Annotated[Commander, Depends(Command("faults clear", lease=False))]):
    return _ask(ctx, cmd, "faults clear", "clear", None)
