"""Users of the console: a TOML file of names, roles and argon2id password hashes.

```toml
[users.alice]
role = "operator"                 # viewer | operator | admin
hash = "$argon2id$v=19$..."       # argon2-cffi PasswordHasher
must_change = false               # true for a one-time password
```

:class:`UserStore` reads the file afresh when it changed on disk (the ``uvms users`` CLI and a
running server share it) and writes it atomically (a temporary file renamed over it) with mode
0600. Passwords are never stored, only their hashes; a generated password is a one-time password
(``must_change``) that the user has to replace at the first login.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import tempfile
import threading
import tomllib
from pathlib import Path

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

__all__ = ["UserStore", "UserError", "Session", "SessionStore", "ROLES", "MIN_PASSWORD", "default_users_path", "valid_name",
           "check_password"]

ROLES = ("viewer", "operator", "admin")
#: rank of each role: a role may do what every lower one may
RANK = {r: i for i, r in enumerate(ROLES)}
MIN_PASSWORD = 10
MAX_PASSWORD = 256
_NAME = re.compile(r"^[a-z0-9_.-]{1,32}$")
_HASHER = PasswordHasher()
# verified against when the name is unknown, so that a wrong name costs as long as a wrong password
_DUMMY_HASH = _HASHER.hash(secrets.token_urlsafe(16))


class UserError(ValueError):
    """A refused user operation; the message names the field and the rule."""


def default_users_path() -> Path:
    """``$XDG_CONFIG_HOME/uvms/users.toml`` (``~/.config/uvms/users.toml``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "uvms" / "users.toml"


def valid_name(name: str) -> bool:
    return isinstance(name, str) and bool(_NAME.match(name))


def _check_name(name: str) -> None:
    if not valid_name(name):
        raise UserError(f"name {name!r}: 1 to 32 characters among a-z 0-9 _ . -")


def _check_role(role: str) -> None:
    if role not in ROLES:
        raise UserError(f"role {role!r}: one of {', '.join(ROLES)}")


def check_password(password: str) -> None:
    """Raise UserError unless ``password`` is acceptable (length only: a passphrase is fine)."""
    if not isinstance(password, str) or len(password) < MIN_PASSWORD:
        raise UserError(f"password: at least {MIN_PASSWORD} characters")
    if len(password) > MAX_PASSWORD:
        raise UserError(f"password: at most {MAX_PASSWORD} characters")


def _generate() -> str:
    return secrets.token_urlsafe(12)  # 16 characters, 96 bits


def _toml_str(s: str) -> str:
    # names, roles and argon2 hashes are plain ASCII without quotes or backslashes; escape anyway
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


class UserStore:
    """The users file at ``path`` (see the module docstring). Thread-safe within a process."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._lock = threading.RLock()
        self._users: dict[str, dict] = {}
        self._stamp: tuple | None = None

    # -- the file ------------------------------------------------------------------------------

    def exists(self) -> bool:
        return self.path.is_file()

    def _load(self) -> dict[str, dict]:
        try:
            st = self.path.stat()
        except FileNotFoundError:
            self._users, self._stamp = {}, None
            return self._users
        stamp = (st.st_mtime_ns, st.st_size, st.st_ino)
        if stamp == self._stamp:
            return self._users
        try:
            data = tomllib.loads(self.path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise UserError(f"users file {self.path}: {e}") from None
        users = {}
        for name, u in (data.get("users") or {}).items():
            where = f"users file {self.path}: users.{name}"
            if not valid_name(name):
                raise UserError(f"{where}: a name has 1 to 32 characters among a-z 0-9 _ . -")
            if not isinstance(u, dict) or u.get("role") not in ROLES or not isinstance(u.get("hash"), str):
                raise UserError(f"{where}: needs role (one of {', '.join(ROLES)}) and hash")
            users[name] = {"role": u["role"], "hash": u["hash"], "must_change": bool(u.get("must_change", False))}
        self._users, self._stamp = users, stamp
        return users

    def _save(self, users: dict[str, dict]) -> None:
        lines = ["# uvms console users (uvms users --help); passwords are stored as argon2id hashes only", ""]
        for name in sorted(users):
            u = users[name]
            key = name if "." not in name else _toml_str(name)  # a dot would split a bare key
            lines += [f"[users.{key}]", f"role = {_toml_str(u['role'])}",
                      f"hash = {_toml_str(u['hash'])}", f"must_change = {'true' if u['must_change'] else 'false'}", ""]
        self.path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd, tmp = tempfile.mkstemp(prefix=".users-", suffix=".toml", dir=self.path.parent)
        try:
            os.fchmod(fd, 0o600)
            with os.fdopen(fd, "w") as f:
                f.write("\n".join(lines))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
        self._stamp = None  # re-read (and re-stamp) on the next access

    # -- reading -------------------------------------------------------------------------------

    def get(self, name: str) -> dict | None:
        """``{"name", "role", "must_change"}`` of a user, or None."""
        with self._lock:
            u = self._load().get(name)
            return None if u is None else {"name": name, "role": u["role"], "must_change": u["must_change"]}

    def list(self) -> list[dict]:
        """Every user as ``{"name", "role", "must_change"}``, by name."""
        with self._lock:
            users = self._load()
            return [{"name": n, "role": users[n]["role"], "must_change": users[n]["must_change"]}
                    for n in sorted(users)]

    def verify(self, name: str, password: str) -> dict | None:
        """The user (as :meth:`get`) when ``password`` is theirs, else None. A wrong name takes
        as long as a wrong password (a hash is checked either way)."""
        with self._lock:
            u = self._load().get(name) if valid_name(name) else None
            h = u["hash"] if u is not None else _DUMMY_HASH
        try:
            _HASHER.verify(h, password if isinstance(password, str) else "")
        except (VerificationError, InvalidHashError):
            return None
        if u is None:
            return None
        if _HASHER.check_needs_rehash(h):  # the library's parameters got stronger: store anew
            with self._lock, contextlib.suppress(OSError, UserError):
                users = dict(self._load())
                if name in users and users[name]["hash"] == h:
                    users[name] = {**users[name], "hash": _HASHER.hash(password)}
                    self._save(users)
        return {"name": name, "role": u["role"], "must_change": u["must_change"]}

    # -- changing ------------------------------------------------------------------------------

    def add(self, name: str, role: str, password: str | None = None) -> str:
        """Add a user; returns the password (generated when None: then a one-time password)."""
        _check_name(name)
        _check_role(role)
        must_change = password is None
        if password is None:
            password = _generate()
        check_password(password)
        with self._lock:
            users = dict(self._load())
            if name in users:
                raise UserError(f"name {name!r}: already a user")
            users[name] = {"role": role, "hash": _HASHER.hash(password), "must_change": must_change}
            self._save(users)
        return password

    def remove(self, name: str) -> None:
        with self._lock:
            users = dict(self._load())
            if name not in users:
                raise UserError(f"name {name!r}: no such user")
            if users[name]["role"] == "admin" and sum(u["role"] == "admin" for u in users.values()) == 1:
                raise UserError(f"name {name!r}: the last admin cannot be removed")
            del users[name]
            self._save(users)

    def set_role(self, name: str, role: str) -> None:
        _check_role(role)
        with self._lock:
            users = dict(self._load())
            if name not in users:
                raise UserError(f"name {name!r}: no such user")
            if (users[name]["role"] == "admin" and role != "admin"
                    and sum(u["role"] == "admin" for u in users.values()) == 1):
                raise UserError(f"role of {name!r}: the last admin must stay admin")
            users[name] = {**users[name], "role": role}
            self._save(users)

    def set_password(self, name: str, password: str | None = None, *, must_change: bool | None = None) -> str:
        """Set a user's password (generated when None: a one-time password); returns it.
        ``must_change`` defaults to True for a generated password, False for a chosen one."""
        if password is None:
            password = _generate()
            must_change = True if must_change is None else must_change
        check_password(password)
        with self._lock:
            users = dict(self._load())
            if name not in users:
                raise UserError(f"name {name!r}: no such user")
            users[name] = {**users[name], "hash": _HASHER.hash(password), "must_change": bool(must_change)}
            self._save(users)
        return password

    def ensure_first_admin(self) -> str | None:
        """On a first start (no users file): create it with user ``admin`` (role admin, a one-time
        password) and return that password; None when the file exists."""
        with self._lock:
            if self.exists():
                self._load()  # a broken file is an error now, not at the first login
                return None
            return self.add("admin", "admin")



# ----------------------------------------------------------------------------------------------
# sessions (pure: every time is an argument)


class Session:
    """One login: an unguessable id (the cookie), its CSRF token, the user, its times (s)."""

    __slots__ = ("id", "csrf", "user", "created", "seen")

    def __init__(self, user: str, now: float):
        self.id = secrets.token_urlsafe(32)
        self.csrf = secrets.token_urlsafe(32)
        self.user = user
        self.created = now
        self.seen = now


class SessionStore:
    """Sessions by id; a session ends after ``idle_s`` unused or ``max_age_s`` after its login."""

    def __init__(self, *, idle_s: float = 8 * 3600.0, max_age_s: float = 24 * 3600.0, max_sessions: int = 1000):
        self.idle_s, self.max_age_s, self.max_sessions = idle_s, max_age_s, max_sessions
        self._by_id: dict[str, Session] = {}
        self._lock = threading.Lock()

    def create(self, user: str, now: float) -> Session:
        s = Session(user, now)
        with self._lock:
            self._prune(now)
            if len(self._by_id) >= self.max_sessions:  # the least recently used one goes
                oldest = min(self._by_id.values(), key=lambda x: x.seen)
                del self._by_id[oldest.id]
            self._by_id[s.id] = s
        return s

    def get(self, sid: str | None, now: float) -> Session | None:
        """The live session of id ``sid`` (touched), or None."""
        if not sid:
            return None
        with self._lock:
            s = self._by_id.get(sid)
            if s is None:
                return None
            if now - s.seen > self.idle_s or now - s.created > self.max_age_s:
                del self._by_id[sid]
                return None
            s.seen = now
            return s

    def drop(self, sid: str) -> Session | None:
        with self._lock:
            return self._by_id.pop(sid, None)

    def drop_user(self, user: str, keep: str | None = None) -> list[Session]:
        """End every session of ``user`` but ``keep`` (removed, a password changed or reset)."""
        with self._lock:
            gone = [s for s in self._by_id.values() if s.user == user and s.id != keep]
            for s in gone:
                del self._by_id[s.id]
        return gone

    def _prune(self, now: float) -> None:
        for sid in [k for k, s in self._by_id.items()
                    if now - s.seen > self.idle_s or now - s.created > self.max_age_s]:
            del self._by_id[sid]
