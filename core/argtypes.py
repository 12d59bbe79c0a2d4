"""Command-line value types shared by every entry point (``uvms`` and the console's server):
argparse ``type=`` callables that refuse with the rule, never a traceback."""

from __future__ import annotations

import argparse
import math

__all__ = ["int_at_least", "positive_number", "positive_seconds"]


def _positive(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def positive_seconds(text: str) -> float:
    """A finite number of seconds > 0."""
    return _positive(text, "a number of seconds")


def positive_number(text: str) -> float:
    """A finite number > 0 (a factor, a rate)."""
    return _positive(text, "a number")


def int_at_least(low: int):
    """An argparse type: a whole number >= ``low`` (e.g. 1 for a count, 0 where 0 means none)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {text!r}")
        return v

    return parse
