"""The controller's supervisory state machine (pure: no bus, no clock of its own).

States:
- ``disarmed``: the law runs (its filters stay warm) but the effort sent is zero;
- ``armed``: the law's effort is sent;
- ``breach-safe``: a normalised error reached its bound; the law's own safe behaviour
  (``PPCParams.breach_action``) is sent until a ``reset``;
- ``estop``: zero effort, latched: only ``reset`` leaves it (to ``disarmed``), whoever sent it.

Arming needs a fresh state and a law that is not latched in breach; ``reset`` re-initialises the
law (new envelopes from the current errors) and lands in ``disarmed``. A stale state (older than
``stale_after_s``) stops the command stream altogether: the plant's own watchdog then takes over.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

SupervisorState = Literal["disarmed", "armed", "breach-safe", "estop"]
OPS = ("arm", "disarm", "estop", "reset", "pause", "resume")


@dataclass(frozen=True)
class Supervisor:
    """Where the supervisor is, and why (for telemetry and the audit trail)."""

    state: SupervisorState = "disarmed"
    reason: str = "start"
    needs_reinit: bool = False  #: the law must be re-initialised before the next step


@dataclass(frozen=True)
class Decision:
    """The outcome of an operator request: the new supervisor and whether it was accepted."""

    supervisor: Supervisor
    accepted: bool
    reason: str


def apply_op(sup: Supervisor, op: str, *, state_fresh: bool, law_breached: bool) -> Decision:
    """The supervisor after operator request ``op``; refusals say why and change nothing."""
    if op not in OPS:
        return Decision(sup, False, f"unknown op {op!r}; known: {', '.join(OPS)}")
    if op == "estop":
        return Decision(Supervisor("estop", "e-stop"), True, "e-stop latched until reset")
    if op == "reset":
        return Decision(Supervisor("disarmed", "reset", needs_reinit=True), True,
                        "reset: law re-initialised, disarmed")
    if sup.state == "estop":
        return Decision(sup, False, "e-stopped: send reset first")
    if op == "arm":
        if sup.state == "armed":
            return Decision(sup, True, "already armed")
        if sup.state == "breach-safe" or law_breached:
            return Decision(sup, False, "a breach is latched: send reset first")
        if not state_fresh:
            return Decision(sup, False, "no fresh state from the plant or rig: cannot arm")
        return Decision(Supervisor("armed", "armed by operator"), True, "armed")
    if op == "disarm":
        return Decision(Supervisor("disarmed", "disarmed by operator"), True, "disarmed")
    # pause / resume belong to the simulator; the controller accepts them as no-ops
    return Decision(sup, True, f"{op}: not a controller operation (ignored)")


def on_law_breach(sup: Supervisor, channel: str) -> Supervisor:
    """The law latched a breach: an armed controller goes to its safe behaviour."""
    if sup.state == "armed":
        return Supervisor("breach-safe", f"breach on {channel}")
    return sup


def effort_allowed(sup: Supervisor) -> bool:
    """Whether the law's effort is sent (armed, or its safe behaviour after a breach)."""
    return sup.state in ("armed", "breach-safe")


def reinitialised(sup: Supervisor) -> Supervisor:
    return replace(sup, needs_reinit=False)
