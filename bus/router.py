"""A Zenoh router for the bus: ``python -m uvms.bus.router --zenoh-config FILE``.

The secured multi-host shape (docs/bus.md, "Security"): one router on the vehicle computer holds
the TLS listener, the user/password dictionary and the access-control file; every uvms process is
a *client* of it (``--zenoh-config`` with ``mode: "client"``), so every message passes the one
place that authenticates its sender and filters it. Clients never talk to each other directly.
``zenohd -c FILE`` (Eclipse Zenoh's own router) reads the same file; this module exists so that a
uvms install needs nothing but its Python environment.
"""

from __future__ import annotations

import argparse
import json
import threading
from pathlib import Path

import zenoh

from uvms.bus.signals import on_stop_signals

__all__ = ["router_config", "open_router", "main"]


def router_config(path: str | Path) -> zenoh.Config:
    """The zenoh.Config of a router file: the file as written, ``mode`` "router" unless the file
    says otherwise (without ``listen`` Zenoh's router default applies: tcp/[::]:7447)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--zenoh-config: no such file {str(path)!r}")
    conf = zenoh.Config.from_file(str(p))
    try:
        mode = json.loads(conf.get_json("mode"))
    except Exception:
        mode = None
    if not isinstance(mode, str):
        conf.insert_json5("mode", '"router"')
    return conf


def open_router(path: str | Path) -> zenoh.Session:
    """Open the router of ``path`` (the caller closes it)."""
    return zenoh.open(router_config(path))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m uvms.bus.router",
                                 description="a Zenoh router for the uvms bus (TLS, user/password, access control)")
    ap.add_argument("--zenoh-config", metavar="FILE", required=True,
                    help="the router's Zenoh JSON5 file, e.g. docs/zenoh/router.json5")
    args = ap.parse_args(argv)
    try:
        conf = router_config(args.zenoh_config)
    except ValueError as e:
        ap.error(str(e))
    done = threading.Event()
    on_stop_signals(done.set)
    with zenoh.open(conf) as session:
        print(f"uvms router {session.zid()}: listening on {json.loads(conf.get_json('listen/endpoints'))}",
              flush=True)
        done.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
