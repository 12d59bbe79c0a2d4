"""Compact a finished recording with Rerun's own tool, ``rerun rrd optimize``.

The live recorder sends every line once a second (server/recorder.py), so its file holds one
small chunk per line and second, each with its own schema: 5,074 chunks for a minute of
paper-sim, 6.9 MiB, of which the data are 1.7 MB. Merged into large chunks the same recording
(the same recording id, blueprint and rows) takes 1.3 MiB. Rerun's CLI, which rerun-sdk ships,
does that merge; it runs once per closed file.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

__all__ = ["optimize_rrd"]

log = logging.getLogger("uvms.recording")


def optimize_rrd(path: Path, timeout_s: float = 120.0) -> tuple[int, int] | None:
    """Rewrite the closed recording ``path`` with its chunks merged (atomically: a reader of the
    old file keeps it). Returns (bytes before, bytes after), or None when the tool failed, the
    file then left as it was (and a warning logged)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.optimized")
    before = path.stat().st_size
    try:
        r = subprocess.run([sys.executable, "-m", "rerun_cli", "rrd", "optimize", str(path), "-o", str(tmp)],
                           capture_output=True, text=True, timeout=timeout_s,
                           env=dict(os.environ, RUST_LOG="warn"))
        if r.returncode != 0 or not tmp.is_file() or tmp.stat().st_size == 0:
            log.warning("recording %s left as written: rerun rrd optimize failed (%s)", path.name,
                        (r.stderr or f"exit {r.returncode}").strip()[-300:])
            return None
        after = tmp.stat().st_size
        os.replace(tmp, path)
        return before, after
    except (OSError, subprocess.TimeoutExpired) as exc:
        log.warning("recording %s left as written: rerun rrd optimize failed (%s)", path.name, exc)
        return None
    finally:
        tmp.unlink(missing_ok=True)
