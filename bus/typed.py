"""Typed-settings helpers shared by every strict, unit-documented settings model of the project
(the scenario's plant sections in ``sim.config``, its controller sections in
``controller.config``): finite bounded numbers whose error message states the rule, fixed-length
arrays, and the frozen, strict, unknown-keys-refused section base.

They live in ``bus/`` because every package may import the bus and none may import the others
(DESIGN section 1). The loader in ``uvms/`` reads the error conventions: ``uvms_rule`` with a
message, ``uvms_rules`` with (relative path, message) pairs.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field
from pydantic_core import PydanticCustomError

__all__ = ["_num", "_describe", "_rule", "_rules", "_bounded", "_array", "_Section", "Finite",
           "Positive", "NonNegative", "Tilt", "JointAngle"]

# --------------------------------------------------------------------------------------------


def _num(x: float) -> str:
    """A bound as a person writes it: 1, 0.001, 86400, 1.5708."""
    return format(float(x), "g")


def _describe(v: Any) -> str:
    """A value with its TOML type name, for 'got ...' in messages."""
    if isinstance(v, bool):
        return f"boolean {str(v).lower()}"
    if isinstance(v, int):
        return f"integer {v}"
    if isinstance(v, float):
        return f"float {v!r}"
    if isinstance(v, str):
        return f'string "{v}"'
    if isinstance(v, (list, tuple)):
        text = repr(list(v))
        return f"array {text if len(text) <= 60 else text[:57] + '...'}"
    if isinstance(v, dict):
        return "table {" + ", ".join(map(str, v)) + "}"
    return f"{type(v).__name__} {v}"


def _rule(message: str) -> PydanticCustomError:
    """A single-rule error on the value being validated."""
    return PydanticCustomError("uvms_rule", "{rule}", {"rule": message})


def _rules(items: list[tuple[str, str]]) -> PydanticCustomError:
    """Several cross-field errors, each ``(path relative to this model, message)``."""
    return PydanticCustomError(
        "uvms_rules", "{summary}", {"rules": tuple(items), "summary": "; ".join(f"{p}: {m}" for p, m in items)}
    )


def _bounded(
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    abs_lt: float | None = None,
    abs_le: float | None = None,
    rule: str | None = None,
    note: str = "",
) -> Any:
    """A finite float with bounds whose error message states the rule."""
    if rule is None:
        lo = f"{_num(ge)}" if ge is not None else (f"{_num(gt)}" if gt is not None else None)
        hi = f"{_num(le)}" if le is not None else (f"{_num(lt)}" if lt is not None else None)
        if abs_lt is not None:
            rule = f"|value| must be < {_num(abs_lt)}"
        elif abs_le is not None:
            rule = f"|value| must be <= {_num(abs_le)}"
        elif ge is not None and le is not None:
            rule = f"must be between {lo} and {hi}"
        elif gt is not None and lt is not None:
            rule = f"must be strictly between {lo} and {hi}"
        elif lo is not None and hi is not None:
            rule = f"must be {'>=' if ge is not None else '>'} {lo} and {'<=' if le is not None else '<'} {hi}"
        elif lo is not None:
            rule = f"must be {'>=' if ge is not None else '>'} {lo}"
        elif hi is not None:
            rule = f"must be {'<=' if le is not None else '<'} {hi}"
        else:
            rule = "must be a finite number"
    if note:
        rule = f"{rule} ({note})"

    def check(v: float) -> float:
        ok = (
            (ge is None or v >= ge)
            and (gt is None or v > gt)
            and (le is None or v <= le)
            and (lt is None or v < lt)
            and (abs_lt is None or abs(v) < abs_lt)
            and (abs_le is None or abs(v) <= abs_le)
        )
        if not ok:
            raise _rule(f"{rule}, got {v!r}")
        return v

    schema: dict[str, float] = {}
    for key, bound in (("minimum", ge), ("exclusiveMinimum", gt), ("maximum", le), ("exclusiveMaximum", lt)):
        if bound is not None:
            schema[key] = bound
    if abs_lt is not None:
        schema.update(exclusiveMinimum=-abs_lt, exclusiveMaximum=abs_lt)
    if abs_le is not None:
        schema.update(minimum=-abs_le, maximum=abs_le)
    return Annotated[float, AfterValidator(check), Field(json_schema_extra=schema or None)]


def _array(n: int | None, item: Any = float, *, min_items: int = 0, what: str = "numbers") -> Any:
    """A TOML array of exactly ``n`` items (or at least ``min_items`` when ``n`` is None), as a tuple."""

    def as_tuple(v: Any) -> Any:
        if not isinstance(v, (list, tuple)):
            shape = f"{n} {what}" if n is not None else what
            raise _rule(f"expected an array of {shape}, got {_describe(v)}")
        if n is not None and len(v) != n:
            raise _rule(f"expected an array of {n} {what}, got {len(v)} item{'s' if len(v) != 1 else ''}")
        if n is None and len(v) < min_items:
            raise _rule(f"expected at least {min_items} {what}, got {len(v)}")
        return tuple(v)

    typ = tuple[(item,) * n] if n is not None else tuple[item, ...]  # type: ignore[misc]
    return Annotated[typ, BeforeValidator(as_tuple)]


class _Section(BaseModel):
    """Base of every scenario section: frozen, strict, no unknown keys, finite floats."""

    model_config = ConfigDict(
        strict=True,
        frozen=True,
        extra="forbid",
        allow_inf_nan=False,
        use_attribute_docstrings=True,
        validate_default=False,
    )


Finite = _bounded()
Positive = _bounded(gt=0.0)
NonNegative = _bounded(ge=0.0)
Tilt = _bounded(abs_lt=math.pi / 2, note="roll-pitch-yaw angles; pitch +-pi/2 is the ZYX singularity")
JointAngle = _bounded(abs_le=math.pi, note="a joint angle in [-pi, pi]")
