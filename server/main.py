"""Run one console: ``python -m uvms.server --description FILE [bus flags] [--port N]``.

Joins the bus (``server.node``), starts viser on 127.0.0.1 (``server.scene``), the live recorder
(``server.recorder``) and the web application (``server.app``) under uvicorn behind the security
layer (``server.security``: the users file, sessions, the pilot lease, the audit log), prints
``uvms console: http://HOST:PORT/`` once the port is listening, and stops everything on SIGINT
or SIGTERM. On a first start (no users file) it creates the file with user ``admin`` and prints
its one-time password first (``uvms console: first start: ...``).
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import ssl
import sys
from pathlib import Path

from uvms.core.argtypes import int_at_least, positive_seconds

__all__ = ["main", "parser", "serve", "add_security_arguments", "check_security_arguments",
           "security_argv", "SECURITY_FLAGS", "SNDBUF_BYTES", "AUDIT_MAX_BYTES", "AUDIT_KEEP"]

#: kernel send buffer of each client connection, bytes (about 2 s of telemetry frames)
SNDBUF_BYTES = 256 * 1024
#: the audit file is rotated when a line would take it past this size, bytes (--audit-max-bytes)
AUDIT_MAX_BYTES = 10 * 1024 * 1024
#: rotated audit files kept (--audit-keep): FILE.1 (the newest) to FILE.5
AUDIT_KEEP = 5


def serve(bus, desc, *, host: str = "127.0.0.1", port: int = 0, recordings_dir: Path | None = None,
          viser: bool = True, frame_hz: float = 50.0, record: bool = True, stream=sys.stdout,
          users_file: Path | None = None, audit_file: Path = Path("runs/audit.jsonl"), lease_s: float = 3.0,
          takeover_s: float = 15.0, allowed_origins: tuple[str, ...] = (), secure_cookies: bool = False,
          allowed_hosts: tuple[str, ...] = (), certfile: Path | None = None, keyfile: Path | None = None,
          audit_max_bytes: int = AUDIT_MAX_BYTES, audit_keep: int = AUDIT_KEEP,
          record_part_s: float = 600.0, ws_compression: bool = False) -> int:
    """Serve one console until SIGINT/SIGTERM (module docstring). With ``certfile`` (and
    ``keyfile``) it speaks HTTPS itself: the session cookie is then Secure and every answer
    carries Strict-Transport-Security. ``ws_compression``: offer permessage-deflate on the
    websockets (off by default: it compresses every frame once per client, on the console's one
    CPU; docs/console.md, "The figures")."""
    import uvicorn

    from uvms.bus.messages import EFFORT_STATES

    from .app import create_app
    from .audit import AuditLog
    from .auth import UserStore, default_users_path
    from .node import ConsoleBus
    from .security import Security

    users = UserStore(users_file or default_users_path())
    first = users.ensure_first_admin()
    if first is not None:
        print(f'uvms console: first start: created user "admin" with one-time password {first} ({users.path}); '
              "log in and choose a new one", file=stream, flush=True)
    audit = AuditLog(audit_file, max_bytes=audit_max_bytes, backups=audit_keep)
    tls = certfile is not None
    console = ConsoleBus(bus, desc)

    def armed() -> bool:
        tel = console.telemetry
        # every state in which the controller sends effort (approach: the recovery move; hold)
        return tel is not None and tel.controller_state in EFFORT_STATES

    sec = Security(users, audit, lease_s=lease_s, request_s=takeover_s, secure_cookies=secure_cookies or tls,
                   allowed_origins=allowed_origins, bind_host=host, allowed_hosts=allowed_hosts,
                   sim_time=console.sim_time, armed=armed, on_lease_change=console.pilot_changed,
                   disarm=lambda by, lease, wait: console.send_op("disarm", by, wait_s=3.0 if wait else 0.0,
                                                                  lease=lease))
    audit.add_listener(console.notify_audit)
    console.run_pilot(sec.tick)
    scene = None
    recorder = None
    try:
        viser_port = None
        if viser:
            from .scene import Scene

            scene = Scene(console)
            viser_port = scene.port
        if record and recordings_dir is not None:
            from .recorder import LiveRecorder

            recorder = LiveRecorder(console, Path(recordings_dir), part_s=record_part_s)
        app = create_app(console, sec, recordings_dir=Path(recordings_dir) if recordings_dir else None,
                         viser_port=viser_port, frame_hz=frame_hz, scene=scene, recorder=recorder)
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # accepted sockets inherit it: a client that stops reading holds at most this much in the
        # kernel (then its own queue drops its oldest frames) instead of megabytes of stale frames
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF_BYTES)
        sock.bind((host, port))
        sock.listen(128)
        bound = sock.getsockname()[1]
        config = uvicorn.Config(app, log_level="warning", ws="websockets-sansio", lifespan="on",
                                timeout_graceful_shutdown=2, ws_per_message_deflate=ws_compression,
                                ssl_certfile=str(certfile) if tls else None,
                                ssl_keyfile=str(keyfile) if tls and keyfile is not None else None)
        server = _Server(config)
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else f"[{host}]" if ":" in host else host
        print(f"uvms console: {'https' if tls else 'http'}://{shown}:{bound}/", file=stream, flush=True)
        server.run(sockets=[sock])
    finally:
        if recorder is not None:
            recorder.close()
        if scene is not None:
            scene.close()
        sec.wait_expiry_disarms(5.0)  # a disarm after a lease expiry is audited with its verdict
        console.close()
        audit.close()
    return 0


class _Server:
    """uvicorn's Server, stopping on SIGINT/SIGTERM without re-raising the signal afterwards
    (uvicorn does, which would kill the process before the recorder closes its file)."""

    def __new__(cls, config):
        import contextlib
        import signal
        import threading

        import uvicorn

        class Server(uvicorn.Server):
            @contextlib.contextmanager
            def capture_signals(self):
                if threading.current_thread() is not threading.main_thread():
                    yield
                    return
                def stop(sig, frame) -> None:
                    # never uvicorn's forced exit on a second signal: a Ctrl-C reaches this
                    # process twice (from the terminal's process group and from `uvms up`), and
                    # a forced exit cancels the shutdown half-way (a traceback, an open recording)
                    self.should_exit = True

                old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
                try:
                    yield
                finally:
                    for s, h in old.items():
                        signal.signal(s, h)

        return Server(config)


def parser() -> argparse.ArgumentParser:
    """The console's command line (``python -m uvms.server --help``)."""
    from uvms.bus.session import add_bus_arguments

    p = argparse.ArgumentParser(prog="python -m uvms.server", description="the uvms console (web server)")
    p.add_argument("--description", required=True, metavar="FILE|JSON",
                   help="the robot description written by the composition root (uvms.nodes.console_description)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0: any free port)")
    p.add_argument("--recordings", default="runs/live", metavar="DIR",
                   help="where live runs are recorded (default runs/live)")
    p.add_argument("--no-record", action="store_true", help="do not record live runs")
    p.add_argument("--record-part", type=_positive, default=600.0, metavar="S",
                   help="a live run is written in parts of S seconds of plant time, one recording id "
                        "(default 600; the Rerun SDK holds memory until a part is closed)")
    p.add_argument("--no-3d", action="store_true", help="no viser 3D view")
    p.add_argument("--frame-hz", type=float, default=50.0, help="telemetry frames per second (default 50)")
    p.add_argument("--ws-compression", action="store_true",
                   help="compress the telemetry frames (websocket permessage-deflate) for a thin link: "
                        "less bandwidth per client for more of the console's CPU, once per client and "
                        "frame (default off)")
    p.add_argument("--nice", default="auto", metavar="N|auto",
                   help="change this process's nice by N, -20..19 (default auto: -5 when the plant and "
                        "controller may run at SCHED_FIFO, so that they run above it and it above the "
                        "machine's ordinary work; +10 when they may not, so that it yields to them)")
    p.add_argument("--users", metavar="FILE", help="the users file (default $XDG_CONFIG_HOME/uvms/users.toml; "
                                                    "created with a one-time admin password when absent)")
    add_security_arguments(p)
    p.add_argument("--cpu", default="last", metavar="N|last|any",
                   help="run the console on this CPU only (default: the last one, when there are two "
                        "or more): it then never preempts the plant and controller on the others; "
                        "any: no pinning")
    add_bus_arguments(p)
    return p


#: the flags of add_security_arguments, by destination: ``uvms up`` hands these on (security_argv)
SECURITY_FLAGS = ("audit", "lease_s", "takeover_s", "allowed_origin", "secure_cookies", "allowed_host",
                  "certfile", "keyfile", "audit_max_bytes", "audit_keep")


def add_security_arguments(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """The console's security flags (the audit log, the pilot lease, origins, hosts, TLS): on the
    console's own command line and on ``uvms up``'s, which hands them on (security_argv)."""
    p.add_argument("--audit", default="runs/audit.jsonl", metavar="FILE",
                   help="the append-only audit log, JSON lines (default runs/audit.jsonl)")
    p.add_argument("--lease-s", type=_positive, default=3.0, metavar="S",
                   help="a pilot lease not renewed for S seconds expires and the robot is disarmed (default 3)")
    p.add_argument("--takeover-s", type=_positive, default=15.0, metavar="S",
                   help="a takeover request the pilot does not answer within S seconds lapses; the pilot keeps "
                        "control (default 15)")
    p.add_argument("--allowed-origin", action="append", default=[], metavar="ORIGIN",
                   help="another origin (scheme://host[:port]) whose pages may use this console, e.g. a "
                        "reverse proxy's public address; repeatable")
    p.add_argument("--secure-cookies", action="store_true",
                   help="mark the session cookie Secure (behind a TLS reverse proxy; implied by --certfile)")
    p.add_argument("--allowed-host", action="append", default=[], metavar="NAME",
                   help="another name this console may be reached by (the Host header, without the port), "
                        "besides localhost, 127.0.0.1, [::1] and the --host address: a request naming any "
                        "other is refused (421, DNS rebinding); repeatable")
    p.add_argument("--certfile", metavar="PEM", help="serve HTTPS with this certificate (chain), PEM; the "
                                                    "cookie is then Secure and answers carry HSTS")
    p.add_argument("--keyfile", metavar="PEM", help="the private key of --certfile, PEM (unless in the certfile)")
    p.add_argument("--audit-max-bytes", type=_size, default=AUDIT_MAX_BYTES, metavar="N[k|M|G]",
                   help="rotate the audit file when a line would take it past N bytes: FILE -> FILE.1 -> ... "
                        "(default 10M; 0: never)")
    p.add_argument("--audit-keep", type=_count, default=AUDIT_KEEP, metavar="N",
                   help="rotated audit files kept, FILE.1 (newest) to FILE.N; older ones are deleted (default 5)")


def check_security_arguments(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse (``p.error``: exit 2 naming the flag and the rule) what the types cannot check."""
    for o in args.allowed_origin:
        if not o.startswith(("http://", "https://")) or o.rstrip("/").count("/") != 2:
            p.error(f"--allowed-origin {o!r}: scheme://host[:port], e.g. https://console.example.org")
    for h in args.allowed_host:
        if not h or "/" in h or " " in h or (":" in h and not h.startswith("[") and h.count(":") == 1):
            p.error(f"--allowed-host {h!r}: a host name or address without scheme or port, "
                    "e.g. console.example.org")
    if args.keyfile and not args.certfile:
        p.error("--keyfile: needs --certfile (the certificate it is the key of)")
    for flag in ("certfile", "keyfile"):
        f = getattr(args, flag)
        if f and not Path(f).is_file():
            p.error(f"--{flag} {f!r}: no such file")


def security_argv(args: argparse.Namespace) -> list[str]:
    """The security flags of ``args`` (parsed with add_security_arguments) as the console's
    command line gives them, for a process that starts the console (``uvms up``)."""
    out: list[str] = []
    for dest in SECURITY_FLAGS:
        flag = "--" + dest.replace("_", "-")
        v = getattr(args, dest)
        if isinstance(v, bool):
            out += [flag] if v else []
        elif isinstance(v, list):
            for item in v:
                out += [flag, str(item)]
        elif v is not None:
            out += [flag, repr(v) if isinstance(v, float) else str(v)]
    return out


def main(argv=None) -> int:
    from uvms.bus.sched import console_nice, cpu_set, parse_nice
    from uvms.bus.session import bus_config_from_args

    from .description import load_description

    p = parser()
    args = p.parse_args(argv)
    check_security_arguments(p, args)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    try:
        cpus = cpu_set(args.cpu)
    except ValueError as e:
        p.error(f"--cpu {args.cpu!r}: {e}")
    try:
        nice = parse_nice(args.nice)
    except ValueError as e:
        p.error(f"--nice {args.nice!r}: {e}")
    # below the control loops, above the machine's other work when the loops are real time
    # (bus/sched.py): a busy machine must not starve the pilot's telemetry and e-stop
    _, note = console_nice(nice)
    if note:
        print(f"uvms {note}", file=sys.stderr)
    if cpus is not None:
        os.sched_setaffinity(0, cpus)
    try:
        desc = load_description(args.description)
        bus = bus_config_from_args(args)
    except (OSError, ValueError) as e:
        print(f"uvms console: {e}", file=sys.stderr)
        return 2
    from .auth import UserError

    try:
        return serve(bus, desc, host=args.host, port=args.port, recordings_dir=Path(args.recordings),
                     viser=not args.no_3d, frame_hz=args.frame_hz, record=not args.no_record,
                     users_file=Path(args.users) if args.users else None, audit_file=Path(args.audit),
                     lease_s=args.lease_s, takeover_s=args.takeover_s, allowed_origins=tuple(args.allowed_origin),
                     secure_cookies=args.secure_cookies, allowed_hosts=tuple(args.allowed_host),
                     certfile=Path(args.certfile) if args.certfile else None,
                     keyfile=Path(args.keyfile) if args.keyfile else None,
                     audit_max_bytes=args.audit_max_bytes, audit_keep=args.audit_keep,
                     record_part_s=args.record_part, ws_compression=args.ws_compression)
    except UserError as e:  # a broken users file
        print(f"uvms console: {e}", file=sys.stderr)
        return 2
    except ssl.SSLError as e:  # a certificate and key that do not load or do not match
        print(f"uvms console: --certfile {args.certfile} / --keyfile {args.keyfile}: {e}", file=sys.stderr)
        return 2


def _size(text: str) -> int:
    """A size in bytes: ``N``, ``Nk``, ``NM`` or ``NG`` (powers of 1024)."""
    t = text.strip()
    scale = {"k": 1024, "m": 1024 ** 2, "g": 1024 ** 3}.get(t[-1:].lower(), 1)
    try:
        v = int(float(t[:-1] if scale > 1 else t) * scale)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a size in bytes (N, Nk, NM or NG), got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (0: never rotate), got {text!r}")
    return v


_count = int_at_least(1)


_positive = positive_seconds
