"""The Rerun web viewer, served by the console itself under ``/review/`` (issue 14 item 8,
docs/console.md "Recordings"): a recording opens in the browser with nothing to install and no
network, from the recordings list.

rerun-sdk embeds its web viewer (``index.html``, ``re_viewer.js``, the 43 MB
``re_viewer_bg.wasm``) in its extension module and serves it only from a server of its own, which
it binds to every address and cannot stop. So the console copies the files once per Rerun
version into its cache (``$XDG_CACHE_HOME/uvms/rerun-web-<version>-<patch>/``, by default
``~/.cache/uvms``) from a short-lived child process (``python -m uvms.server.review PORT``) that
lives only while they are copied, and serves them from there behind its own login like every
other route (its page without its links to web fonts on the internet). The viewer fetches the recording without the page's cookie (its fetch omits
credentials), so the recordings list hands a logged-in page a link that carries its own proof:
``/review/rrd/<expiry>/<signature>/<NAME>.rrd``, an HMAC of the name and the expiry with a key
the console draws at its start (:class:`RecordingLinks`), valid for an hour, for that one file.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import logging
import os
import re
import secrets
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

__all__ = ["VIEWER_FILES", "CSP", "ViewerAssets", "RecordingLinks", "cache_root"]

log = logging.getLogger("uvms.server")

#: the web viewer's files (what its index.html and re_viewer.js load), as rerun-sdk serves them
VIEWER_FILES = ("index.html", "re_viewer.js", "re_viewer_bg.wasm", "favicon.ico", "apple-touch-icon.png")

#: the viewer page's Content-Security-Policy: its own inline scripts and wasm, data from this
#: console only (its web fonts and analytics are on the internet: blocked, it falls back)
CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
       "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
       "connect-src 'self'; worker-src 'self' blob:; frame-ancestors 'self'")


class RecordingLinks:
    """Signed links to one recording each, for the web viewer's cookie-less fetch."""

    def __init__(self, ttl_s: float = 3600.0) -> None:
        self._key = secrets.token_bytes(32)
        self.ttl_s = ttl_s

    def _sig(self, name: str, exp: int) -> str:
        mac = hmac.new(self._key, f"{name}|{exp}".encode(), hashlib.sha256).digest()
        return base64.urlsafe_b64encode(mac[:18]).decode()

    def path(self, name: str, now_s: float | None = None) -> str:
        """``/review/rrd/<expiry>/<signature>/<name>``, valid for ``ttl_s`` from now."""
        exp = int((time.time() if now_s is None else now_s) + self.ttl_s)
        return f"/review/rrd/{exp}/{self._sig(name, exp)}/{name}"

    def valid(self, name: str, exp: int, sig: str, now_s: float | None = None) -> bool:
        return (time.time() if now_s is None else now_s) <= exp and hmac.compare_digest(sig, self._sig(name, exp))


#: the cache directory's suffix: bumped when what the console changes in the files changes
_PATCH = 1


def offline_index(html: str) -> str:
    """The viewer's page without its links to web fonts on the internet (it falls back to its own)."""
    return re.sub(r"<link\b[^>]*fonts\.(?:googleapis|gstatic)\.com[^>]*>", "", html, flags=re.S)


def cache_root() -> Path:
    """Where the console keeps the viewer's files: ``$XDG_CACHE_HOME/uvms`` or ``~/.cache/uvms``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "uvms"


def _rerun_version() -> str:
    from importlib.metadata import version

    return version("rerun-sdk")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ViewerAssets:
    """The web viewer's files in ``root/rerun-web-<version>/``, copied on first use (``ready``)."""

    def __init__(self, root: Path | None = None, start_timeout_s: float = 120.0) -> None:
        self.dir = (root or cache_root()) / f"rerun-web-{_rerun_version()}-{_PATCH}"
        self.start_timeout_s = start_timeout_s
        self._lock = threading.Lock()

    def have(self) -> bool:
        return all((self.dir / f).is_file() for f in VIEWER_FILES)

    def ready(self) -> Path:
        """The directory holding every file, copied now if missing (blocking: seconds, once per
        Rerun version). Raises RuntimeError with what to do when rerun-sdk cannot serve them."""
        with self._lock:
            if not self.have():
                try:
                    self._copy()
                except (OSError, RuntimeError) as e:
                    raise RuntimeError(f"the Rerun web viewer could not be prepared: {e}; open the recording "
                                       "with `.venv/bin/rerun FILE.rrd` instead") from None
            return self.dir

    def warm(self) -> None:
        """Copy the files on a thread of their own (the console's start), so the first review is quick."""
        def run() -> None:
            try:
                self.ready()
            except RuntimeError as e:
                log.warning("%s", e)
        threading.Thread(target=run, name="review-assets", daemon=True).start()

    def _copy(self) -> None:
        port = _free_port()
        child = subprocess.Popen([sys.executable, "-m", "uvms.server.review", str(port)],
                                 stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            base = f"http://127.0.0.1:{port}/"
            deadline = time.monotonic() + self.start_timeout_s
            while True:
                try:
                    urllib.request.urlopen(base, timeout=5).read()
                    break
                except OSError:
                    if child.poll() is not None:
                        raise RuntimeError("rerun-sdk's web viewer server ended: "
                                           + child.stderr.read().decode("utf-8", "replace")[-400:]) from None
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"rerun-sdk's web viewer server did not answer within "
                                           f"{self.start_timeout_s:g} s") from None
                    time.sleep(0.1)
            tmp = self.dir.with_name(self.dir.name + f".tmp{os.getpid()}")
            tmp.mkdir(parents=True, exist_ok=True)
            for name in VIEWER_FILES:
                with urllib.request.urlopen(base + name, timeout=60) as r:
                    body = r.read()
                if name == "index.html":
                    body = offline_index(body.decode("utf-8")).encode("utf-8")
                (tmp / name).write_bytes(body)
            self.dir.parent.mkdir(parents=True, exist_ok=True)
            if self.dir.exists():  # another console copied them meanwhile
                for f in tmp.iterdir():
                    f.unlink()
                tmp.rmdir()
            else:
                tmp.rename(self.dir)
        finally:
            if child.poll() is None:
                child.stdin.close()  # the child ends when its stdin closes
                try:
                    child.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()


def _serve(port: int) -> None:
    """(the child) Serve rerun-sdk's embedded web viewer on ``port`` until stdin closes."""
    import rerun as rr

    rr.serve_web_viewer(web_port=port, open_browser=False)
    sys.stdin.read()


if __name__ == "__main__":
    _serve(int(sys.argv[1]))
