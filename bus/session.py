"""Zenoh sessions for uvms processes: configuration, the shared CLI flags, and :class:`BusNode`.

Defaults (docs/bus.md): peer mode, multicast scouting off, loopback only, no router. Every
process both *listens on* and *connects to* one well-known loopback endpoint,
``tcp/127.0.0.1:7447`` (the rendezvous):

* the first process to start gets the port and is the rendezvous; it does not connect to itself;
* the others find the port busy, listen on an ephemeral port of the same host instead
  (``tcp/127.0.0.1:0``) and connect to the rendezvous;
* gossip scouting (on by default in Zenoh) tells every peer the others' locators, so all peers
  end up directly connected (a full mesh: in peer mode Zenoh does not forward between peers);
* when the rendezvous process dies the mesh stays up, and a process started later takes the
  port over; the survivors keep retrying the rendezvous and reconnect to it.

Measured with three processes on one host, multicast off (tests/bus/test_bus_session.py): the
three are fully meshed and data flows between the two non-rendezvous peers; after the
rendezvous is killed the other two keep exchanging data.

Multi-host (``--listen``, ``--connect``, ``--zenoh-config``): see docs/bus.md.

The liveliness lease (``transport/link/tx/lease``) is set to ``lease_s`` (1 s by default, keep-alive
every 250 ms): a frozen peer's tokens disappear about a lease after it stops answering; a killed
one's as soon as its TCP link closes (a few ms).

Close sessions explicitly (``with BusNode(...)`` or ``close()``): an open callback subscriber
running Python callbacks in their own thread keeps the interpreter from exiting.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import errno
import json
import logging
import socket
import threading
import time
import weakref
from pathlib import Path
from typing import Any, Callable, Literal

import zenoh

from .codec import _ENCODER, BadMessage, decode, encode
from .keys import (
    REPLY_TYPES,
    TOPIC_TYPES,
    BadKey,
    alive_key,
    alive_pattern,
    key,
    parse_alive_key,
    validate_role,
    validate_topic,
)
from .messages import Message, validate_robot_name

__all__ = [
    "DEFAULT_PORT",
    "DEFAULT_ENDPOINT",
    "DEFAULT_ROBOT",
    "BusConfig",
    "add_bus_arguments",
    "bus_config_from_args",
    "build_zenoh_config",
    "open_session",
    "resolve_endpoints",
    "effective_mode",
    "free_port",
    "BusNode",
    "BusPublisher",
]

log = logging.getLogger("uvms.bus")

#: The rendezvous port on loopback (Zenoh's usual port; change it with --listen/--connect).
DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
#: The robot instance name when none is given.
DEFAULT_ROBOT = "uvms"
#: the payload of the error reply Zenoh itself gives a query whose timeout ran out
ZENOH_TIMEOUT = "Timeout"

_WILDCARD_HOSTS = {"0.0.0.0", "[::]", "::"}
_LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "[::1]", "::1"}


@dataclasses.dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    mode: "peer" (default: no router) or "client" (through a zenohd router in ``connect``).
    connect: endpoints to connect to (default: the loopback rendezvous).
    listen: endpoints to listen on (default: the loopback rendezvous; see shared_listen).
    config_file: a Zenoh JSON5 configuration file (TLS, user/password, ...): it overrides the
        defaults here; fields given explicitly (differing from the defaults) override the file.
    multicast_scouting: UDP multicast discovery (off: endpoints are explicit).
    robot: the robot instance this process serves (one key chunk, [a-z0-9_-]+).
    lease_s: link lease, s (a frozen peer is declared gone after about this long).
    shared_listen: a listen endpoint already in use by another process on this host is replaced
        by an ephemeral port on the same host (the rendezvous pattern); off: fail instead.
    """

    mode: Literal["peer", "client"] = "peer"
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    config_file: Path | None = None
    multicast_scouting: bool = False
    robot: str = DEFAULT_ROBOT
    lease_s: float = 1.0
    shared_listen: bool = True

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client"):
            raise ValueError(f"mode: expected 'peer' or 'client', got {self.mode!r}")
        for name in ("connect", "listen"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(e, str) and "/" in e for e in value):
                raise ValueError(f"{name}: expected a tuple of endpoints like 'tcp/127.0.0.1:7447', got {value!r}")
            object.__setattr__(self, name, tuple(value))
        if self.mode == "client" and not self.connect:
            raise ValueError("connect: client mode needs at least one router endpoint")
        if self.config_file is not None:
            object.__setattr__(self, "config_file", Path(self.config_file))
        validate_robot_name(self.robot)
        if not (0.05 <= self.lease_s <= 3600):
            raise ValueError(f"lease_s: must be between 0.05 and 3600 s, got {self.lease_s!r}")

    @classmethod
    def local(cls, port: int, **kw: Any) -> BusConfig:
        """Loopback rendezvous on ``port`` (listen and connect ``tcp/127.0.0.1:<port>``)."""
        ep = f"tcp/127.0.0.1:{int(port)}"
        return cls(listen=(ep,), connect=(ep,), **kw)


_DEFAULTS = BusConfig()


# ----------------------------------------------------------------------------------------------
# CLI flags


def add_bus_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the shared bus flags: --connect, --listen (repeatable), --zenoh-config FILE,
    --robot NAME, --bus-mode peer|client."""
    g = parser.add_argument_group("bus (Zenoh)")
    g.add_argument("--connect", metavar="ENDPOINT", action="append", default=None,
                   help=f"endpoint to connect to, repeatable (default {DEFAULT_ENDPOINT}); e.g. tcp/10.0.0.2:7447")
    g.add_argument("--listen", metavar="ENDPOINT", action="append", default=None,
                   help=f"endpoint to listen on, repeatable (default {DEFAULT_ENDPOINT}, or an ephemeral "
                        "port of the same host when another process has it); e.g. tcp/0.0.0.0:7447")
    g.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="Zenoh JSON5 configuration file (TLS, user/password, ...; docs/bus.md)")
    g.add_argument("--robot", metavar="NAME", default=DEFAULT_ROBOT,
                   help=f"robot instance name, one key chunk [a-z0-9_-]+ (default {DEFAULT_ROBOT!r})")
    g.add_argument("--bus-mode", choices=("peer", "client"), default="peer",
                   help="peer (default, no router) or client (of the zenohd router given by --connect)")
    return parser


def bus_config_from_args(args: argparse.Namespace) -> BusConfig:
    """The BusConfig of parsed flags (see add_bus_arguments). Raises ValueError for bad values."""
    connect = tuple(args.connect) if getattr(args, "connect", None) else _DEFAULTS.connect
    listen = tuple(args.listen) if getattr(args, "listen", None) else _DEFAULTS.listen
    cfg_file = getattr(args, "zenoh_config", None)
    if cfg_file is not None and not Path(cfg_file).is_file():
        raise ValueError(f"--zenoh-config: no such file {cfg_file!r}")
    return BusConfig(
        mode=getattr(args, "bus_mode", "peer") or "peer",
        connect=connect,
        listen=listen,
        config_file=Path(cfg_file) if cfg_file else None,
        robot=getattr(args, "robot", DEFAULT_ROBOT) or DEFAULT_ROBOT,
    )


# ----------------------------------------------------------------------------------------------
# endpoints


def _split_endpoint(ep: str) -> tuple[str, str, int | None, str]:
    """``tcp/127.0.0.1:7447#iface=lo`` -> ("tcp", "127.0.0.1", 7447, "#iface=lo")."""
    proto, _, rest = ep.partition("/")
    cut = min([i for i in (rest.find("?"), rest.find("#")) if i >= 0], default=len(rest))
    addr, meta = rest[:cut], rest[cut:]
    host, sep, port = addr.rpartition(":")
    if not sep or not port.isdigit():
        return proto, addr, None, meta
    return proto, host, int(port), meta


def _ephemeral(ep: str) -> str:
    proto, host, _port, meta = _split_endpoint(ep)
    return f"{proto}/{host}:0{meta}"


def _port_busy(ep: str) -> bool:
    """Whether a TCP/TLS listen endpoint's port is taken on this host (a bind probe)."""
    proto, host, port, _ = _split_endpoint(ep)
    if proto not in ("tcp", "tls", "ws") or not port:
        return False
    h = host.strip("[]")
    family = socket.AF_INET6 if ":" in h else socket.AF_INET
    if h == "localhost":
        h = "127.0.0.1"
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as Zenoh (tokio) binds
            s.bind((h, port))
    except OSError as e:
        return e.errno == errno.EADDRINUSE
    return False


def _same_listener(listen_ep: str, connect_ep: str) -> bool:
    """A connect endpoint that would reach our own listener (don't connect to yourself)."""
    lp, lh, lport, _ = _split_endpoint(listen_ep)
    cp, ch, cport, _ = _split_endpoint(connect_ep)
    if lp != cp or lport is None or lport != cport or lport == 0:
        return False
    return lh == ch or lh in _WILDCARD_HOSTS and ch in _LOOPBACK_HOSTS | _WILDCARD_HOSTS or (
        lh in _LOOPBACK_HOSTS and ch in _LOOPBACK_HOSTS)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now (for tests and benches)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


# ----------------------------------------------------------------------------------------------
# sessions


def _file_sets(conf: zenoh.Config, path: str, kind: type) -> bool:
    try:
        value = json.loads(conf.get_json(path))
    except Exception:  # unknown key in this zenoh version
        return False
    return isinstance(value, kind)


def build_zenoh_config(cfg: BusConfig, listen: tuple[str, ...] | None = None,
                       connect: tuple[str, ...] | None = None) -> zenoh.Config:
    """The zenoh.Config of ``cfg`` (file first, then our settings; explicit fields win over the
    file, the file wins over our defaults). ``listen``/``connect`` override the endpoint lists."""
    conf = zenoh.Config.from_file(str(cfg.config_file)) if cfg.config_file else zenoh.Config()
    has_file = cfg.config_file is not None

    def put(path: str, value: Any, explicit: bool, file_kind: type) -> None:
        if has_file and not explicit and _file_sets(conf, path, file_kind):
            return  # the file says so and the flag was not given
        conf.insert_json5(path, json.dumps(value))

    put("mode", cfg.mode, cfg.mode != _DEFAULTS.mode, str)
    put("scouting/multicast/enabled", cfg.multicast_scouting,
        cfg.multicast_scouting != _DEFAULTS.multicast_scouting, bool)
    lst = list(cfg.listen if listen is None else listen)
    con = list(cfg.connect if connect is None else connect)
    explicit_listen = listen is not None or cfg.listen != _DEFAULTS.listen
    if effective_mode(conf) == "client" and not explicit_listen:
        lst = []  # a client does not listen (unless told to)
        explicit_listen = True
    put("listen/endpoints", lst, explicit_listen, list)
    put("connect/endpoints", con, connect is not None or cfg.connect != _DEFAULTS.connect, list)
    lease_ms = int(round(cfg.lease_s * 1000))
    conf.insert_json5("transport/link/tx/lease", json.dumps(lease_ms))
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    return conf


def effective_mode(conf: zenoh.Config) -> str:
    """The mode a zenoh.Config will open in ("peer" when unset)."""
    try:
        mode = json.loads(conf.get_json("mode"))
    except Exception:
        return "peer"
    return mode if isinstance(mode, str) else "peer"


def _endpoints_of(conf: zenoh.Config, path: str) -> list[str]:
    try:
        value = json.loads(conf.get_json(path))
    except Exception:
        return []
    return list(value) if isinstance(value, list) else []


def resolve_endpoints(cfg: BusConfig) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The (listen, connect) endpoints a session of ``cfg`` opened now would use: the
    configuration's (flags, file or defaults), with each busy listen endpoint replaced by an
    ephemeral port of the same host (shared_listen) and connect endpoints that are our own
    listeners dropped (no connection to oneself)."""
    conf = build_zenoh_config(cfg)
    if effective_mode(conf) != "peer":
        return tuple(_endpoints_of(conf, "listen/endpoints")), tuple(_endpoints_of(conf, "connect/endpoints"))
    listen = _endpoints_of(conf, "listen/endpoints")
    connect = _endpoints_of(conf, "connect/endpoints")
    if cfg.shared_listen:
        listen = [_ephemeral(ep) if _port_busy(ep) else ep for ep in listen]
    owned = [ep for ep in listen if _split_endpoint(ep)[2]]
    connect = [c for c in connect if not any(_same_listener(ep, c) for ep in owned)]
    return tuple(listen), tuple(connect)


def _open(cfg: BusConfig) -> tuple[zenoh.Session, tuple[str, ...], tuple[str, ...]]:
    last: Exception | None = None
    for _attempt in range(3):
        listen, connect = resolve_endpoints(cfg)
        conf = build_zenoh_config(cfg, listen=listen, connect=connect)
        try:
            return zenoh.open(conf), listen, connect
        except zenoh.ZError as e:  # lost a race for a port between the probe and the bind: again
            last = e
            if effective_mode(conf) != "peer" or not cfg.shared_listen or "in use" not in str(e).lower():
                raise
    assert last is not None
    raise last


def open_session(cfg: BusConfig | None = None) -> zenoh.Session:
    """Open a Zenoh session for ``cfg`` (default: BusConfig()) with the endpoints of
    :func:`resolve_endpoints`. The caller closes it (``with open_session(cfg) as s:``)."""
    return _open(cfg or BusConfig())[0]


# ----------------------------------------------------------------------------------------------
# BusNode

_INLINE = threading.local()
_encode_fast = _ENCODER.encode
_PUT = zenoh.SampleKind.PUT


class BusPublisher:
    """A typed publisher on one topic of one robot: ``put(msg)`` checks the message's type and
    robot, encodes and publishes. ``next_seq()`` hands out this publisher's sequence numbers."""

    __slots__ = ("topic", "key", "robot", "msg_type", "_pub", "_seq", "count")

    def __init__(self, pub: zenoh.Publisher, topic: str, key_expr: str, robot: str, msg_type: type):
        self._pub = pub
        self.topic = topic
        self.key = key_expr
        self.robot = robot
        self.msg_type = msg_type
        self._seq = 0
        self.count = 0

    def next_seq(self) -> int:
        """The next sequence number of this publisher (0, 1, 2, ...)."""
        s = self._seq
        self._seq = s + 1
        return s

    def put(self, msg: Message) -> None:
        """Publish a message (must be of this topic's type and for this node's robot)."""
        if msg.__class__ is not self.msg_type:
            raise TypeError(f"{self.key} carries {self.msg_type.__name__} messages, not {type(msg).__name__}")
        if msg.robot != self.robot:
            raise ValueError(f"{self.key}: message is for robot {msg.robot!r}, this publisher's is {self.robot!r}")
        try:
            data = _encode_fast(msg)
        except Exception:
            data = encode(msg)  # raises BadMessage with the reason
        self._pub.put(data)
        self.count += 1

    def put_bytes(self, data: bytes) -> None:
        """Publish raw bytes (tests and tools only: nothing is checked)."""
        self._pub.put(data)

    @property
    def matching(self) -> bool:
        """Whether a subscriber currently matches this publisher (its declaration has arrived)."""
        # zenoh 1.10 returns a MatchingStatus object here (its stub says bool): read .matching
        status = self._pub.matching_status
        return bool(getattr(status, "matching", status))

    def wait_matching(self, timeout_s: float = 5.0) -> bool:
        """Wait until a subscriber matches (messages put before that are lost); True if so."""
        deadline = time.monotonic() + timeout_s
        while not self.matching:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.001)
        return True

    def undeclare(self) -> None:
        self._pub.undeclare()


# Control-plane topics are sent reliably with back-pressure (BLOCK) at real-time priority; the
# high-rate observation topics may drop under congestion (DROP) rather than slow the loop.
_QOS: dict[str, tuple[zenoh.CongestionControl, zenoh.Priority]] = {
    "state": (zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME),
    "command": (zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME),
    "ops": (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH),
    "reference": (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH),
    "active_reference": (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH),
    "pilot": (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH),
    "events": (zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA_HIGH),
    "telemetry": (zenoh.CongestionControl.DROP, zenoh.Priority.DATA),
    "truth": (zenoh.CongestionControl.DROP, zenoh.Priority.DATA_LOW),
}


def _close_all(session: zenoh.Session, declared: list[Any]) -> None:
    while declared:
        obj = declared.pop()
        try:
            obj.undeclare()
        except Exception:  # already undeclared or session gone
            pass
    try:
        if not session.is_closed():
            session.close()
    except Exception:  # pragma: no cover
        pass


class BusNode:
    """One process's membership of the bus for one robot: owns a Zenoh session and closes
    everything it declared on ``close()`` / ``with`` exit (and at interpreter exit, as a safety
    net).

    Subscriptions decode with the codec; a bad payload (garbage, wrong version, NaN, wrong type,
    a message for another robot, ...) is counted in ``bad_counts[topic]``, reported to
    ``on_bad(topic, reason)`` and dropped; exceptions of user callbacks are counted in
    ``error_counts[topic]``, logged and reported to ``on_error(topic, exc)``. Nothing ever raises
    into Zenoh's threads.
    """

    def __init__(
        self,
        cfg: BusConfig | None = None,
        *,
        robot: str | None = None,
        on_bad: Callable[[str, str], None] | None = None,
        on_error: Callable[[str, BaseException], None] | None = None,
    ):
        self.cfg = cfg or BusConfig()
        self.robot = validate_robot_name(robot if robot is not None else self.cfg.robot)
        self.on_bad = on_bad
        self.on_error = on_error
        self.bad_counts: collections.Counter[str] = collections.Counter()
        self.error_counts: collections.Counter[str] = collections.Counter()
        self.last_bad: dict[str, str] = {}
        self._lock = threading.Lock()
        self._declared: list[Any] = []
        self._alive: dict[str, bool] = {}
        self.session, self.listen_endpoints, self.connect_endpoints = _open(self.cfg)
        self._finalizer = weakref.finalize(self, _close_all, self.session, self._declared)
        # Python joins non-daemon threads (those of indirect Zenoh callbacks among them) *before*
        # atexit handlers run, so the safety net must run at that earlier hook to let the
        # interpreter exit when a node was not closed.
        _at_thread_exit(self._finalizer)

    # -- lifecycle ------------------------------------------------------------------------------

    def __enter__(self) -> BusNode:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare everything this node declared and close its session (idempotent)."""
        self._finalizer()

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    def key(self, topic: str) -> str:
        """This robot's key for ``topic``."""
        return key(self.robot, topic)

    def zid(self) -> str:
        return str(self.session.zid())

    def peers(self) -> list[str]:
        """Zenoh ids of the peers this session is directly connected to."""
        return [str(z) for z in self.session.info.peers_zid()]

    def wait_for_peers(self, n: int = 1, timeout_s: float = 5.0) -> bool:
        """Wait until at least ``n`` peers are connected; True if so within the timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if len(self.peers()) >= n:
                return True
            time.sleep(0.005)
        return len(self.peers()) >= n

    # -- bad messages and callback errors --------------------------------------------------------

    def _bad(self, topic: str, reason: str) -> None:
        with self._lock:
            self.bad_counts[topic] += 1
            self.last_bad[topic] = reason
        hook = self.on_bad
        if hook is not None:
            try:
                hook(topic, reason)
            except Exception:
                log.exception("on_bad hook failed for %s", topic)

    def _error(self, topic: str, exc: BaseException) -> None:
        with self._lock:
            self.error_counts[topic] += 1
        log.error("callback for %s raised %s: %s", self.key(topic), type(exc).__name__, exc, exc_info=exc)
        hook = self.on_error
        if hook is not None:
            try:
                hook(topic, exc)
            except Exception:
                log.exception("on_error hook failed for %s", topic)

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("BusNode is closed")

    def _track(self, obj: Any) -> Any:
        self._check_open()
        self._declared.append(obj)
        return obj

    @staticmethod
    def _handler(fn: Callable[[Any], None], inline: bool) -> Any:
        # inline: run on Zenoh's network thread (no Python thread, lowest latency); otherwise
        # Zenoh runs the callback on a Python thread of its own ("indirect")
        return zenoh.handlers.Callback(fn, indirect=False) if inline else fn

    # -- publish / subscribe ---------------------------------------------------------------------

    def publisher(self, topic: str, *, express: bool = False) -> BusPublisher:
        """A typed publisher for this robot's ``topic`` (``express``: send without batching)."""
        self._check_open()
        validate_topic(topic)
        if topic not in _QOS:
            raise BadKey(f"{topic!r} is not a publish/subscribe topic (use queryable/query)")
        cc, prio = _QOS[topic]
        k = self.key(topic)
        pub = self._track(self.session.declare_publisher(k, congestion_control=cc, priority=prio, express=express))
        return BusPublisher(pub, topic, k, self.robot, TOPIC_TYPES[topic])

    def subscribe(
        self,
        topic: str,
        callback: Callable[[Any], None],
        expected_type: type | None = None,
        *,
        inline: bool = True,
    ) -> zenoh.Subscriber:
        """Subscribe to this robot's ``topic``: ``callback(msg)`` gets each valid message.

        ``expected_type``: default the topic's type (keys.TOPIC_TYPES). ``inline`` (default):
        the callback runs on Zenoh's network thread (lowest latency, no extra thread); it must
        not block (no ``query()``, no long sleeps or locks). ``inline=False`` runs callbacks on a
        Python thread of their own."""
        self._check_open()
        validate_topic(topic)
        expected = expected_type or TOPIC_TYPES[topic]
        robot = self.robot
        bad = self._bad
        error = self._error

        def on_sample(sample: zenoh.Sample) -> None:
            # the hot path: one copy out of Zenoh, one C-level decode, one comparison
            try:
                msg = decode(sample.payload.to_bytes(), expected)
            except BadMessage as e:
                bad(topic, "delete sample (no payload)" if sample.kind != _PUT else e.reason)
                return
            except Exception as e:  # pragma: no cover - decode raises BadMessage only
                bad(topic, f"undecodable: {type(e).__name__}: {e}")
                return
            if msg.robot != robot:
                bad(topic, f"robot: message is for robot {msg.robot!r}, this node serves {robot!r}")
                return
            _INLINE.active = inline
            try:
                callback(msg)
            except BadMessage as e:  # the receiver's own rule (this robot's joint count): refused
                bad(topic, e.reason)
            except BaseException as e:  # never into zenoh's thread
                error(topic, e)
            finally:
                _INLINE.active = False

        return self._track(self.session.declare_subscriber(self.key(topic), self._handler(on_sample, inline)))

    # -- query / queryable -----------------------------------------------------------------------

    def queryable(
        self,
        topic: str,
        handler: Callable[[Any], Message],
        *,
        inline: bool = False,
    ) -> zenoh.Queryable:
        """Answer queries on this robot's ``topic`` (``params``): ``handler(request) -> reply``.

        A bad request is counted (bad_counts) and answered with an error reply carrying the
        reason; a handler exception is counted (error_counts) and answered with an error reply.
        By default the handler runs on a Python thread of its own (it may take its time)."""
        self._check_open()
        validate_topic(topic)
        if topic not in REPLY_TYPES:
            raise BadKey(f"{topic!r} is not a query topic (query topics: {', '.join(REPLY_TYPES)})")
        req_type, rep_type = TOPIC_TYPES[topic], REPLY_TYPES[topic]
        k = self.key(topic)
        robot = self.robot

        def on_query(query: zenoh.Query) -> None:
            with query:
                try:
                    payload = query.payload
                    if payload is None:
                        raise BadMessage("query without a payload")
                    req = decode(payload.to_bytes(), req_type)
                    if req.robot != robot:
                        raise BadMessage(f"robot: request is for robot {req.robot!r}, this node serves {robot!r}")
                except BadMessage as e:
                    self._bad(topic, e.reason)
                    _reply_err(query, f"bad request: {e.reason}")
                    return
                try:
                    reply = handler(req)
                    if reply.__class__ is not rep_type:
                        raise TypeError(f"handler returned {type(reply).__name__}, expected {rep_type.__name__}")
                    query.reply(k, encode(reply))
                except BaseException as e:
                    self._error(topic, e)
                    _reply_err(query, f"handler error: {type(e).__name__}: {e}")

        return self._track(self.session.declare_queryable(k, self._handler(on_query, inline)))

    def query(self, topic: str, request: Message, timeout_s: float = 2.0) -> Message:
        """Send ``request`` to this robot's ``topic`` queryable and return its (decoded) reply.

        Raises TimeoutError when nobody answers in time, BadMessage when the reply is invalid or
        the queryable refused the request (its reason in the message). Must not be called from
        an inline callback (it would stall Zenoh's network thread until the timeout)."""
        if getattr(_INLINE, "active", False):
            raise RuntimeError("BusNode.query() called from an inline callback: it would block Zenoh's "
                               "network thread; subscribe with inline=False or query from another thread")
        self._check_open()
        validate_topic(topic)
        if topic not in REPLY_TYPES:
            raise BadKey(f"{topic!r} is not a query topic")
        if request.__class__ is not TOPIC_TYPES[topic]:
            raise TypeError(f"{topic} queries carry {TOPIC_TYPES[topic].__name__}, not {type(request).__name__}")
        if request.robot != self.robot:
            raise ValueError(f"request is for robot {request.robot!r}, this node serves {self.robot!r}")
        k = self.key(topic)
        replies = self.session.get(k, payload=encode(request), timeout=timeout_s)
        err: str | None = None
        for reply in replies:
            ok = reply.ok
            if ok is not None:
                msg = decode(ok.payload.to_bytes(), REPLY_TYPES[topic])
                if msg.robot != self.robot:
                    raise BadMessage(f"robot: reply is for robot {msg.robot!r}, this node serves {self.robot!r}")
                return msg
            e = reply.err
            if e is not None and err is None:
                err = e.payload.to_bytes().decode("utf-8", "replace")
        # Zenoh answers a query whose time ran out with an error reply of its own, "Timeout"
        # (a busy queryable, a loaded machine): that is no answer, not a refusal
        if err is not None and err.strip() != ZENOH_TIMEOUT:
            raise BadMessage(f"{k}: {err}")
        raise TimeoutError(f"no reply on {k} within {timeout_s} s")

    # -- liveliness ------------------------------------------------------------------------------

    def declare_alive(self, role: str) -> zenoh.LivelinessToken:
        """Declare this process alive as ``role`` (plant, rig, controller, server): a liveliness
        token on ``uvms/@v1/<robot>/alive/<role>``, withdrawn on close (or when the process dies)."""
        self._check_open()
        validate_role(role)
        return self._track(self.session.liveliness().declare_token(alive_key(self.robot, role)))

    def watch_alive(self, role: str, on_change: Callable[[str, bool], None] | None = None) -> zenoh.Subscriber:
        """Watch ``role`` (or ``"*"``: every role) of this robot: ``on_change(role, alive)`` on
        each appearance (True) and disappearance (False); tokens already present are reported at
        once (history). ``is_alive(role)`` gives the current view. Runs inline: do not block."""
        self._check_open()
        pattern = alive_pattern(self.robot, role)
        robot = self.robot

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                _robot, r = parse_alive_key(sample.key_expr, robot)
            except BadKey as e:
                self._bad("alive", str(e))
                return
            alive = sample.kind == _PUT
            with self._lock:
                self._alive[r] = alive
            if on_change is not None:
                _INLINE.active = True
                try:
                    on_change(r, alive)
                except BaseException as e:
                    self._error("alive", e)
                finally:
                    _INLINE.active = False

        handler = self._handler(on_sample, True)
        return self._track(self.session.liveliness().declare_subscriber(pattern, handler, history=True))

    def is_alive(self, role: str) -> bool:
        """The last known liveliness of ``role`` (needs a ``watch_alive`` covering it)."""
        with self._lock:
            return self._alive.get(role, False)

    def alive_roles(self) -> set[str]:
        """Roles currently seen alive (by the ``watch_alive`` subscriptions)."""
        with self._lock:
            return {r for r, a in self._alive.items() if a}


def _at_thread_exit(fn: Callable[[], Any]) -> None:
    register = getattr(threading, "_register_atexit", None)
    if register is not None:
        try:
            register(fn)
        except RuntimeError:  # interpreter shutting down
            pass


def _reply_err(query: zenoh.Query, text: str) -> None:
    try:
        query.reply_err(text.encode("utf-8"))
    except Exception:  # the querier may be gone
        log.debug("could not send an error reply", exc_info=True)


