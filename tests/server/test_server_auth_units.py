"""The users file (server/auth.py): argon2id hashes only, mode 0600, clear refusals naming the
field and the rule, a first start creating a one-time admin."""

from __future__ import annotations

import os
import stat
import tomllib

import pytest

from uvms.server.auth import UserError, UserStore


def test_passwords_are_stored_only_as_argon2id_hashes_in_a_0600_file(tmp_path):
    store = UserStore(tmp_path / "cfg" / "users.toml")
    store.add("alice", "operator", "alice-secret-pw")
    generated = store.add("bob", "viewer")
    text = store.path.read_text()
    assert "alice-secret-pw" not in text and generated not in text
    data = tomllib.loads(text)
    assert data["users"]["alice"]["hash"].startswith("$argon2id$")
    assert data["users"]["alice"]["must_change"] is False and data["users"]["bob"]["must_change"] is True
    assert stat.S_IMODE(os.stat(store.path).st_mode) == 0o600
    assert store.verify("alice", "alice-secret-pw") == {"name": "alice", "role": "operator", "must_change": False}
    assert store.verify("alice", "alice-secret-px") is None
    assert store.verify("nobody", "alice-secret-pw") is None
    assert store.verify("bob", generated)["must_change"] is True


def test_changes_reach_another_store_on_the_same_file(tmp_path):
    a, b = UserStore(tmp_path / "u.toml"), UserStore(tmp_path / "u.toml")
    a.add("carol", "viewer", "carol-pass-123")
    assert b.get("carol")["role"] == "viewer"
    b.set_role("carol", "operator")
    b.set_password("carol", "carol-pass-456")
    assert a.get("carol")["role"] == "operator" and a.verify("carol", "carol-pass-456")
    assert a.verify("carol", "carol-pass-123") is None
    a.remove("carol")
    assert b.list() == []


@pytest.mark.parametrize("call, match", [
    (lambda s: s.add("Alice", "viewer", "long-enough-pw"), r"name 'Alice': 1 to 32 characters"),
    (lambda s: s.add("a" * 33, "viewer", "long-enough-pw"), r"1 to 32 characters"),
    (lambda s: s.add("dave", "pilot", "long-enough-pw"), r"role 'pilot': one of viewer, operator, admin"),
    (lambda s: s.add("dave", "viewer", "short"), r"password: at least 10 characters"),
    (lambda s: s.add("admin", "viewer", "long-enough-pw"), r"name 'admin': already a user"),
    (lambda s: s.remove("admin"), r"the last admin cannot be removed"),
    (lambda s: s.set_role("admin", "viewer"), r"the last admin must stay admin"),
    (lambda s: s.remove("ghost"), r"name 'ghost': no such user"),
])
def test_bad_input_is_refused_naming_the_field_and_the_rule(tmp_path, call, match):
    s = UserStore(tmp_path / "u.toml")
    s.add("admin", "admin", "admin-pass-123")
    with pytest.raises(UserError, match=match):
        call(s)


def test_a_broken_users_file_is_reported_with_its_path(tmp_path):
    p = tmp_path / "u.toml"
    p.write_text('[users.eve]\nrole = "root"\nhash = "x"\n')
    with pytest.raises(UserError, match=r"users\.eve: needs role"):
        UserStore(p).list()


def test_the_first_start_creates_admin_with_a_one_time_password(tmp_path):
    s = UserStore(tmp_path / "new" / "users.toml")
    pw = s.ensure_first_admin()
    assert pw and len(pw) >= 10 and pw not in s.path.read_text()
    assert s.list() == [{"name": "admin", "role": "admin", "must_change": True}]
    assert s.verify("admin", pw)["must_change"] is True
    assert s.ensure_first_admin() is None  # the file exists: nothing created
