"""Per-object memos for the hot path (core: the plant and the controller both use them).

The compiled kernels take their parameters packed into float64 vectors. Packing a frozen
parameter object costs microseconds, and hashing one (a nested dataclass) nearly as much, so each
object's packed form is kept by its ``id``, with the object itself: it cannot die and hand its
``id`` to another while its entry exists, and an entry is used only for that very object.
"""

from __future__ import annotations

from typing import Any, Callable

__all__ = ["IdentityMemo"]


class IdentityMemo:
    """``memo(obj, build)``: ``build(obj)`` once per object, then the same value (cleared past
    ``size`` objects, so a long run that makes many does not grow without bound)."""

    __slots__ = ("_entries", "_size")

    def __init__(self, size: int = 256) -> None:
        self._entries: dict[int, tuple[Any, Any]] = {}
        self._size = size

    def __call__(self, obj: Any, build: Callable[[Any], Any]) -> Any:
        hit = self._entries.get(id(obj))
        if hit is not None and hit[0] is obj:
            return hit[1]
        value = build(obj)
        if len(self._entries) >= self._size:
            self._entries.clear()
        self._entries[id(obj)] = (obj, value)
        return value
