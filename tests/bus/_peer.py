"""A second OS process for the bus tests: ``python tests/bus/_peer.py <command> [options]``.

Commands (each prints ``ready`` once its declarations are made, then does its job):
  token    declare a liveliness token for --role and wait until killed (or stdin closes)
  publish  wait for a subscriber, publish --n State messages (seq 0..n-1), then wait for stdin
  events   publish an Event every --period-s (seq counting) until killed or stdin closes
  idle     just join the bus (the rendezvous holder in mesh tests) until killed or stdin closes
  params   answer params queries (get: the current params; set: accept keys under "performance.")

It imports only the bus package, like the real nodes will.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from uvms.bus.messages import Event, ParamsReply, State  # noqa: E402
from uvms.bus.session import BusConfig, BusNode  # noqa: E402


def _state(robot: str, i: int) -> State:
    return State(robot=robot, t_s=i * 1e-3, seq=i, step=i, p_world_vehicle_m=(0.0, 0.0, 0.0),
                 q_world_vehicle=(1.0, 0.0, 0.0, 0.0), nu_body=(0.0,) * 6, q_joints_rad=(0.1,) * 4,
                 qd_joints_radps=(0.0,) * 4, f_meas_N=0.5 + i * 1e-3)


def _wait_stdin_closed() -> None:
    try:
        sys.stdin.read()
    except Exception:
        pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("command", choices=("token", "publish", "events", "idle", "params"))
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--robot", default="uvms")
    ap.add_argument("--role", default="plant")
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--period-s", type=float, default=0.01)
    ap.add_argument("--source", default="peer")
    ap.add_argument("--config", default=None)
    args = ap.parse_args(argv)

    cfg = BusConfig.local(args.port, robot=args.robot)
    if args.config:
        cfg = BusConfig(connect=(), config_file=Path(args.config), robot=args.robot, shared_listen=False)
    with BusNode(cfg) as node:
        if args.command == "token":
            node.declare_alive(args.role)
            print("ready", flush=True)
            _wait_stdin_closed()
        elif args.command == "publish":
            pub = node.publisher("state")
            print("ready", flush=True)
            if not pub.wait_matching(10.0):
                print("no subscriber", flush=True)
                return 3
            for i in range(args.n):
                pub.put(_state(args.robot, pub.next_seq()))
            print("done", flush=True)
            _wait_stdin_closed()
        elif args.command == "events":
            pub = node.publisher("events")
            print("ready", flush=True)
            stop = threading.Event()
            threading.Thread(target=lambda: (_wait_stdin_closed(), stop.set()), daemon=True).start()
            while not stop.is_set():
                pub.put(Event(robot=args.robot, t_s=time.monotonic(), seq=pub.next_seq(), kind="tick",
                              severity="info", text="tick", source=args.source))
                stop.wait(args.period_s)
        elif args.command == "idle":
            print("ready", flush=True)
            _wait_stdin_closed()
        elif args.command == "params":
            params: dict = {"performance.force.rho_inf": 0.4, "controller.mode": "hardened"}

            def handle(req):
                if req.op == "get":
                    return ParamsReply(robot=args.robot, t_s=0.0, accepted=True, params=dict(params))
                bad = [f"{k}: not settable here" for k in req.changes if not k.startswith("performance.")]
                if bad:
                    return ParamsReply(robot=args.robot, t_s=0.0, accepted=False, reasons=bad, params=dict(params))
                params.update(req.changes)
                return ParamsReply(robot=args.robot, t_s=0.0, accepted=True, params=dict(params))

            node.queryable("params", handle)
            print("ready", flush=True)
            _wait_stdin_closed()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
