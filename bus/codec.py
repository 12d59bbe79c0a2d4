"""The one codec of the bus: msgpack via msgspec, a tagged union so the type travels with the payload.

``encode(msg) -> bytes`` and ``decode(data, expected=None) -> Message``. ``decode`` raises a single
exception type, :class:`BadMessage`, whose ``reason`` names the field and the rule, for every way a
payload can be wrong:

* garbage bytes (not MessagePack, truncated, trailing bytes, not a map),
* a wrong protocol version (``unsupported protocol version 2, expected 1``),
* an unknown message kind, an unknown field, a missing field,
* a wrong type (``tau[2]: expected float, got str``),
* NaN or inf in any float field (``tau[3] is NaN``),
* a wrong array length or inconsistent lengths (``p_world_vehicle_m: expected 3 numbers, got 4``),
* a rule of the message (a non-unit quaternion, a bad robot name, ...),
* a message of another type than the one expected on a topic
  (``expected a State message, got a Command message``).

The hot path is one C-level msgspec decode (element types and finiteness are checked there) plus
the message's small ``__post_init__`` length rules; the reason strings are built only on failure.
"""

from __future__ import annotations

import math
import re
from typing import Any

import msgspec
import msgspec.inspect
import numpy as np

from .messages import MESSAGE_TYPES, PARAM_KEY_PATTERN, PROTOCOL_VERSION, Message

__all__ = ["BadMessage", "encode", "decode", "check", "TAGS", "type_for_tag"]


class BadMessage(Exception):
    """A payload that is not a valid message (or not the expected one). ``reason`` names the field
    and the rule; ``field`` is the offending field's path (``tau[3]``, ``force.value_N``) or None."""

    def __init__(self, reason: str, field: str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.field = field


def _enc_hook(obj: Any) -> Any:
    # numpy arrays and scalars may be put straight into a message's fields
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise NotImplementedError(f"cannot encode {type(obj).__name__}")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_enc_hook)
_DECODER = msgspec.msgpack.Decoder(Message)
_RAW = msgspec.msgpack.Decoder()

#: Message kind tag (the ``msg`` field) -> message type.
TAGS: dict[str, type] = {t.__struct_config__.tag: t for t in MESSAGE_TYPES}
_TAG_OF = {t: tag for tag, t in TAGS.items()}


def type_for_tag(tag: str) -> type | None:
    """The message type whose ``msg`` tag is ``tag`` (None if unknown)."""
    return TAGS.get(tag)


def encode(msg: Message) -> bytes:
    """Encode a message to bytes (msgpack map, the kind tag in ``msg`` first, then ``v``).

    Arrays may be tuples, lists or numpy arrays. Encoding does not validate values (NaN is
    encoded as NaN): the receiver's :func:`decode` is the gate; use :func:`check` to validate
    at the sender."""
    try:
        return _ENCODER.encode(msg)
    except (TypeError, NotImplementedError, OverflowError) as e:
        raise BadMessage(f"cannot encode {type(msg).__name__}: {e}") from None


def decode(data: bytes | bytearray | memoryview, expected: type | None = None) -> Message:
    """Decode bytes to a message, validating every field; raise :class:`BadMessage` otherwise.

    ``expected``: the message type this topic carries; a valid message of another type is
    rejected."""
    try:
        msg = _DECODER.decode(data)
    except msgspec.ValidationError as e:
        raise _explain(data, str(e)) from None
    except msgspec.DecodeError as e:
        raise BadMessage(f"not a bus message: {e}") from None
    except Exception as e:  # e.g. UnicodeDecodeError of a corrupted string, RecursionError
        raise BadMessage(f"not a bus message: {type(e).__name__}: {e}") from None
    if expected is not None and msg.__class__ is not expected:
        raise BadMessage(
            f"expected {_article(expected.__name__)} message, got {_article(type(msg).__name__)} message", "msg"
        )
    return msg


def check(msg: Message) -> Message:
    """Validate a message built in Python as a receiver would (``decode(encode(msg))``): raises
    :class:`BadMessage` for NaN, inf and every other rule. Returns the decoded copy."""
    return decode(encode(msg), type(msg))


# ----------------------------------------------------------------------------------------------
# reasons (the failure path only)

_AT = re.compile(r"^(?P<what>.*?)(?: - at (?P<key>`key` in )?`\$(?P<path>[^`]*)`)?$", re.S)
_EXPECTED = re.compile(r"^Expected `(?P<exp>[^`]+)`(?:, got `(?P<got>[^`]+)`)?(?P<rest>.*)$", re.S)
_LENGTH = re.compile(r"^Expected `array` of length (?P<n>\d+), got (?P<got>\d+)$")
_BOUND = re.compile(r"^Expected `(?:float|int)` (?P<op>[<>]=?) (?P<bound>\S+)$")
_MISSING = re.compile(r"^Object missing required field `(?P<f>.*)`$", re.S)
_UNKNOWN = re.compile(r"^Object contains unknown field `(?P<f>.*)`$", re.S)
_INVALID = re.compile(r"^Invalid (?:enum )?value (?P<val>.+)$")
_PATTERN = re.compile(r"^Expected `str` matching regex (?P<re>.+)$")
_STEP = re.compile(r"\.([^.\[\]]+)|\[(\d+|\.\.\.)\]")


def _article(name: str) -> str:
    return ("an " if name[:1] in "AEIOU" else "a ") + name


def _join(base: str, leaf: str) -> str:
    if not base:
        return leaf
    return f"{base}.{leaf}"


def _find(raw: Any, path: str) -> list[tuple[str, Any]]:
    """The raw values at a msgspec path (``.tau[3]``, ``.force.value_N``, ``.changes[...][1]``:
    ``[...]`` is any dict value), each with its concrete path (``tau[3]``, ``changes['a.b'][1]``)."""
    found = [("", raw)]
    for name, index in _STEP.findall(path):
        nxt = []
        for where, value in found:
            try:
                if name:
                    nxt.append((_join(where, name), value[name]))
                elif index == "...":
                    nxt.extend((f"{where}[{k!r}]", v) for k, v in value.items())
                else:
                    nxt.append((f"{where}[{index}]", value[int(index)]))
            except (KeyError, IndexError, TypeError, ValueError, AttributeError):
                pass
        found = nxt
    return found


def _choices(raw: Any, path: str) -> tuple[Any, ...]:
    """The allowed values of the Literal (or tagged union) field at ``path``, if any."""
    t = TAGS.get(raw.get("msg")) if isinstance(raw, dict) else None
    if t is None:
        return ()
    info: Any = msgspec.inspect.type_info(t)
    names = [name for name, index in _STEP.findall(path) if name]
    for name in names:
        if isinstance(info, msgspec.inspect.UnionType):
            structs = [x for x in info.types if isinstance(x, msgspec.inspect.StructType)]
            if name == "type" and structs and all(x.tag_field == "type" for x in structs):
                return tuple(x.tag for x in structs)
            info = structs[0] if len(structs) == 1 else info
        if not isinstance(info, msgspec.inspect.StructType):
            return ()
        fields = {f.name: f.type for f in info.fields}
        if name not in fields:
            return ()
        info = fields[name]
        while isinstance(info, msgspec.inspect.Metadata):
            info = info.type
    if isinstance(info, msgspec.inspect.LiteralType):
        return tuple(info.values)
    return ()


def _nonfinite(x: Any) -> str | None:
    if isinstance(x, float) and not math.isfinite(x):
        return "NaN" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return None


def _explain(data: Any, text: str) -> BadMessage:
    try:
        raw = _RAW.decode(data)
    except Exception:  # corrupted strings decode lazily in the typed decoder, eagerly here
        raw = None
    # the version first: a newer message may also carry fields this version does not know
    if isinstance(raw, dict):
        v = raw.get("v", PROTOCOL_VERSION)
        if type(v) is not int or v != PROTOCOL_VERSION:
            return BadMessage(f"unsupported protocol version {v!r}, expected {PROTOCOL_VERSION}", "v")
        tag = raw.get("msg")
        if isinstance(tag, str) and tag not in TAGS:
            return BadMessage(f"msg: unknown message kind {tag!r} (known: {', '.join(sorted(TAGS))})", "msg")
    m = _AT.match(text)
    what, path, in_key = (m.group("what"), m.group("path") or "", bool(m.group("key"))) if m else (text, "", False)
    hits = _find(raw, path)
    field = hits[0][0] if len(hits) == 1 else path.lstrip(".")

    if in_key and not field:  # a field name that is not a string
        keys = [k for k in raw if not isinstance(k, str)] if isinstance(raw, dict) else []
        return BadMessage(f"message: field names must be strings, got {keys[0]!r}" if keys else
                          "message: field names must be strings")
    if in_key:  # a dict key failed its type or pattern
        bad = [k for k in (hits[0][1] if hits and isinstance(hits[0][1], dict) else {})
               if not isinstance(k, str) or not re.match(PARAM_KEY_PATTERN, k)]
        shown = repr(bad[0]) if bad else "?"
        return BadMessage(f"{field}: key {shown} is not a dotted parameter path (like \"performance.force.rho_inf\")", field)
    if (mm := _MISSING.match(what)):
        f = _join(field, mm.group("f"))
        if f == "msg":
            return BadMessage("msg: missing the message kind tag", "msg")
        return BadMessage(f"{f}: missing required field", f)
    if (mm := _UNKNOWN.match(what)):
        f = _join(field, mm.group("f"))
        return BadMessage(f"{f!r}: unknown field" if not f.isidentifier() and "." not in f else f"{f}: unknown field", f)
    if (mm := _LENGTH.match(what)):
        return BadMessage(f"{field}: expected {mm.group('n')} numbers, got {mm.group('got')}", field)
    if (mm := _BOUND.match(what)):
        for where, value in hits:
            kind = _nonfinite(value)
            if kind is not None:
                return BadMessage(f"{where} is {kind}", where)
        value = hits[0][1] if hits else None
        return BadMessage(f"{field}: must be {mm.group('op')} {mm.group('bound')}, got {value!r}", field)
    if (mm := _PATTERN.match(what)):
        value = hits[0][1] if hits else None
        if field == "robot":
            return BadMessage(
                f"robot: {value!r} is not a valid robot name (1-64 characters of a-z, 0-9, '_' and '-')", field
            )
        return BadMessage(f"{field}: {value!r} does not match {mm.group('re')}", field)
    if (mm := _INVALID.match(what)):
        choices = _choices(raw, path)
        allowed = f" (expected one of {', '.join(map(repr, choices))})" if choices else ""
        if field.endswith("type") or field == "msg":
            return BadMessage(f"{field}: unknown kind {mm.group('val')}{allowed}", field)
        return BadMessage(f"{field}: invalid value {mm.group('val')}{allowed}", field)
    if (mm := _EXPECTED.match(what)):
        exp, got, rest = mm.group("exp"), mm.group("got"), mm.group("rest").strip()
        if not field and exp == "object":
            return BadMessage(f"not a bus message: expected a msgpack map, got {got}")
        desc = f"expected {exp}" + (f", got {got}" if got else "") + (f" {rest}" if rest else "")
        return BadMessage(f"{field or 'message'}: {desc}", field or None)
    # a message rule (a __post_init__ ValueError): "State.q_joints_rad: ...", maybe nested (at $.force)
    head = what.split(":", 1)[0] if ":" in what else ""
    rule_field = head.split(".", 1)[1] if "." in head else (head if head.isidentifier() else None)
    if field:
        f = _join(field, rule_field) if rule_field else field
        return BadMessage(f"{field}: {what}", f)
    return BadMessage(what, rule_field or ("v" if "protocol version" in what else None))
