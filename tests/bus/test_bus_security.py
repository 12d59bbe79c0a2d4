"""Bus security with real Zenoh sessions: the documented files of docs/zenoh/ (TLS, user/password,
access control, mutual TLS) on loopback, certificates made by openssl.

Every uvms process is a client of one router that authenticates it and filters what it sends
(docs/bus.md, "Security"): only the console server puts ops, references and the pilot stream and
queries params; only the controller puts commands; every authenticated user may subscribe."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from bus_helpers import command, state, wait_until

from uvms.bus import messages as M
from uvms.bus.router import open_router, router_config
from uvms.bus.session import BusConfig, BusNode, free_port

ZDOCS = Path(__file__).resolve().parents[2] / "docs" / "zenoh"
ROLES = ("server", "controller", "plant", "viewer")

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None and not os.environ.get("CI"),
                                reason="needs openssl to make test certificates (in CI a missing openssl fails)")


@pytest.fixture
def pki(tmp_path: Path) -> Path:
    """A CA, the router's certificate (localhost, 127.0.0.1) and one client certificate per role
    (common name uvms-<role>), in the layout the docs' files expect under /etc/uvms/."""
    d = tmp_path

    def run(*cmd: str) -> None:
        subprocess.run(cmd, check=True, capture_output=True, cwd=d)

    run("openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
        "-days", "2", "-subj", "/CN=uvms-test-ca")
    (d / "san.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    (d / "client.cnf").write_text("basicConstraints=CA:FALSE\nextendedKeyUsage=clientAuth\n")  # v3: webpki refuses v1
    for name, cn, ext in [("router", "localhost", ["-extfile", "san.cnf"])] + [(r, f"uvms-{r}", ["-extfile", "client.cnf"]) for r in ROLES]:
        run("openssl", "req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
            "-subj", f"/CN={cn}")
        run("openssl", "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
            "-out", f"{name}.pem", "-days", "2", *ext)
    shutil.copy(ZDOCS / "users.example.txt", d / "users.txt")
    return d


def materialise(name: str, d: Path, port: int, edit=None) -> Path:
    """docs/zenoh/<name> with its paths and addresses pointed at the test's: /etc/uvms/ -> the
    certificates' directory, vehicle.local:7447 and 0.0.0.0:7447 -> this host's test port."""
    text = (ZDOCS / name).read_text()
    text = text.replace("/etc/uvms/", f"{d}/")
    text = text.replace("tls/vehicle.local:7447", f"tls/localhost:{port}").replace("tls/0.0.0.0:7447", f"tls/127.0.0.1:{port}")
    if edit is not None:
        edited = edit(text)
        assert edited != text, f"the edit of {name} changed nothing"
        text = edited
    out = d / f"{port}-{name}"
    out.write_text(text)
    return out


def client(role: str, d: Path, port: int, edit=None) -> BusNode:
    """A uvms process's bus membership exactly as ``uvms <process> --zenoh-config <role>.json5``."""
    return BusNode(BusConfig(mode="client", config_file=materialise(f"{role}.json5", d, port, edit)))


class System:
    """The router and one client per role, with the subscriptions each role makes."""

    def __init__(self, d: Path, router_file: str, router_edit=None):
        self.port = free_port()
        self.router = open_router(materialise(router_file, d, self.port, router_edit))
        self.nodes = {r: client(r, d, self.port) for r in ROLES}
        self.got: dict[tuple[str, str], list] = {}
        for role, topic in [("controller", "ops"), ("controller", "reference"), ("controller", "pilot"), ("plant", "command"),
                            ("controller", "state"), ("viewer", "ops"), ("viewer", "command")]:
            self.got[role, topic] = []
            self.nodes[role].subscribe(topic, self.got[role, topic].append)
        self.nodes["controller"].queryable(
            "params", lambda req: M.ParamsReply(robot="uvms", t_s=0.0, accepted=True, params={"a.b": 1.0}))
        self.pubs = {(r, t): self.nodes[r].publisher(t) for r in ROLES
                     for t in ("ops", "command", "reference", "state", "pilot")}
        assert self.pubs["server", "ops"].wait_matching(10.0) and self.pubs["controller", "command"].wait_matching(10.0)

    def put(self, role: str, topic: str, msg) -> None:
        self.pubs[role, topic].put(msg)

    def close(self) -> None:
        for n in self.nodes.values():
            n.close()
        self.router.close()


def ops(by: str) -> M.Ops:
    return M.Ops(robot="uvms", t_s=0.0, op="estop", by=by)


def settle() -> None:
    """Give a message that would be delivered time to arrive before asserting that it did not (the
    allowed message sent after it has already arrived: this only widens the margin)."""
    time.sleep(0.5)


def test_only_the_server_commands_and_only_the_controller_drives(pki):
    s = System(pki, "router.json5")
    try:
        s.put("viewer", "ops", ops("viewer"))
        s.put("controller", "ops", ops("controller"))
        s.put("viewer", "command", command(tau=(1.0,) * 10))
        s.put("server", "command", command(tau=(2.0,) * 10))
        s.put("viewer", "reference", M.Reference(robot="uvms", t_s=0.0, path=M.CirclePath()))
        s.put("viewer", "state", state())
        s.put("server", "ops", ops("server"))
        s.put("controller", "command", command(tau=(3.0,) * 10))
        s.put("server", "reference", M.Reference(robot="uvms", t_s=1.0, path=M.LinePath()))
        s.put("plant", "state", state(step=7))
        s.pubs["viewer", "pilot"].put(M.Pilot(robot="uvms", t_s=0.0, holder="mallory", lease="L-x", ttl_s=3.0))
        s.pubs["server", "pilot"].put(M.Pilot(robot="uvms", t_s=0.0, holder="alice", lease="L-1", ttl_s=3.0))
        assert wait_until(lambda: s.got["controller", "ops"] and s.got["plant", "command"]
                          and s.got["controller", "reference"] and s.got["controller", "state"]
                          and s.got["controller", "pilot"], 10.0)
        # the viewer may subscribe: it hears the server's op and the controller's command
        assert wait_until(lambda: s.got["viewer", "ops"] and s.got["viewer", "command"], 10.0)
        settle()
        # (a session hears its own puts locally, without the router: the controller's own op)
        assert [m.by for m in s.got["controller", "ops"] if m.by != "controller"] == ["server"]
        assert [m.by for m in s.got["viewer", "ops"] if m.by != "viewer"] == ["server"]  # not the controller's
        assert [m.tau[0] for m in s.got["viewer", "command"] if m.tau[0] != 1.0] == [3.0]  # not the server's
        assert [m.tau[0] for m in s.got["plant", "command"]] == [3.0]
        assert [m.t_s for m in s.got["controller", "reference"]] == [1.0]
        assert [m.step for m in s.got["controller", "state"]] == [7]  # the plant's, not the viewer's
        assert [m.holder for m in s.got["controller", "pilot"]] == ["alice"]  # the server's, not the viewer's
        # params: the server's query is answered, the viewer's never reaches the queryable
        reply = s.nodes["server"].query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get"), timeout_s=5.0)
        assert reply.accepted and reply.params == {"a.b": 1.0}
        with pytest.raises(TimeoutError):
            s.nodes["viewer"].query("params", M.ParamsRequest(robot="uvms", t_s=0.0, op="get"), timeout_s=1.0)
        # liveliness: each role may declare its own token only. Tokens on one key aggregate, so a
        # forged alive/controller let through would keep the controller "alive" after it left.
        watcher = forge_controller_token(s)
        s.nodes["controller"].close()  # the real controller goes
        assert wait_until(lambda: "controller" not in watcher.alive_roles(), 10.0)
    finally:
        s.close()


def forge_controller_token(s: System) -> BusNode:
    """The real controller's token and a viewer's forged one on alive/controller, watched by the
    server; returns the watcher once the real one is seen (and the forged one had time to arrive)."""
    watcher = s.nodes["server"]
    watcher.watch_alive("*")
    s.nodes["controller"].declare_alive("controller")
    s.nodes["plant"].declare_alive("plant")
    assert wait_until(lambda: watcher.alive_roles() >= {"controller", "plant"}, 10.0)
    s.nodes["viewer"].declare_alive("controller")  # the forged one
    settle()
    return watcher


def test_without_the_access_control_the_viewer_would_command(pki):
    """The control experiment: the same system with access control off delivers the viewer's op
    and command and lets its forged token keep a gone controller alive, so the test above fails
    when the access-control file does not do its job."""
    s = System(pki, "router.json5", lambda t: t.replace("enabled: true,", "enabled: false,", 1))
    try:
        s.put("viewer", "ops", ops("viewer"))
        s.put("viewer", "command", command(tau=(1.0,) * 10))
        assert wait_until(lambda: s.got["controller", "ops"] and s.got["plant", "command"], 10.0)
        assert s.got["controller", "ops"][0].by == "viewer" and s.got["plant", "command"][0].tau[0] == 1.0
        watcher = forge_controller_token(s)
        s.nodes["controller"].close()
        settle()
        assert "controller" in watcher.alive_roles()  # the forged token keeps it "alive"
    finally:
        s.close()


def test_a_wrong_or_missing_password_cannot_connect(pki):
    port = free_port()
    router = open_router(materialise("router.json5", pki, port))
    try:
        with client("viewer", pki, port) as ok:  # the right password: connected
            assert ok.session.info.routers_zid()
        with pytest.raises(zenoh.ZError):
            client("viewer", pki, port, lambda t: t.replace("change-me-viewer", "not-the-password"))
        with pytest.raises(zenoh.ZError):
            client("viewer", pki, port, lambda t: re.sub(r"auth: \{.*\}, // both routers check it", "", t))
        with pytest.raises(zenoh.ZError):  # a user the router does not know
            client("viewer", pki, port, lambda t: t.replace('user: "viewer"', 'user: "mallory"'))
    finally:
        router.close()


def test_mutual_tls_common_names_are_the_subjects(pki):
    s = System(pki, "router-mtls.json5")
    try:
        s.put("viewer", "ops", ops("viewer"))
        s.put("viewer", "command", command(tau=(1.0,) * 10))
        s.put("server", "ops", ops("server"))
        s.put("controller", "command", command(tau=(3.0,) * 10))
        assert wait_until(lambda: s.got["controller", "ops"] and s.got["plant", "command"], 10.0)
        settle()
        assert [m.by for m in s.got["controller", "ops"]] == ["server"]
        assert [m.tau[0] for m in s.got["plant", "command"]] == [3.0]
        # the subject is the certificate's name, not the user name: the viewer's certificate with the
        # server's user and password is still the viewer
        with client("viewer", pki, s.port, lambda t: t.replace('user: "viewer", password: "change-me-viewer"',
                                                             'user: "server", password: "change-me-server"')) as fake:
            pub = fake.publisher("ops")
            pub.put(ops("fake"))
            s.put("server", "ops", ops("server-2"))
            assert wait_until(lambda: len(s.got["controller", "ops"]) >= 2, 10.0)
            settle()
            assert [m.by for m in s.got["controller", "ops"]] == ["server", "server-2"]
        with pytest.raises(zenoh.ZError):  # no client certificate: no connection
            client("viewer", pki, s.port, lambda t: re.sub(r"\s*connect_(certificate|private_key): \"[^\"]*\",", "", t))
    finally:
        s.close()


def test_the_router_needs_its_file(tmp_path):
    with pytest.raises(ValueError, match="--zenoh-config: no such file"):
        router_config(tmp_path / "missing.json5")
    f = tmp_path / "r.json5"
    f.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:0"] }, scouting: { multicast: { enabled: false } } }')
    assert router_config(f).get_json("mode") == '"router"'


def test_the_router_runs_as_a_process_and_stops_on_sigint(pki):
    """``python -m uvms.bus.router --zenoh-config router.json5``, as the docs start it: a client
    connects through it, SIGINT ends it with status 0."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "uvms.bus.router", "--zenoh-config",
                             str(materialise("router.json5", pki, port))], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("uvms router ") and f"tls/127.0.0.1:{port}" in line, line
        with client("server", pki, port) as node:
            assert node.session.info.routers_zid()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
