"""The supervisory state machine: every transition, and the refusals that change nothing."""

from __future__ import annotations

import itertools

import pytest

from uvms.controller.supervisor import (
    OPS,
    Supervisor,
    apply_op,
    effort_allowed,
    on_law_breach,
)


def op(sup, name, fresh=True, breached=False):
    return apply_op(sup, name, state_fresh=fresh, law_breached=breached)


def test_arm_needs_a_fresh_state_and_no_latched_breach():
    d = op(Supervisor(), "arm")
    assert d.accepted and d.supervisor.state == "armed" and effort_allowed(d.supervisor)
    stale = op(Supervisor(), "arm", fresh=False)
    assert not stale.accepted and stale.supervisor == Supervisor() and "fresh" in stale.reason
    latched = op(Supervisor(), "arm", breached=True)
    assert not latched.accepted and "reset" in latched.reason


def test_estop_latches_until_reset_whatever_else_is_sent():
    sup = op(op(Supervisor(), "arm").supervisor, "estop").supervisor
    assert sup.state == "estop" and not effort_allowed(sup)
    for name in ("arm", "disarm", "resume"):
        d = op(sup, name)
        assert d.supervisor.state == "estop"
        assert not d.accepted or name == "resume" and d.supervisor == sup
    d = op(sup, "reset")
    assert d.accepted and d.supervisor.state == "disarmed" and d.supervisor.needs_reinit


def test_breach_goes_safe_only_when_armed_and_needs_reset_to_rearm():
    armed = op(Supervisor(), "arm").supervisor
    safe = on_law_breach(armed, "f")
    assert safe.state == "breach-safe" and effort_allowed(safe) and "f" in safe.reason
    assert on_law_breach(Supervisor(), "f").state == "disarmed"
    assert not op(safe, "arm").accepted
    back = op(op(safe, "reset").supervisor, "arm", breached=False)
    assert back.accepted and back.supervisor.state == "armed"


def test_unknown_op_is_refused_and_changes_nothing():
    sup = op(Supervisor(), "arm").supervisor
    d = op(sup, "launch")
    assert not d.accepted and d.supervisor is sup and "unknown op" in d.reason


@pytest.mark.parametrize("seq", list(itertools.product(OPS, repeat=3)))
def test_effort_only_when_armed_or_breach_safe_for_every_sequence(seq):
    sup = Supervisor()
    for name in seq:
        sup = op(sup, name).supervisor
        assert effort_allowed(sup) == (sup.state in ("armed", "breach-safe"))
        if name == "estop":
            assert sup.state == "estop"
