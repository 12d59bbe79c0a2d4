"""Key expressions of the bus (docs/bus.md).

Every key starts with ``uvms/@v1/<robot>``: ``@v1`` is a *verbatim* chunk (Zenoh 1.x: a chunk
starting with ``@`` is matched only by itself, never by ``*`` or ``**``), so a future ``@v2`` key
space never mixes with this one, even for a subscriber on ``uvms/**``.

=================================  ===================================  =======================
key                                payload                              pattern
=================================  ===================================  =======================
``uvms/@v1/<robot>/state``         State (plant or rig)                 put / subscribe
``uvms/@v1/<robot>/command``       Command (controller)                 put / subscribe
``uvms/@v1/<robot>/telemetry``     Telemetry (controller)               put / subscribe
``uvms/@v1/<robot>/truth``         Truth (simulator only)               put / subscribe
``uvms/@v1/<robot>/reference``     Reference (server / operator)        put / subscribe
``uvms/@v1/<robot>/active_reference`` Reference (controller: in force)  put / subscribe
``uvms/@v1/<robot>/params``        ParamsRequest -> ParamsReply         query / queryable
``uvms/@v1/<robot>/ops``           Ops (server / operator)              put / subscribe
``uvms/@v1/<robot>/pilot``         Pilot (server, 5 Hz)                 put / subscribe
``uvms/@v1/<robot>/events``        Event (anyone)                       put / subscribe
``uvms/@v1/<robot>/alive/<role>``  liveliness token (no payload)        token / liveliness sub
=================================  ===================================  =======================
"""

from __future__ import annotations

from .messages import (
    Command,
    Event,
    Ops,
    FaultsReply,
    FaultsRequest,
    ParamsReply,
    ParamsRequest,
    Pilot,
    Reference,
    State,
    Telemetry,
    Truth,
    validate_robot_name,
)

__all__ = [
    "PREFIX",
    "TOPICS",
    "ROLES",
    "TOPIC_TYPES",
    "REPLY_TYPES",
    "BadKey",
    "WrongRobot",
    "validate_robot_name",
    "validate_topic",
    "validate_role",
    "key",
    "alive_key",
    "alive_pattern",
    "robot_pattern",
    "parse_key",
    "parse_alive_key",
]

#: The versioned root of the key space (``@v1`` is a verbatim chunk).
PREFIX = "uvms/@v1"

#: The topics under ``uvms/@v1/<robot>/``.
TOPICS = ("state", "command", "telemetry", "truth", "reference", "active_reference", "params", "faults",
          "process_faults", "ops", "pilot", "events")

#: The roles that declare liveliness tokens ``uvms/@v1/<robot>/alive/<role>``.
ROLES = ("plant", "rig", "controller", "server")

#: The message type each topic carries (for ``params``: the query's payload).
TOPIC_TYPES: dict[str, type] = {
    "state": State,
    "command": Command,
    "telemetry": Telemetry,
    "truth": Truth,
    "reference": Reference,
    "active_reference": Reference,
    "params": ParamsRequest,
    "faults": FaultsRequest,
    # the supervisor's (``uvms up``, uvms/nodes.py): a live controller restart, same contract
    "process_faults": FaultsRequest,
    "ops": Ops,
    "pilot": Pilot,
    "events": Event,
}

#: The reply type of each queryable topic.
REPLY_TYPES: dict[str, type] = {"params": ParamsReply, "faults": FaultsReply, "process_faults": FaultsReply}


class BadKey(ValueError):
    """A key expression that is not one of ours (wrong prefix, unknown topic or role, bad name)."""


class WrongRobot(BadKey):
    """A well-formed key for another robot than the one this node serves."""


def validate_topic(topic: str) -> str:
    """Return ``topic`` if it is one of :data:`TOPICS`, else raise :class:`BadKey`."""
    if topic not in TOPICS:
        raise BadKey(f"unknown topic {topic!r} (topics: {', '.join(TOPICS)})")
    return topic


def validate_role(role: str) -> str:
    """Return ``role`` if it is one of :data:`ROLES`, else raise :class:`BadKey`."""
    if role not in ROLES:
        raise BadKey(f"unknown role {role!r} (roles: {', '.join(ROLES)})")
    return role


def _robot(robot: str) -> str:
    try:
        return validate_robot_name(robot)
    except ValueError as e:
        raise BadKey(str(e)) from None


def key(robot: str, topic: str) -> str:
    """``uvms/@v1/<robot>/<topic>``."""
    return f"{PREFIX}/{_robot(robot)}/{validate_topic(topic)}"


def alive_key(robot: str, role: str) -> str:
    """The liveliness token key ``uvms/@v1/<robot>/alive/<role>``."""
    return f"{PREFIX}/{_robot(robot)}/alive/{validate_role(role)}"


def alive_pattern(robot: str, role: str = "*") -> str:
    """The liveliness subscription for one role (or ``*``: every role) of one robot."""
    if role != "*":
        validate_role(role)
    return f"{PREFIX}/{_robot(robot)}/alive/{role}"


def robot_pattern(robot: str = "*") -> str:
    """Everything of one robot (or of every robot): ``uvms/@v1/<robot>/**``."""
    if robot != "*":
        _robot(robot)
    return f"{PREFIX}/{robot}/**"


def _split(key_expr: object) -> list[str]:
    text = str(key_expr)
    parts = text.split("/")
    if len(parts) < 4 or parts[0] != "uvms" or parts[1] != "@v1":
        if len(parts) >= 2 and parts[0] == "uvms" and parts[1].startswith("@v"):
            raise BadKey(f"{text!r}: unsupported key space version {parts[1]!r}, expected '@v1'")
        raise BadKey(f"{text!r} is not a uvms key (expected '{PREFIX}/<robot>/<topic>')")
    _robot(parts[2])
    return parts


def parse_key(key_expr: object, robot: str | None = None) -> tuple[str, str]:
    """Parse ``uvms/@v1/<robot>/<topic>`` into ``(robot, topic)``.

    With ``robot`` given, a key for another robot raises :class:`WrongRobot`. Raises
    :class:`BadKey` for anything else that is not one of our topic keys."""
    parts = _split(key_expr)
    if len(parts) != 4:
        raise BadKey(f"{str(key_expr)!r} is not a topic key (expected '{PREFIX}/<robot>/<topic>')")
    name, topic = parts[2], parts[3]
    validate_topic(topic)
    if robot is not None and name != robot:
        raise WrongRobot(f"{str(key_expr)!r} is for robot {name!r}, not {robot!r}")
    return name, topic


def parse_alive_key(key_expr: object, robot: str | None = None) -> tuple[str, str]:
    """Parse ``uvms/@v1/<robot>/alive/<role>`` into ``(robot, role)`` (same rules as parse_key)."""
    parts = _split(key_expr)
    if len(parts) != 5 or parts[3] != "alive":
        raise BadKey(f"{str(key_expr)!r} is not a liveliness key (expected '{PREFIX}/<robot>/alive/<role>')")
    name, role = parts[2], parts[4]
    validate_role(role)
    if robot is not None and name != robot:
        raise WrongRobot(f"{str(key_expr)!r} is for robot {name!r}, not {robot!r}")
    return name, role
