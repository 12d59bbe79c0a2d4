"""A link's faults at one instant: the worst of those on (the plant's link to the controller,
sim/faults.py ``link_at``; the console's own link, server/link.py)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["link_effect"]


def link_effect(faults: Iterable[Any], t: float) -> tuple[float, float]:
    """(extra delay, s; loss probability, -) of the faults on at ``t`` (each has ``on(t)``,
    ``delay_s`` and ``loss_prob``): the largest of each, (0, 0) when none is on."""
    delay = loss = 0.0
    for f in faults:
        if f.on(t):
            delay = max(delay, f.delay_s)
            loss = max(loss, f.loss_prob)
    return delay, loss
