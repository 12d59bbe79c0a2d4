"""`uvms users ...`: the console's users file from the command line (passwords from stdin when
piped, else generated one-time passwords), clear refusals with exit status 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from uvms.server.auth import UserStore

UVMS = Path(sys.executable).with_name("uvms")


def users(*args, stdin: str = "", path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(UVMS), "users", *args, "--users", str(path)], input=stdin, capture_output=True,
                          text=True, timeout=60)


def test_add_list_passwd_role_remove(tmp_path):
    f = tmp_path / "users.toml"
    r = users("add", "alice", "--role", "operator", stdin="alice-pass-123\n", path=f)
    assert r.returncode == 0 and "added alice (operator)" in r.stdout and "alice-pass-123" not in f.read_text()
    assert UserStore(f).verify("alice", "alice-pass-123")["must_change"] is False
    r = users("add", "bob", "--role", "viewer", path=f)  # nothing on stdin: a one-time password
    assert r.returncode == 0
    pw = r.stdout.split("one-time password ")[1].split()[0]
    assert UserStore(f).verify("bob", pw)["must_change"] is True
    r = users("list", path=f)
    assert r.stdout.splitlines() == [f"{'alice':<32}  operator",
                                     f"{'bob':<32}  viewer    (one-time password: must change it)"]
    assert users("passwd", "bob", stdin="bob-chosen-pw\n", path=f).returncode == 0
    assert UserStore(f).verify("bob", "bob-chosen-pw")["must_change"] is False
    assert users("role", "bob", "admin", path=f).returncode == 0 and UserStore(f).get("bob")["role"] == "admin"
    assert users("remove", "alice", path=f).returncode == 0 and UserStore(f).get("alice") is None


def test_bad_input_exits_2_naming_the_field_and_the_rule(tmp_path):
    f = tmp_path / "users.toml"
    r = users("add", "carl", "--role", "viewer", stdin="short\n", path=f)
    assert r.returncode == 2 and r.stderr.strip() == "uvms users: password: at least 10 characters"
    r = users("add", "Carl!", "--role", "viewer", path=f)
    assert r.returncode == 2 and "name 'Carl!': 1 to 32 characters among a-z 0-9 _ . -" in r.stderr
    r = users("remove", "ghost", path=f)
    assert r.returncode == 2 and "name 'ghost': no such user" in r.stderr
    r = users("add", "dan", "--role", "king", path=f)
    assert r.returncode == 2 and "invalid choice: 'king'" in r.stderr
    assert "Traceback" not in r.stderr
