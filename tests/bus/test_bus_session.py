"""Real Zenoh sessions on loopback (no mocks): configuration, pub/sub with exact counts, queries,
bad messages, other robots, liveliness across processes, the rendezvous mesh of three processes."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import msgspec
import pytest
import zenoh
from bus_helpers import command, peer, state, wait_until

from uvms.bus import messages as M
from uvms.bus.codec import BadMessage, encode
from uvms.bus.session import (
    DEFAULT_ENDPOINT,
    BusConfig,
    BusNode,
    add_bus_arguments,
    build_zenoh_config,
    bus_config_from_args,
    free_port,
    open_session,
    resolve_endpoints,
)

ROOT = Path(__file__).resolve().parents[2]


def cfg_json(conf: zenoh.Config, path: str):
    return json.loads(conf.get_json(path))


# ----------------------------------------------------------------------------------------------
# configuration


def test_bus_config_defaults():
    c = BusConfig()
    assert (c.mode, c.connect, c.listen, c.config_file, c.multicast_scouting) == (
        "peer", (DEFAULT_ENDPOINT,), (DEFAULT_ENDPOINT,), None, False)
    assert DEFAULT_ENDPOINT == "tcp/127.0.0.1:7447"
    assert c.robot == "uvms" and c.lease_s == 1.0 and c.shared_listen
    assert BusConfig.local(1234).listen == BusConfig.local(1234).connect == ("tcp/127.0.0.1:1234",)


@pytest.mark.parametrize("kw,match", [
    ({"mode": "router"}, "mode"), ({"connect": "tcp/127.0.0.1:7447"}, "connect"), ({"listen": ("7447",)}, "listen"),
    ({"robot": "Bad/Robot"}, "robot"), ({"lease_s": 0.0}, "lease_s"), ({"mode": "client", "connect": ()}, "client"),
])
def test_bus_config_rejects(kw, match):
    with pytest.raises(ValueError, match=match):
        BusConfig(**kw)


def test_zenoh_config_built_from_defaults():
    conf = build_zenoh_config(BusConfig())
    assert cfg_json(conf, "mode") == "peer"
    assert cfg_json(conf, "scouting/multicast/enabled") is False
    assert cfg_json(conf, "listen/endpoints") == [DEFAULT_ENDPOINT]
    assert cfg_json(conf, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert cfg_json(conf, "transport/link/tx/lease") == 1000  # Zenoh's default is 10000
    assert cfg_json(conf, "transport/link/tx/keep_alive") == 4
    client = build_zenoh_config(BusConfig(mode="client", connect=("tcp/10.0.0.1:7447",)))
    assert cfg_json(client, "mode") == "client" and cfg_json(client, "listen/endpoints") == []


def test_config_file_and_explicit_fields(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.1.2.3:7447"] }, '
                 'scouting: { multicast: { enabled: true } }, /* json5 comment */ }')
    conf = build_zenoh_config(BusConfig(config_file=f))
    # the file wins over our defaults ...
    assert cfg_json(conf, "mode") == "client"
    assert cfg_json(conf, "connect/endpoints") == ["tcp/10.1.2.3:7447"]
    assert cfg_json(conf, "scouting/multicast/enabled") is True
    assert cfg_json(conf, "listen/endpoints") == []  # a client (by the file) does not listen
    assert resolve_endpoints(BusConfig(config_file=f)) == ((), ("tcp/10.1.2.3:7447",))
    # ... explicit fields win over the file
    conf = build_zenoh_config(BusConfig(config_file=f, connect=("tcp/10.9.9.9:7447",)))
    assert cfg_json(conf, "connect/endpoints") == ["tcp/10.9.9.9:7447"]
    f.write_text('{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:9"] } }')
    conf = build_zenoh_config(BusConfig(config_file=f, mode="client", connect=("tcp/10.9.9.9:7447",)))
    assert cfg_json(conf, "mode") == "client"
    assert cfg_json(build_zenoh_config(BusConfig(config_file=f)), "listen/endpoints") == ["tcp/127.0.0.1:9"]
    f.write_text("{ mode: ")
    with pytest.raises(Exception):
        build_zenoh_config(BusConfig(config_file=f))


def test_cli_flags(tmp_path):
    p = add_bus_arguments(argparse.ArgumentParser())
    cfg = bus_config_from_args(p.parse_args([]))
    assert cfg == BusConfig()
    f = tmp_path / "z.json5"
    f.write_text("{}")
    args = p.parse_args(["--connect", "tcp/10.0.0.2:7447", "--connect", "tls/10.0.0.3:7447", "--listen",
                         "tcp/0.0.0.0:7447", "--zenoh-config", str(f), "--robot", "rov-2", "--bus-mode", "client"])
    cfg = bus_config_from_args(args)
    assert cfg.connect == ("tcp/10.0.0.2:7447", "tls/10.0.0.3:7447") and cfg.listen == ("tcp/0.0.0.0:7447",)
    assert cfg.config_file == f and cfg.robot == "rov-2" and cfg.mode == "client"
    with pytest.raises(ValueError, match="no such file"):
        bus_config_from_args(p.parse_args(["--zenoh-config", str(tmp_path / "missing.json5")]))
    with pytest.raises(ValueError, match="robot"):
        bus_config_from_args(p.parse_args(["--robot", "ROV 2"]))


def test_rendezvous_endpoints(port):
    cfg = BusConfig.local(port)
    ep = f"tcp/127.0.0.1:{port}"
    # nobody holds the port: listen on it, do not connect to oneself
    assert resolve_endpoints(cfg) == ((ep,), ())
    with BusNode(cfg) as first:
        assert (first.listen_endpoints, first.connect_endpoints) == ((ep,), ())
        # the port is taken: an ephemeral port of the same host, and connect to the holder
        assert resolve_endpoints(cfg) == (("tcp/127.0.0.1:0",), (ep,))
        with BusNode(cfg) as second:
            assert second.connect_endpoints == (ep,)
            assert second.wait_for_peers(1) and first.wait_for_peers(1)
            assert second.peers() == [first.zid()]
    # a wildcard listener on the port counts as ourselves for a loopback connect
    wild = BusConfig(listen=(f"tcp/0.0.0.0:{port}",), connect=(ep,))
    assert resolve_endpoints(wild) == ((f"tcp/0.0.0.0:{port}",), ())
    # shared_listen off: a busy port is an error
    with open_session(cfg):
        with pytest.raises(zenoh.ZError, match="in use"):
            open_session(BusConfig.local(port, shared_listen=False))


def test_vehicle_shape_all_interfaces(port):
    """docs/bus.md multi-host shape 1: every vehicle process listens on all interfaces; the
    first holds the port, the next falls back to an ephemeral port on all interfaces."""
    cfg = BusConfig(listen=(f"tcp/0.0.0.0:{port}",), connect=(f"tcp/127.0.0.1:{port}",))
    with BusNode(cfg) as first, BusNode(cfg) as second:
        assert (first.listen_endpoints, first.connect_endpoints) == ((f"tcp/0.0.0.0:{port}",), ())
        assert second.listen_endpoints == ("tcp/0.0.0.0:0",)
        assert second.connect_endpoints == (f"tcp/127.0.0.1:{port}",)
        assert second.wait_for_peers(1) and second.peers() == [first.zid()]


def test_open_session_is_a_context_manager(port):
    with open_session(BusConfig.local(port)) as s:
        assert not s.is_closed()
    assert s.is_closed()


# ----------------------------------------------------------------------------------------------
# publish / subscribe


@pytest.fixture
def pair(port):
    with BusNode(BusConfig.local(port)) as a, BusNode(BusConfig.local(port)) as b:
        assert a.wait_for_peers(1) and b.wait_for_peers(1)
        yield a, b


def test_1000_states_exactly_once_in_order(pair):
    a, b = pair
    got: list[M.State] = []
    b.subscribe("state", got.append)
    pub = a.publisher("state")
    assert pub.wait_matching()
    N = 1000
    for _ in range(N):
        pub.put(state(i=pub.next_seq()))
    assert wait_until(lambda: len(got) >= N, 10.0), len(got)
    time.sleep(0.2)  # nothing more arrives
    assert [m.seq for m in got] == list(range(N))
    assert got[-1] == state(i=N - 1)
    assert pub.count == N and not b.bad_counts and not b.error_counts


def test_1000_states_from_another_process(port):
    with BusNode(BusConfig.local(port)) as node:
        got: list[int] = []
        node.subscribe("state", lambda m: got.append(m.seq))
        with peer("publish", "--port", str(port), "--n", "1000") as p:
            assert p.stdout.readline().strip() == "done"
            assert wait_until(lambda: len(got) >= 1000, 10.0), len(got)
            time.sleep(0.2)
        assert got == list(range(1000))
        assert not node.bad_counts


def test_garbage_and_bad_messages_are_counted_and_do_not_stop_the_good_ones(pair):
    a, b = pair
    got: list[int] = []
    reasons: list[tuple[str, str]] = []
    b.on_bad = lambda topic, reason: reasons.append((topic, reason))
    b.subscribe("state", lambda m: got.append(m.seq))
    pub = a.publisher("state")
    assert pub.wait_matching()
    bad_payloads = [b"\x00garbage", b"", encode(command()), msgspec.msgpack.encode({"msg": "state", "v": 2}),
                    encode(state(f_meas_N=float("nan")))]
    n_bad = 0
    for i in range(100):
        pub.put(state(i=i))
        if i % 3 == 0:
            pub.put_bytes(bad_payloads[n_bad % len(bad_payloads)])
            n_bad += 1
    assert n_bad == 34
    assert wait_until(lambda: len(got) >= 100 and b.bad_counts["state"] >= n_bad, 10.0)
    time.sleep(0.2)
    assert got == list(range(100))
    assert b.bad_counts == {"state": n_bad} and len(reasons) == n_bad
    texts = {r for _, r in reasons}
    assert "expected a State message, got a Command message" in texts
    assert "unsupported protocol version 2, expected 1" in texts
    assert "f_meas_N is NaN" in texts
    assert any(t.startswith("not a bus message") for t in texts)


def test_a_message_for_another_robot_is_rejected(port):
    with BusNode(BusConfig.local(port, robot="rov-1")) as a, BusNode(BusConfig.local(port, robot="rov-1")) as b, \
            BusNode(BusConfig.local(port, robot="rov-2")) as other:
        for n in (a, b, other):
            assert n.wait_for_peers(2)
        got: list[M.State] = []
        reasons: list[str] = []
        b.on_bad = lambda topic, reason: reasons.append(reason)
        b.subscribe("state", got.append)
        pub = a.publisher("state")
        assert pub.wait_matching()
        # a payload for rov-2 on rov-1's key
        pub.put_bytes(encode(state(robot="rov-2", i=0)))
        # rov-2's own traffic never reaches rov-1's subscriber (another key)
        other_pub = other.publisher("state")
        other_pub.put(state(robot="rov-2", i=1))
        pub.put(state(robot="rov-1", i=2))
        assert wait_until(lambda: len(got) >= 1 and b.bad_counts["state"] >= 1, 5.0)
        time.sleep(0.2)
        assert [m.seq for m in got] == [2]
        assert b.bad_counts == {"state": 1}
        assert reasons == ["robot: message is for robot 'rov-2', this node serves 'rov-1'"]
        # and our publishers refuse to send it in the first place
        with pytest.raises(ValueError, match="for robot 'rov-2'"):
            pub.put(state(robot="rov-2"))
        with pytest.raises(TypeError, match="carries State messages, not Command"):
            pub.put(command(robot="rov-1"))


def test_callback_exceptions_are_counted_and_never_stop_delivery(pair):
    a, b = pair
    got: list[int] = []
    errors: list[str] = []
    b.on_error = lambda topic, exc: errors.append(f"{topic}: {exc}")

    def cb(m):
        if m.seq % 2:
            raise RuntimeError(f"odd {m.seq}")
        got.append(m.seq)

    b.subscribe("state", cb)
    pub = a.publisher("state")
    assert pub.wait_matching()
    for i in range(20):
        pub.put(state(i=i))
    assert wait_until(lambda: len(got) == 10 and b.error_counts["state"] == 10, 5.0)
    assert got == list(range(0, 20, 2)) and errors[0] == "state: odd 1"


def test_every_pubsub_topic_round_trips(pair):
    a, b = pair
    msgs = {
        "state": state(), "command": command(),
        "telemetry": M.Telemetry(robot="uvms", t_s=0.0, e=(0.0,) * 6, rho=(1.0,) * 6, lo=(-1.0,) * 6, hi=(1.0,) * 6,
                                 xi=(0.0,) * 6, e_zeta=(0.0,) * 10, rho_zeta=(1.0,) * 10, f_filt_N=0.5, breach=False,
                                 controller_state="armed", loop_rate_hz=1000.0),
        "truth": M.Truth(robot="uvms", t_s=0.0, f_true_N=1.0, p_world_tool_m=(0.0, 0.0, 0.0), e_true=(0.0,) * 6,
                         u_thrust_N=(0.0,) * 8, current_world_mps=(0.1, 0.0, 0.0)),
        "reference": M.Reference(robot="uvms", t_s=0.0, path=M.LinePath()),
        "ops": M.Ops(robot="uvms", t_s=0.0, op="estop", by="pilot", lease="L-7"),
        "pilot": M.Pilot(robot="uvms", t_s=0.0, holder="alice", lease="L-7", ttl_s=3.0),
        "events": M.Event(robot="uvms", t_s=0.0, kind="watchdog", severity="alarm", text="commands stale", source="plant"),
    }
    got: dict[str, list] = {t: [] for t in msgs}
    for t in msgs:
        b.subscribe(t, got[t].append)
    pubs = {t: a.publisher(t) for t in msgs}
    for t, m in msgs.items():
        assert pubs[t].wait_matching()
        pubs[t].put(m)
    assert wait_until(lambda: all(got[t] for t in msgs), 5.0)
    assert {t: v for t, v in got.items()} == {t: [m] for t, m in msgs.items()}


# ----------------------------------------------------------------------------------------------
# query / queryable


def test_query_gets_the_queryables_reply(pair):
    a, b = pair
    params = {"performance.force.rho_inf": 0.4}
    seen: list[M.ParamsRequest] = []

    def handle(req: M.ParamsRequest) -> M.ParamsReply:
        seen.append(req)
        if req.op == "set":
            if any(not k.startswith("performance.") for k in req.changes):
                return M.ParamsReply(robot="uvms", t_s=1.0, accepted=False, reasons=["controller.mode: locked while armed"],
                                     params=dict(params))
            params.update(req.changes)
        return M.ParamsReply(robot="uvms", t_s=1.0, accepted=True, params=dict(params))

    b.queryable("params", handle)
    time.sleep(0.1)  # the queryable's declaration reaches a
    r = a.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get", by="test"))
    assert r == M.ParamsReply(robot="uvms", t_s=1.0, accepted=True, params={"performance.force.rho_inf": 0.4})
    r = a.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="set", changes={"performance.force.rho_inf": 0.3}))
    assert r.accepted and r.params["performance.force.rho_inf"] == 0.3
    r = a.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="set", changes={"controller.mode": "paper"}))
    assert not r.accepted and r.reasons == ["controller.mode: locked while armed"]
    assert [q.op for q in seen] == ["get", "set", "set"] and seen[0].by == "test"


def test_bad_requests_and_failing_handlers_get_error_replies(pair):
    a, b = pair

    def handle(req):
        raise KeyError("boom")

    b.queryable("params", handle)
    time.sleep(0.1)
    with pytest.raises(BadMessage, match="handler error: KeyError"):
        a.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get"))
    assert b.error_counts["params"] == 1
    # a garbage request (raw get) is counted as bad and answered with the reason
    replies = list(a.session.get(a.key("params"), payload=b"\xc1junk", timeout=2.0))
    assert len(replies) == 1 and replies[0].err is not None
    assert replies[0].err.payload.to_bytes().decode().startswith("bad request: not a bus message")
    assert b.bad_counts["params"] == 1
    with pytest.raises(TypeError):
        a.query("params", M.Ops(robot="uvms", t_s=0.0, op="arm", by="x"))


def test_query_without_queryable_times_out(port):
    with BusNode(BusConfig.local(port)) as a:
        t = time.monotonic()
        with pytest.raises(TimeoutError, match="no reply"):
            a.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get"), timeout_s=0.3)
        assert time.monotonic() - t < 2.0


def test_a_queryable_that_answers_too_late_is_no_answer_not_a_refusal(pair):
    """Zenoh gives a query whose time ran out an error reply of its own ("Timeout"): the caller
    gets TimeoutError ("nobody answered in time", try again), never BadMessage ("refused"); the
    late answer is then dropped."""
    a, b = pair
    release = threading.Event()

    def handle(req: M.ParamsRequest) -> M.ParamsReply:
        release.wait(10.0)  # busy past the query's timeout
        return M.ParamsReply(robot="uvms", t_s=1.0, accepted=True, params={})

    b.queryable("params", handle)
    time.sleep(0.1)  # the queryable's declaration reaches a
    replies = list(a.session.get(a.key("params"), payload=encode(M.ParamsRequest(robot="uvms", t_s=0.0, op="get")),
                                 timeout=0.3))
    assert [r.err.payload.to_bytes().decode() for r in replies if r.err is not None] == ["Timeout"]
    try:
        with pytest.raises(TimeoutError, match="no reply"):
            a.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get"), timeout_s=0.3)
    finally:
        release.set()


def test_query_to_another_process(port):
    with BusNode(BusConfig.local(port)) as a, peer("params", "--port", str(port)):
        assert a.wait_for_peers(1)
        r = wait_until(lambda: _try_query(a), 5.0)
        assert r
        rep = a.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="set", changes={"controller.mode": "paper"}))
        assert not rep.accepted and rep.reasons == ["controller.mode: not settable here"]


def _try_query(node):
    try:
        return node.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get"), timeout_s=0.5).accepted
    except (TimeoutError, BadMessage):
        return False


def test_query_from_an_inline_callback_is_refused(pair):
    a, b = pair
    errors: list[BaseException] = []
    b.on_error = lambda topic, exc: errors.append(exc)
    b.subscribe("ops", lambda m: b.query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get")))
    pub = a.publisher("ops")
    assert pub.wait_matching()
    t = time.monotonic()
    pub.put(M.Ops(robot="uvms", t_s=0.0, op="arm", by="x"))
    assert wait_until(lambda: errors, 5.0)
    assert time.monotonic() - t < 1.0  # refused at once, no stall until a timeout
    assert isinstance(errors[0], RuntimeError) and "inline callback" in str(errors[0])


# ----------------------------------------------------------------------------------------------
# liveliness


def test_liveliness_in_process_with_history(pair):
    a, b = pair
    b.declare_alive("controller")  # declared before anyone watches
    changes: list[tuple[str, bool]] = []
    a.watch_alive("*", lambda role, alive: changes.append((role, alive)))
    assert wait_until(lambda: ("controller", True) in changes, 5.0)  # history
    assert a.is_alive("controller") and a.alive_roles() == {"controller"}
    tok = b.declare_alive("server")
    assert wait_until(lambda: ("server", True) in changes, 5.0)
    tok.undeclare()
    assert wait_until(lambda: ("server", False) in changes, 5.0)
    b.close()
    assert wait_until(lambda: ("controller", False) in changes, 5.0)
    assert not a.is_alive("controller") and a.alive_roles() == set()


def test_liveliness_token_of_a_killed_process_disappears_within_1s(port):
    with BusNode(BusConfig.local(port)) as node:
        appeared, gone = threading.Event(), threading.Event()
        t_gone = []

        def on_change(role, alive):
            assert role == "plant"
            if alive:
                appeared.set()
            else:
                t_gone.append(time.monotonic())
                gone.set()

        node.watch_alive("plant", on_change)
        with peer("token", "--port", str(port), "--role", "plant") as p:
            assert appeared.wait(5.0), "the token declared in the subprocess never appeared"
            assert node.is_alive("plant")
            t_kill = time.monotonic()
            p.send_signal(signal.SIGKILL)
            assert gone.wait(1.0), "the token did not disappear within 1 s of SIGKILL"
            assert t_gone[0] - t_kill < 1.0
            assert not node.is_alive("plant")


def test_liveliness_of_a_frozen_process_ends_with_the_lease(port):
    """SIGSTOP keeps the TCP link open: the token goes when the 1 s lease expires (Zenoh's
    default lease, 10 s, would fail this test)."""
    with BusNode(BusConfig.local(port)) as node:
        appeared, gone = threading.Event(), threading.Event()
        node.watch_alive("rig", lambda role, alive: (appeared if alive else gone).set())
        with peer("token", "--port", str(port), "--role", "rig") as p:
            assert appeared.wait(5.0)
            t = time.monotonic()
            p.send_signal(signal.SIGSTOP)
            try:
                assert gone.wait(3.0), "a frozen peer's token outlived 3 leases"
                dt = time.monotonic() - t
                assert 0.5 < dt < 3.0, dt
            finally:
                p.send_signal(signal.SIGCONT)


# ----------------------------------------------------------------------------------------------
# three processes, no router, multicast off


def test_three_processes_mesh_and_survive_the_rendezvous(port):
    """A holds the rendezvous port, B publishes, this process (C) subscribes: gossip meshes B
    and C directly; killing A does not stop B -> C; a new process D takes the port over."""
    ep = f"tcp/127.0.0.1:{port}"
    with peer("idle", "--port", str(port)) as a:
        with peer("events", "--port", str(port), "--source", "B", "--period-s", "0.005") as b:
            with BusNode(BusConfig.local(port)) as c:
                assert c.connect_endpoints == (ep,) and c.listen_endpoints == ("tcp/127.0.0.1:0",)
                got: list[M.Event] = []
                c.subscribe("events", got.append)
                assert c.wait_for_peers(2, 10.0), c.peers()  # A and B: B reached through gossip
                assert wait_until(lambda: len(got) > 20, 10.0), len(got)
                assert {e.source for e in got} == {"B"}
                seqs = [e.seq for e in got]
                assert seqs == sorted(seqs)
                a.send_signal(signal.SIGKILL)
                a.wait()
                assert wait_until(lambda: len(c.peers()) == 1, 5.0)
                n = len(got)
                assert wait_until(lambda: len(got) > n + 50, 5.0), "B -> C stopped with the rendezvous"
                seqs = [e.seq for e in got]
                assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
                # a newcomer takes the free port over, and the others reconnect to it
                with peer("idle", "--port", str(port)) as d:
                    assert resolve_endpoints(BusConfig.local(port))[0] == ("tcp/127.0.0.1:0",)  # D holds it
                    assert c.wait_for_peers(2, 10.0), "C did not reconnect to the new rendezvous"
                    assert d.poll() is None


# ----------------------------------------------------------------------------------------------
# sessions are closed, nothing is left behind


def test_close_undeclares_everything(port):
    node = BusNode(BusConfig.local(port))
    node.subscribe("state", lambda m: None)
    node.queryable("params", lambda r: None)
    node.declare_alive("plant")
    node.publisher("command")
    node.close()
    assert node.closed and node.session.is_closed()
    node.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        node.publisher("state")


def test_an_unclosed_node_does_not_keep_the_interpreter_alive(port):
    """Threaded (indirect) callbacks keep Python from exiting unless the session is closed:
    BusNode closes itself at exit as a safety net."""
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from uvms.bus.session import BusConfig, BusNode
        from uvms.bus.messages import ParamsReply
        node = BusNode(BusConfig.local({port}))
        node.subscribe("state", lambda m: None, inline=False)
        node.queryable("params", lambda r: ParamsReply(robot="uvms", t_s=0.0, accepted=True))
        print("end of script", flush=True)
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=20)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "end of script"


# ----------------------------------------------------------------------------------------------
# multi-host shapes: the docs' TLS + user/password configuration, exercised for real


@pytest.mark.skipif(shutil.which("openssl") is None and not os.environ.get("CI"),
                    reason="needs openssl to make test certificates (in CI a missing openssl fails)")
def test_tls_and_user_password_config_files(tmp_path):
    port = free_port()
    d = tmp_path

    def run(*cmd):
        subprocess.run(cmd, check=True, capture_output=True, cwd=d)

    run("openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
        "-days", "2", "-subj", "/CN=uvms-test-ca")
    run("openssl", "req", "-newkey", "rsa:2048", "-nodes", "-keyout", "vehicle.key", "-out", "vehicle.csr",
        "-subj", "/CN=localhost")
    (d / "san.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run("openssl", "x509", "-req", "-in", "vehicle.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
        "-out", "vehicle.pem", "-days", "2", "-extfile", "san.cnf")
    (d / "users.txt").write_text("topside:s3cret\nvehicle:s3cret\n")
    vehicle = d / "vehicle.json5"
    vehicle.write_text(textwrap.dedent(f"""\
        {{
          mode: "peer",
          listen: {{ endpoints: ["tls/127.0.0.1:{port}"] }},
          scouting: {{ multicast: {{ enabled: false }} }},
          transport: {{
            link: {{ tls: {{ root_ca_certificate: "{d}/ca.pem",
                            listen_private_key: "{d}/vehicle.key", listen_certificate: "{d}/vehicle.pem" }} }},
            auth: {{ usrpwd: {{ user: "vehicle", password: "s3cret", dictionary_file: "{d}/users.txt" }} }},
          }},
        }}
    """))

    def topside(password: str) -> Path:
        f = d / f"topside-{password}.json5"
        f.write_text(textwrap.dedent(f"""\
            {{
              mode: "peer",
              connect: {{ endpoints: ["tls/localhost:{port}"] }},
              scouting: {{ multicast: {{ enabled: false }} }},
              transport: {{
                link: {{ tls: {{ root_ca_certificate: "{d}/ca.pem" }} }},
                auth: {{ usrpwd: {{ user: "topside", password: "{password}", dictionary_file: "{d}/users.txt" }} }},
              }},
            }}
        """))
        return f

    with peer("params", "--port", "0", "--config", str(vehicle)):
        ok = BusConfig(listen=(), config_file=topside("s3cret"))
        with BusNode(ok) as node:
            assert node.connect_endpoints == (f"tls/localhost:{port}",)
            assert node.wait_for_peers(1, 5.0), "TLS + user/password link not established"
            assert wait_until(lambda: _try_query(node), 5.0)
        wrong = BusConfig(listen=(), config_file=topside("wrong"))
        with BusNode(wrong) as node:
            assert not node.wait_for_peers(1, 1.5), "a wrong password was let in"
        anonymous = d / "anonymous.json5"
        anonymous.write_text(topside("s3cret").read_text().replace(
            f'auth: {{ usrpwd: {{ user: "topside", password: "s3cret", dictionary_file: "{d}/users.txt" }} }},', ""))
        assert "usrpwd" not in anonymous.read_text()
        with BusNode(BusConfig(listen=(), config_file=anonymous)) as node:
            assert not node.wait_for_peers(1, 1.5), "a peer without credentials was let in"
