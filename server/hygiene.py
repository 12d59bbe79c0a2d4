"""Command hygiene and login throttling: the policies, pure (every time is an argument).

- :class:`TokenBucket`: a per-session rate limit (``rate`` tokens/s sustained, ``burst`` at once);
- :class:`CommandGuard`: the per-(session, client) sequence window and the clock-skew check of
  every command (``X-Seq``, ``X-Sent-Ms``), then the session's bucket;
- :class:`LoginThrottle`: failures per name and per address; after ``max_failures`` within
  ``window_s`` a lockout that doubles from ``base_lock_s`` up to ``max_lock_s`` with every further
  failure; while locked even a correct password is refused.

The web layer (``server.app``) maps a :class:`Refusal` to its HTTP answer.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

__all__ = ["Refusal", "TokenBucket", "CommandGuard", "LoginThrottle"]


@dataclass(frozen=True)
class Refusal:
    """Why a request is refused: HTTP status, machine code, human reason, optional Retry-After."""

    status: int
    code: str
    reason: str
    retry_after_s: float | None = None


class TokenBucket:
    """``rate`` tokens per second, at most ``burst`` stored; starts full."""

    def __init__(self, rate: float, burst: float, now: float):
        if rate <= 0 or burst < 1:
            raise ValueError("TokenBucket: rate > 0 and burst >= 1")
        self.rate, self.burst = float(rate), float(burst)
        self.tokens = float(burst)
        self.t = now

    def _refill(self, now: float) -> None:
        if now > self.t:
            self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
            self.t = now

    def take(self, now: float) -> bool:
        """Take one token if there is one."""
        self._refill(now)
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False

    def retry_after(self, now: float) -> float:
        """Seconds until a token is there."""
        self._refill(now)
        return max(0.0, (1.0 - self.tokens) / self.rate)


@dataclass
class _Client:
    last_seq: int = 0
    t: float = 0.0


class CommandGuard:
    """Sequence numbers, send times and the rate limit of commands (module docstring).

    ``check(session, client, seq, sent_ms, now_s, now_ms)``: ``now_s`` is a monotonic clock (the
    buckets), ``now_ms`` the wall clock in ms the client's ``X-Sent-Ms`` is compared with.
    """

    def __init__(self, *, max_skew_ms: float = 10_000.0, rate: float = 20.0, burst: float = 40.0,
                 max_clients: int = 4096):
        self.max_skew_ms = max_skew_ms
        self.rate, self.burst = rate, burst
        self.max_clients = max_clients
        self._seq: collections.OrderedDict[tuple[str, str], _Client] = collections.OrderedDict()
        self._buckets: dict[str, TokenBucket] = {}

    def check(self, session: str, client: str | None, seq: str | None, sent_ms: str | None,
              now_s: float, now_ms: float, *, rate_limited: bool = True) -> Refusal | None:
        """None when the command may go on (its sequence number is then used up), else why not."""
        for name, v in (("X-Client-Id", client), ("X-Seq", seq), ("X-Sent-Ms", sent_ms)):
            if v is None or v == "":
                return Refusal(409, "headers", f"{name}: header missing (every command carries "
                                               "X-Client-Id, X-Seq and X-Sent-Ms)")
        if not 1 <= len(client) <= 64 or not client.isprintable():
            return Refusal(409, "headers", "X-Client-Id: 1 to 64 printable characters")
        try:
            n = int(seq)
        except ValueError:
            return Refusal(409, "headers", f"X-Seq: an integer, got {seq[:20]!r}")
        try:
            sent = float(sent_ms)
        except ValueError:
            return Refusal(409, "headers", f"X-Sent-Ms: a number of ms, got {sent_ms[:20]!r}")
        if not math.isfinite(sent) or abs(sent - now_ms) > self.max_skew_ms:
            skew = sent - now_ms if math.isfinite(sent) else sent
            return Refusal(409, "stale", f"X-Sent-Ms: {skew / 1e3:+.1f} s away from the server's clock "
                                         f"(at most {self.max_skew_ms / 1e3:g} s)")
        key = (session, client)
        st = self._seq.get(key)
        if st is not None and n <= st.last_seq:
            return Refusal(409, "replay", f"X-Seq: {n} is not greater than {st.last_seq}, the last "
                                          "accepted for this client (a replay)")
        if rate_limited:
            b = self._buckets.get(session)
            if b is None:
                b = self._buckets[session] = TokenBucket(self.rate, self.burst, now_s)
            if not b.take(now_s):
                return Refusal(429, "rate", f"more than {self.rate:g} commands/s (bursts of "
                                            f"{self.burst:g}) from this session",
                               retry_after_s=b.retry_after(now_s))
        if st is None:
            st = self._seq[key] = _Client()
            if len(self._seq) > self.max_clients:
                self._seq.popitem(last=False)  # the oldest client id forgets its window
        st.last_seq, st.t = n, now_s
        self._seq.move_to_end(key)
        return None

    def forget_session(self, session: str) -> None:
        """A logged-out session's windows and bucket."""
        for k in [k for k in self._seq if k[0] == session]:
            del self._seq[k]
        self._buckets.pop(session, None)


@dataclass
class _Record:
    failures: collections.deque = field(default_factory=collections.deque)  # failure times
    locked_until: float = 0.0


class LoginThrottle:
    """Brute-force throttling of logins per key (a user name, an address)."""

    def __init__(self, *, max_failures: int = 5, window_s: float = 300.0, base_lock_s: float = 2.0,
                 max_lock_s: float = 300.0, max_keys: int = 10_000):
        self.max_failures, self.window_s = max_failures, window_s
        self.base_lock_s, self.max_lock_s = base_lock_s, max_lock_s
        self.max_keys = max_keys
        self._rec: collections.OrderedDict[str, _Record] = collections.OrderedDict()

    def _get(self, key: str, now: float) -> _Record:
        r = self._rec.get(key)
        if r is None:
            r = self._rec[key] = _Record()
            if len(self._rec) > self.max_keys:
                self._rec.popitem(last=False)
        while r.failures and now - r.failures[0] > self.window_s:
            r.failures.popleft()
        self._rec.move_to_end(key)
        return r

    def locked(self, keys: list[str], now: float) -> float:
        """Seconds left of the longest lockout among ``keys`` (0: may try)."""
        left = 0.0
        for k in keys:
            r = self._rec.get(k)
            if r is not None and r.locked_until > now:
                left = max(left, r.locked_until - now)
        return left

    def failure(self, keys: list[str], now: float) -> float:
        """Count a failed login; returns the lockout it starts (0: none yet)."""
        lock = 0.0
        for k in keys:
            r = self._get(k, now)
            r.failures.append(now)
            extra = len(r.failures) - self.max_failures
            if extra >= 0:
                d = min(self.max_lock_s, self.base_lock_s * 2.0 ** min(extra, 30))
                r.locked_until = max(r.locked_until, now + d)
                lock = max(lock, d)
        return lock

    def success(self, keys: list[str]) -> None:
        """A correct login clears its keys' failures."""
        for k in keys:
            self._rec.pop(k, None)
