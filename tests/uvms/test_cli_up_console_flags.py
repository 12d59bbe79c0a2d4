"""``uvms up`` hands the console's security flags on to the console server's command line
(uvms/cli.py ``_console_security_argv``, uvms/nodes.py ``console_command``, server/main.py
``security_argv``): parsed by the server's own parser, the server sees what ``uvms up`` was given.
No process is started."""

from __future__ import annotations

import pytest

from uvms.cli import _console_security_argv, build_parser
from uvms.nodes import console_command
from uvms.server.main import parser as server_parser


def _server_args_of(up_argv: list[str]):
    args = build_parser().parse_args(["up", *up_argv])
    cmd = console_command({"robot": "uvms"}, 8765, ["--robot", "uvms"], "users.toml", _console_security_argv(args))
    assert cmd[1:3] == ["-m", "uvms.server"]
    return server_parser().parse_args(cmd[3:])


def test_every_security_flag_of_uvms_up_reaches_the_console(tmp_path):
    cert, key = tmp_path / "c.pem", tmp_path / "k.pem"
    cert.write_text("x")
    key.write_text("x")
    s = _server_args_of(["--allowed-host", "console.example.org", "--allowed-host", "10.0.0.2",
                         "--allowed-origin", "https://proxy.example.org", "--secure-cookies",
                         "--certfile", str(cert), "--keyfile", str(key),
                         "--audit", str(tmp_path / "a.jsonl"), "--audit-max-bytes", "2M", "--audit-keep", "7",
                         "--lease-s", "4.5", "--takeover-s", "20"])
    assert s.allowed_host == ["console.example.org", "10.0.0.2"]
    assert s.allowed_origin == ["https://proxy.example.org"]
    assert s.secure_cookies is True
    assert (s.certfile, s.keyfile) == (str(cert), str(key))
    assert s.audit == str(tmp_path / "a.jsonl")
    assert (s.audit_max_bytes, s.audit_keep) == (2 * 1024 * 1024, 7)
    assert (s.lease_s, s.takeover_s) == (4.5, 20.0)
    assert s.users == "users.toml" and s.port == 8765 and s.robot == "uvms"


def test_without_flags_the_console_keeps_its_own_defaults():
    s = _server_args_of([])
    d = server_parser().parse_args(["--description", "{}"])
    for dest in ("allowed_host", "allowed_origin", "secure_cookies", "certfile", "keyfile", "audit",
                 "audit_max_bytes", "audit_keep", "lease_s", "takeover_s"):
        assert getattr(s, dest) == getattr(d, dest), dest


@pytest.mark.parametrize("argv, says", [
    (["--allowed-host", "https://x.org"], "--allowed-host 'https://x.org'"),
    (["--keyfile", "k.pem"], "--keyfile: needs --certfile"),
    (["--certfile", "/nonexistent/c.pem"], "--certfile '/nonexistent/c.pem': no such file"),
    (["--audit-keep", "0"], "--audit-keep"),
    (["--lease-s", "inf"], "--lease-s"),
])
def test_a_bad_security_flag_stops_uvms_up_before_any_process_naming_the_flag(argv, says, capsys):
    with pytest.raises(SystemExit) as e:
        _console_security_argv(build_parser().parse_args(["up", *argv]))
    assert e.value.code == 2
    assert says in capsys.readouterr().err


def test_demo_with_a_certificate_is_refused_with_the_reason(tmp_path, capsys):
    cert = tmp_path / "c.pem"
    cert.write_text("x")
    with pytest.raises(SystemExit) as e:
        _console_security_argv(build_parser().parse_args(["up", "--demo", "--certfile", str(cert)]))
    assert e.value.code == 2
    assert "--demo with --certfile" in capsys.readouterr().err


def test_the_console_address_reaches_the_console():
    assert _server_args_of([]).host == "127.0.0.1"
    assert _server_args_of(["--console-host", "0.0.0.0", "--allowed-host", "rov-console"]).host == "0.0.0.0"


def test_an_https_console_is_seen_listening(tmp_path):
    """With --certfile the console prints an https:// address: ``uvms up`` must see it listen
    (it waited its whole start timeout for an http:// line before)."""
    import io
    import threading

    from uvms.nodes import _forward_console

    out, started, seen = io.StringIO(), threading.Event(), {}
    lines = io.StringIO("uvms console: https://127.0.0.1:8765/\nlater line\n")
    # the stream is read to its end; ``started`` is set by the address line (and again at the end)
    _forward_console(lines, out, started, seen)
    assert seen["url"] == "https://127.0.0.1:8765/"
    assert "uvms up: console at https://127.0.0.1:8765/" in out.getvalue()


def test_the_console_yields_to_loops_that_run_at_normal_priority():
    """``uvms up --no-realtime``: the loops are ordinary processes, so the console must rank below
    them (nice 10) even where the machine would let it rank above ordinary work."""
    cmd = console_command({"robot": "uvms"}, 8765, ["--robot", "uvms"], None, (), realtime=False)
    assert server_parser().parse_args(cmd[3:]).nice == "10"
    cmd = console_command({"robot": "uvms"}, 8765, ["--robot", "uvms"], None, ())
    assert server_parser().parse_args(cmd[3:]).nice == "auto"
